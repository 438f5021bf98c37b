"""The performance rewrites of issue 9 compute exactly what they replaced: windowed edge
detection against the whole-frame version, the (12, S) matrix rows against (S, 4, 4)
matrices, and the gather helpers against numpy's fancy indexing."""

import numpy as np
import pytest

from engine.sampling import EDGE_WINDOW_ROWS, NEIGHBOUR_OFFSETS, edge_pixels, pair_slices
from engine.spheres import intersect_unit_spheres, matrix_rows, transform_rays
from engine.vec import gather, scatter


def whole_frame_edges(width, height, colour, object_id, depth, normal, threshold,
                      material=None, depth_ratio=0.1, normal_cos=0.9):
    """edge_pixels as it was before windows: every criterion over the whole frame."""
    c = np.clip(colour, 0.0, 1.0).reshape(3, height, width)
    obj = object_id.reshape(height, width)
    mat = material.reshape(height, width) if material is not None else None
    z = depth.reshape(height, width)
    nrm = normal.reshape(3, height, width)
    edge = np.zeros((height, width), bool)
    for dy, dx in NEIGHBOUR_OFFSETS:
        a, b = pair_slices(dy, dx)
        differs = obj[a] != obj[b]
        if mat is not None:
            differs |= mat[a] != mat[b]
        near = np.minimum(z[a], z[b])
        with np.errstate(invalid="ignore"):
            differs |= np.abs(z[a] - z[b]) > depth_ratio * near
        both_hit = (obj[a] >= 0) & (obj[b] >= 0)
        turned = (nrm[(slice(None),) + a] * nrm[(slice(None),) + b]).sum(axis=0) < normal_cos
        differs |= turned & both_hit
        differs |= (np.abs(c[(slice(None),) + a] - c[(slice(None),) + b]) > threshold).any(axis=0)
        edge[a] |= differs
        edge[b] |= differs
    return edge.reshape(-1)


def sparse_first_pass(rng, width, height):
    """A first pass where edges are rare (so a pair missed at a window seam would show):
    a few objects, smooth colour, and isolated single-pixel changes of every kind."""
    n = width * height
    colour = np.full((3, n), 0.4, np.float32)
    object_id = np.zeros(n, np.int32)
    material = np.zeros(n, np.int32)
    depth = np.full(n, 5.0, np.float32)
    normal = np.zeros((3, n), np.float32)
    normal[2] = 1.0

    def some(k):
        return rng.choice(n, min(k, n // 2), replace=False)

    for array, value in ((object_id, 3), (material, 2), (depth, 9.0)):
        array[some(40)] = value
    colour[1, some(40)] = 0.9
    normal[:, some(40)] = np.array([[1.0], [0.0], [0.0]], np.float32)
    object_id[some(20)] = -1
    depth[object_id < 0] = np.inf
    return colour, object_id, depth, normal, material


@pytest.mark.parametrize("height", [1, 2, EDGE_WINDOW_ROWS, EDGE_WINDOW_ROWS + 1,
                                    EDGE_WINDOW_ROWS + 2, 2 * EDGE_WINDOW_ROWS + 1, 150])
def test_windowed_edges_equal_whole_frame(height):
    rng = np.random.default_rng(height)
    width = 23
    colour, object_id, depth, normal, material = sparse_first_pass(rng, width, height)
    expected = whole_frame_edges(width, height, colour, object_id, depth, normal, 0.05,
                                 material=material)
    got = edge_pixels(width, height, colour, object_id, depth, normal, 0.05,
                      material=material)
    np.testing.assert_array_equal(got, expected)
    # The film's sums and sample counts give the same edges as their mean.
    count = rng.integers(1, 17, width * height).astype(np.float32)
    sums = colour * count
    mean = sums / np.maximum(count, 1.0)
    np.testing.assert_array_equal(
        edge_pixels(width, height, sums, object_id, depth, normal, 0.05, material=material,
                    count=count),
        whole_frame_edges(width, height, mean, object_id, depth, normal, 0.05,
                          material=material))


def test_matrix_rows_transform_like_matrices():
    rng = np.random.default_rng(3)
    m = rng.normal(size=(6, 4, 4))
    m[:, 3] = (0, 0, 0, 1)
    which = rng.integers(0, 6, 50)
    o, d = rng.normal(size=(3, 50)), rng.normal(size=(3, 50))
    to, td = transform_rays(np.take(matrix_rows(m), which, axis=1), o, d)
    np.testing.assert_allclose(to, np.einsum("nij,jn->in", m[which, :3, :3], o)
                               + m[which, :3, 3].T, rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(td, np.einsum("nij,jn->in", m[which, :3, :3], d),
                               rtol=1e-14, atol=1e-14)
    # Either form of the matrices gives the same roots.
    t_rows = intersect_unit_spheres(o, d, np.take(matrix_rows(m), which, axis=1), 0.0,
                                    np.full(50, np.inf))
    t_mats = intersect_unit_spheres(o, d, m[which], 0.0, np.full(50, np.inf))
    np.testing.assert_array_equal(t_rows, t_mats)
    assert np.isfinite(t_rows).any() and np.isinf(t_rows).any()


def test_gather_and_scatter_match_fancy_indexing():
    rng = np.random.default_rng(4)
    a = rng.random((3, 40), dtype=np.float32)
    index = rng.permutation(40)[:17]
    mask = rng.random(40) < 0.5
    for rows in (index, mask, slice(3, 30)):
        np.testing.assert_array_equal(gather(a, rows), a[:, rows])
        np.testing.assert_array_equal(gather(a[0], rows), a[0][rows])
    out, expected = np.zeros((3, 40), np.float32), np.zeros((3, 40), np.float32)
    scatter(out, index, a[:, :17])
    expected[:, index] = a[:, :17]
    np.testing.assert_array_equal(out, expected)
