"""The performance rewrites of issue 9 compute exactly what they replaced: windowed edge
detection against the whole-frame version, the (12, S) matrix rows against (S, 4, 4)
matrices, the gather helpers against numpy's fancy indexing, and the export's flat corner
normals against the fancy-indexed cross product."""

import numpy as np
import pytest

from engine.tracer.sampling import EDGE_WINDOW_ROWS, NEIGHBOUR_OFFSETS, edge_pixels, pair_slices
from engine.tracer.spheres import intersect_unit_spheres, matrix_rows, transform_rays
from engine.tracer.vec import gather, scatter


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


def random_spheres(rng, count, spread):
    """Random ellipsoids in a cube of half-size `spread`; spread < 0: a 3 x 3 x 3 lattice of
    small isolated ones, |spread| apart (rays miss one and hit the next)."""
    from engine.tracer.scene import Spheres

    rows = []
    for i in range(count):
        m = np.eye(4)
        rotation = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        if spread < 0:
            m[:3, :3] = rotation @ np.diag(rng.uniform(0.2, 0.5, 3))
            m[:3, 3] = (np.array([i % 3, i // 3 % 3, i // 9]) - 1.0) * -spread
        else:
            m[:3, :3] = rotation @ np.diag(rng.uniform(0.2, 1.2, 3))
            m[:3, 3] = rng.uniform(-spread, spread, 3)
        rows.append(dict(matrix=m, material=0))
    return Spheres.from_list(rows)


@pytest.mark.parametrize("seed, count, spread", [(0, 3, 4.0), (1, 8, 1.0), (2, 12, 0.3),
                                                 (3, 80, 3.0), (4, 1, 0.0), (5, 27, -1.5)])
@pytest.mark.parametrize("broad_phase", ["proxy walk", "all pairs"])
def test_sphere_walk_equals_brute_force(seed, count, spread, broad_phase):
    """The broad phase's shortcuts (origin containment only where proxies overlap, the walk
    resuming past a missed isolated proxy, state only for rays that met a proxy, shadow rays
    stopping at the first hit) find what testing every ray against every sphere finds, for
    rays starting anywhere: outside, inside proxies, inside spheres."""
    from engine.tracer.spheres import SphereSet

    rng = np.random.default_rng(seed)
    spheres = random_spheres(rng, count, spread)
    sphere_set = SphereSet(spheres, all_pairs_max=0 if broad_phase == "proxy walk" else count)
    assert sphere_set.all_pairs == (broad_phase == "all pairs")
    n = 3000
    centres = spheres.object_to_world[:, :3, 3]
    directions = rng.normal(size=(3, n))
    directions /= np.linalg.norm(directions, axis=0)
    if count <= 64:
        # Half the origins near a sphere's centre (inside it or its proxy), half anywhere.
        origins = rng.uniform(-abs(spread) - 2, abs(spread) + 2, (3, n))
        near = rng.random(n) < 0.5
        pick = rng.integers(0, count, n)
        origins[:, near] = centres[pick[near]].T + rng.normal(scale=0.6, size=(3, near.sum()))
    else:
        # A crowd tests origin containment only for its large proxies (spheres.py:
        # large_proxies; a ray inside a small one is leaving that sphere): rays from outside
        # aimed through the crowd, whose proxies overlap.
        origins = -directions * (2.0 * spread + 8.0) + rng.normal(scale=1.0, size=(3, n))
    t_max = np.where(rng.random(n) < 0.5, 1e30, rng.uniform(0.05, 5.0, n))
    every = np.stack([intersect_unit_spheres(origins, directions,
                                             np.repeat(spheres.world_to_object[s:s + 1], n,
                                                       axis=0), 0.0, t_max)
                      for s in range(count)])
    nearest = np.where(np.isfinite(every).any(axis=0), every.argmin(axis=0), -1)
    t, sphere, _ = sphere_set.nearest_hits(origins, directions, t_max)
    assert (nearest >= 0).sum() > n // 10  # the rays do meet spheres
    np.testing.assert_array_equal(sphere, nearest)
    hit = nearest >= 0
    np.testing.assert_allclose(t[hit], every.min(axis=0)[hit], rtol=1e-12)
    blocked, _ = sphere_set.any_hit(np.ascontiguousarray(origins.T, np.float32),
                                    np.ascontiguousarray(directions.T, np.float32), t_max)
    # Shadow rays are float32 in Embree's layout: compare with the same rays brute force.
    o32 = np.ascontiguousarray(origins.T, np.float32).T.astype(np.float64)
    d32 = np.ascontiguousarray(directions.T, np.float32).T.astype(np.float64)
    any32 = np.stack([intersect_unit_spheres(o32, d32,
                                             np.repeat(spheres.world_to_object[s:s + 1], n,
                                                       axis=0), 0.0, t_max)
                      for s in range(count)])
    np.testing.assert_array_equal(blocked, np.isfinite(any32).any(axis=0))


def test_flat_corner_normals_equal_the_fancy_indexed_cross_product():
    from engine.tracer.geometry import flat_corner_normals
    rng = np.random.default_rng(7)
    world = rng.normal(size=(4000, 3)) * 10.0 ** rng.uniform(-3, 3, size=(4000, 1))
    faces = rng.integers(0, 4000, size=(9000, 3)).astype(np.int32)
    faces[:10, 1] = faces[:10, 0]  # degenerate: a zero normal, not a NaN
    tri = world[faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    expected = np.repeat(n[:, None, :], 3, axis=1).astype(np.float32)
    np.testing.assert_array_equal(flat_corner_normals(world, faces), expected)
    assert flat_corner_normals(world, faces[:0]).shape == (0, 3, 3)


def test_few_spheres_take_the_all_pairs_pass_and_many_the_proxy_walk():
    """SphereSet's rule (docs/spheres.md): up to ALL_PAIRS_MAX spheres, or up to
    ALL_PAIRS_OVERLAPPING when proxies overlap, every ray meets every sphere; more walk the
    proxies. The all-pairs pass counts the pairs it tests and makes no proxy query."""
    from engine.tracer.scene import Spheres
    from engine.tracer.spheres import SphereSet

    def row_of(count, pitch):
        return Spheres.from_list([dict(centre=(pitch * i, 0.0, 0.0), radius=1.0, material=0)
                                  for i in range(count)])

    apart, overlapping = 10.0, 1.0
    assert SphereSet(row_of(SphereSet.ALL_PAIRS_MAX, apart)).all_pairs
    assert not SphereSet(row_of(SphereSet.ALL_PAIRS_MAX + 1, apart)).all_pairs
    assert SphereSet(row_of(SphereSet.ALL_PAIRS_OVERLAPPING, overlapping)).all_pairs
    assert not SphereSet(row_of(SphereSet.ALL_PAIRS_OVERLAPPING + 1, overlapping)).all_pairs
    few = SphereSet(row_of(3, apart))
    origins = np.array([[-5.0, 0.0, 0.0], [-5.0, 0.0, 5.0]]).T
    directions = np.array([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]]).T
    few.recorded = []
    rows, t, sphere, traced = few.sphere_hits(origins, directions, np.full(2, np.inf))
    assert list(rows) == [0] and t[0] == 4.0 and sphere[0] == 0
    assert traced == 3 and few.recorded == []  # the first ray near all three, no query


def test_a_render_keeps_freed_memory_mapped(monkeypatch):
    """BandRenderer raises glibc's trim and mmap thresholds once per process (allocator.py),
    so numpy's 64k-ray temporaries reuse mapped pages instead of faulting fresh ones."""
    import ctypes.util

    from engine.tracer import allocator
    from engine.tracer.bands import BandRenderer
    from tests.support.scenes_pure import boxes_point_lights

    monkeypatch.setattr(allocator, "_applied", None)
    BandRenderer(boxes_point_lights())
    glibc = "libc.so" in (ctypes.util.find_library("c") or "")
    assert allocator._applied is glibc
    monkeypatch.setattr(allocator, "_mallopt_all", lambda settings: 1 / 0)  # not called again
    assert allocator.retain_freed_memory() is glibc
