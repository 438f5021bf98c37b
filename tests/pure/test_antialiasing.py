"""Anti-aliasing in the pure tracer (issue 5): the jittered strata of engine/tracer/sampling.py,
UNIFORM coverage of a half-covered pixel, which pixels ADAPTIVE refines (counted
analytically for axis-aligned squares), what each edge criterion catches (object, material,
depth, normal, colour contrast), the estimate of refined pixels, and determinism across
thread counts, band sizes and render regions.

Most scenes here are seen by an orthographic camera looking straight down -Z whose pixels
are one scene unit wide, with the frame's lower-left corner at the origin: pixel (i, j)
covers [i, i + 1] x [j, j + 1], so coverage is known in closed form. Emissive white on a
black world with no lights: a sample is exactly 1 or 0.
"""

import math
from dataclasses import replace

import numpy as np
import pytest

from engine.tracer.bands import render_scene
from engine.tracer.camera import view_plane
from engine.tracer.film import Film
from engine.tracer.sampling import edge_pixels, hash_uniform, jittered_positions
from engine.tracer.scene import Camera, Lights, Materials, SceneData, Settings, Spheres
from tests.support.scenes_pure import (
    MeshBuilder,
    box,
    ground,
    icosphere,
    look_at,
    perspective_camera,
    point_light,
    sun_light,
)

# --- helpers -------------------------------------------------------------------------------

def chi_square_p_value(observed, expected):
    """Upper tail P(X >= x) of the chi-square statistic of `observed` counts, with
    len(observed) - 1 degrees of freedom (no scipy among the dependencies: the regularised
    lower incomplete gamma function by its power series, Numerical Recipes 6.2)."""
    observed = np.asarray(observed, np.float64).ravel()
    x = float(((observed - expected) ** 2 / expected).sum())
    a, half_x = (observed.size - 1) / 2.0, x / 2.0
    term = total = 1.0 / a
    k = a
    while term > total * 1e-15:
        k += 1.0
        term *= half_x / k
        total += term
    lower = total * math.exp(-half_x + a * math.log(half_x) - math.lgamma(a))
    return 1.0 - lower


def top_down_camera(width, height, near_z=10.0):
    """Orthographic camera at z = near_z looking down -Z, one scene unit per pixel, the
    frame's lower-left corner at (0, 0): film (px, py) is world (px, py)."""
    plane_min, plane_max = view_plane(width, height, 36.0, 24.0, "AUTO",
                                      ortho_scale=float(max(width, height)))
    centre = (width / 2.0, height / 2.0)
    # view_plane centres the frame; shift the camera so world = film coordinates.
    eye = (centre[0], centre[1], near_z)
    return Camera(cam_to_world=look_at(eye, (centre[0], centre[1], 0.0), up=(0.0, 1.0, 0.0)),
                  width=width, height=height, plane_min=plane_min, plane_max=plane_max,
                  orthographic=True, clip_start=0.1, clip_end=2.0 * near_z)


EMISSIVE_WHITE = dict(diffuse=(0.0, 0.0, 0.0), emission=(1.0, 1.0, 1.0), ambient=0.0)


def flat_scene(polygons, width=16, height=16, materials=(EMISSIVE_WHITE,), near_z=10.0,
               **settings):
    """Polygons [(corners (k, 3), material)] fanned into triangles, each its own object,
    seen by top_down_camera, black world, no lights."""
    vertices, faces, face_material, face_object = [], [], [], []
    for obj, (corners, material) in enumerate(polygons):
        corners = np.asarray(corners, np.float64)
        if corners.shape[1] == 2:
            corners = np.column_stack([corners, np.zeros(len(corners))])
        base = sum(len(v) for v in vertices)
        vertices.append(corners)
        for k in range(1, len(corners) - 1):
            faces.append((base, base + k, base + k + 1))
            face_material.append(material)
            face_object.append(obj)
    return SceneData(vertices=np.concatenate(vertices), faces=faces,
                     face_material=face_material,
                     materials=Materials.from_list([dict(m) for m in materials]),
                     lights=Lights.empty(), camera=top_down_camera(width, height, near_z),
                     world_color=(0.0, 0.0, 0.0), face_object=np.array(face_object, np.int32),
                     settings=Settings(**settings))


def square(x0, x1, y0, y1):
    return [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]


def square_coverage(x0, x1, y0, y1, width=16, height=16):
    """Exact area of each pixel covered by the square, (height, width), rows bottom up."""
    def overlap(a, b, size):
        lo = np.arange(size, dtype=np.float64)
        return np.clip(np.minimum(lo + 1.0, b) - np.maximum(lo, a), 0.0, 1.0)
    return np.outer(overlap(y0, y1, height), overlap(x0, x1, width))


def image(renderer):
    """Red channel of the film, (height, width), rows bottom up."""
    film = renderer.film
    return film.rgba()[:, 0].reshape(film.height, film.width)


def counts(renderer):
    film = renderer.film
    return film.count.reshape(film.height, film.width)


def neighbours_differ(mask):
    """Pixels of which an 8-connected neighbour has the other value of `mask`, both
    marked: the first-pass edges of a two-valued image."""
    h, w = mask.shape
    padded = np.pad(mask, 1, mode="edge")
    out = np.zeros_like(mask)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            shifted = padded[1 + dy:1 + dy + h, 1 + dx:1 + dx + w]
            out |= shifted != mask
    return out


# --- jitter --------------------------------------------------------------------------------

@pytest.mark.parametrize("n", [1, 2, 3, 4, 7, 16])
def test_jitter_one_sample_per_stratum_inside_the_pixel(n):
    rng = np.random.default_rng(n)
    count = 500
    x0 = rng.integers(0, 8000, count).astype(np.float64)
    y0 = rng.integers(0, 8000, count).astype(np.float64)
    ids = y0.astype(np.int64) * 65536 + x0.astype(np.int64)
    px, py, stratum = jittered_positions(x0, y0, ids, n, seed=3)
    assert px.shape == py.shape == stratum.shape == (n * n * count,)
    # Stratum-major: the s-th block of `count` samples is stratum s of every pixel.
    np.testing.assert_array_equal(stratum, np.repeat(np.arange(n * n), count))
    fx = px - np.tile(x0, n * n)
    fy = py - np.tile(y0, n * n)
    assert (fx >= 0.0).all() and (fx < 1.0).all() and (fy >= 0.0).all() and (fy < 1.0).all()
    # Sample s of a pixel lies in stratum (s % n, s // n) ...
    np.testing.assert_array_equal(np.floor(fx * n), stratum % n)
    np.testing.assert_array_equal(np.floor(fy * n), stratum // n)
    # ... so every pixel has exactly one sample in each of its n x n strata.
    cells = (np.floor(fy * n) * n + np.floor(fx * n)).reshape(n * n, count)
    np.testing.assert_array_equal(np.sort(cells, axis=0),
                                  np.repeat(np.arange(n * n)[:, None], count, axis=1))


def test_jitter_depends_only_on_seed_pixel_and_stratum():
    """Counter-based: a pixel's samples are the same whichever other pixels are asked for
    with it, in whatever order; another seed moves them all."""
    ids = np.array([7, 65536 * 3 + 11, 123456789, 42])
    x0 = np.array([7.0, 11.0, 3.0, 42.0])
    y0 = np.array([0.0, 3.0, 1883.0, 0.0])
    n = 4
    px, py, _ = jittered_positions(x0, y0, ids, n, seed=5)
    order = np.array([2, 0])
    qx, qy, _ = jittered_positions(x0[order], y0[order], ids[order], n, seed=5)
    np.testing.assert_array_equal(qx.reshape(n * n, 2), px.reshape(n * n, 4)[:, order])
    np.testing.assert_array_equal(qy.reshape(n * n, 2), py.reshape(n * n, 4)[:, order])
    rx, _, _ = jittered_positions(x0, y0, ids, n, seed=6)
    assert (rx != px).mean() > 0.99


def test_hash_uniform_is_in_the_unit_interval_with_24_bits():
    u = hash_uniform(1, np.arange(200_000), 0, 0)
    assert u.min() >= 0.0 and u.max() < 1.0
    np.testing.assert_array_equal(u * (1 << 24), np.floor(u * (1 << 24)))
    assert len(np.unique(u)) > 0.99 * len(u)


def test_jitter_is_uniform_chi_square():
    """Over 20,000 pixels (fixed seed), three chi-square tests at the 0.1 % level:
    the offset of each sample inside its stratum (pooled over strata, 10 x 10 bins), the
    position in the pixel with n = 1 (plain random sampling, 16 x 16 bins), and pairs of
    the same stratum's x jitter in consecutive pixels (8 x 8 bins: no correlation between
    neighbouring pixel ids)."""
    count, n = 20_000, 4
    xs = np.arange(count) % 200
    ys = np.arange(count) // 200
    ids = ys * 65536 + xs
    px, py, stratum = jittered_positions(xs.astype(float), ys.astype(float), ids, n, seed=11)
    ox = (px - np.tile(xs, n * n)) * n - stratum % n
    oy = (py - np.tile(ys, n * n)) * n - stratum // n
    hist, _, _ = np.histogram2d(ox, oy, bins=10, range=[[0, 1], [0, 1]])
    p_stratum = chi_square_p_value(hist, len(ox) / 100.0)

    qx, qy, _ = jittered_positions(xs.astype(float), ys.astype(float), ids, 1, seed=11)
    hist, _, _ = np.histogram2d(qx - xs, qy - ys, bins=16, range=[[0, 1], [0, 1]])
    p_pixel = chi_square_p_value(hist, count / 256.0)

    first = ox[:count]  # stratum 0 of every pixel
    hist, _, _ = np.histogram2d(first[:-1], first[1:], bins=8, range=[[0, 1], [0, 1]])
    p_pairs = chi_square_p_value(hist, (count - 1) / 64.0)
    print(f"chi-square p-values: in-stratum {p_stratum:.3f}, pixel {p_pixel:.3f}, "
          f"neighbour pairs {p_pairs:.3f}")
    for p in (p_stratum, p_pixel, p_pairs):
        assert 1e-3 < p < 1.0 - 1e-3


def test_chi_square_p_value_helper():
    """The helper against textbook quantiles: chi2(0.95; 9) = 16.919, chi2(0.999; 99) =
    148.23."""
    def statistic_counts(x, cells):
        # counts whose statistic is x for an expected count of 100 per cell
        obs = np.full(cells, 100.0)
        obs[0] += math.sqrt(x * 100.0 / 2.0)
        obs[1] -= math.sqrt(x * 100.0 / 2.0)
        return obs
    assert chi_square_p_value(statistic_counts(16.919, 10), 100.0) == pytest.approx(0.05, abs=1e-4)
    p_99 = chi_square_p_value(statistic_counts(148.23, 100), 100.0)
    assert p_99 == pytest.approx(1e-3, abs=2e-5)


# --- UNIFORM: coverage ---------------------------------------------------------------------

def test_uniform_half_covered_pixels_are_one_half():
    """A white square on black with its edges through pixel middles (UNIFORM, n = 16):
    edge pixels are half covered, 0.5 +- 0.05; corners a quarter; inside 1, outside 0."""
    x0, x1, y0, y1 = 4.5, 11.5, 3.5, 12.5
    renderer = render_scene(flat_scene([(square(x0, x1, y0, y1), 0)],
                                       antialiasing="UNIFORM", samples=16))
    value, coverage = image(renderer), square_coverage(x0, x1, y0, y1)
    half = coverage == 0.5
    assert half.sum() == 2 * 6 + 2 * 8
    assert np.abs(value[half] - 0.5).max() <= 0.05
    assert np.abs(value[coverage == 0.25] - 0.25).max() <= 0.05
    np.testing.assert_array_equal(value[coverage == 1.0], 1.0)
    np.testing.assert_array_equal(value[coverage == 0.0], 0.0)
    np.testing.assert_array_equal(counts(renderer), 256.0)


def test_uniform_diagonal_edge_halves_pixels():
    """A triangle whose long edge is the diagonal y = x of the frame: every pixel on the
    diagonal is cut into two halves crossing 16 of its strata, so its jittered estimate is
    random; it must still be 0.5 +- 0.05."""
    scene = flat_scene([([(0.0, 0.0), (16.0, 0.0), (16.0, 16.0)], 0)],
                       antialiasing="UNIFORM", samples=16)
    value = image(render_scene(scene))
    diagonal = np.diag(value)
    print(f"diagonal pixels: {np.round(diagonal, 4)}")
    assert np.abs(diagonal - 0.5).max() <= 0.05
    below = np.tril(np.ones((16, 16), bool), -1)  # rows bottom up: y < x is below
    np.testing.assert_array_equal(value[below], 0.0)
    np.testing.assert_array_equal(value[below.T], 1.0)
    # Unbiased: the mean over the 16 diagonal pixels is much closer still.
    assert abs(diagonal.mean() - 0.5) <= 0.01


def test_uniform_matches_exact_area_coverage():
    """A square in general position (edges at .3 and .7): every pixel within 0.03 of its
    exact covered area (n = 16)."""
    x0, x1, y0, y1 = 3.3, 12.7, 5.7, 9.3
    value = image(render_scene(flat_scene([(square(x0, x1, y0, y1), 0)],
                                          antialiasing="UNIFORM", samples=16)))
    assert np.abs(value - square_coverage(x0, x1, y0, y1)).max() <= 0.03


# --- ADAPTIVE: which pixels are refined ----------------------------------------------------

@pytest.mark.parametrize("x0, x1, y0, y1", [
    (5.0, 11.0, 4.0, 12.0),  # edges on pixel boundaries
    (4.3, 11.7, 4.3, 11.7),  # edges inside pixels whose centres the square covers
    (2.2, 9.6, 5.1, 13.9),
    (5.7, 11.3, 5.7, 11.3),  # edges inside pixels whose centres it misses
])
def test_adaptive_refines_exactly_the_pixels_at_the_edge(x0, x1, y0, y1):
    """The first pass sees the pixels whose centre the square covers, a kx x ky block.
    Refined with n x n samples, and nothing else: every pixel the square's boundary
    crosses, and the pixels either side of the first pass's edge, marked in pairs of
    8-connected neighbours (Mitchell 1987): the block's ring, 2 kx + 2 ky - 4 pixels, and
    the ring around it, corners included, 2 kx + 2 ky + 4; 4 (kx + ky) in all."""
    n = 4
    renderer = render_scene(flat_scene([(square(x0, x1, y0, y1), 0)],
                                       antialiasing="ADAPTIVE", samples=n))
    centres = np.arange(16) + 0.5
    inside_x = (centres > x0) & (centres < x1)
    inside_y = (centres > y0) & (centres < y1)
    kx, ky = int(inside_x.sum()), int(inside_y.sum())
    expected = 4 * (kx + ky)
    assert renderer.refined_pixels == expected
    refined = counts(renderer) == n * n
    assert refined.sum() == expected
    assert set(np.unique(counts(renderer))) == {1.0, float(n * n)}
    first_pass = np.outer(inside_y, inside_x)
    np.testing.assert_array_equal(refined, neighbours_differ(first_pass))
    # Every pixel the boundary crosses is among them, the corner pixels whose centre and
    # whose 4-neighbours' centres all miss the square included (5.7 .. 11.3: 9 % covered).
    coverage = square_coverage(x0, x1, y0, y1)
    partial = (coverage > 0.0) & (coverage < 1.0)
    assert refined[partial].all(), f"{int((partial & ~refined).sum())} edge pixels unrefined"
    # Camera rays: one per pixel, then n x n for each refined pixel.
    assert renderer.accel.stats.rays["camera"] == 16 * 16 + expected * n * n


def test_adaptive_corner_pixels_converge_to_their_coverage():
    """The square 5.7 .. 11.3 covers 9 % of each corner pixel, 21 % or 49 % of other edge
    pixels: refined with n = 8, each is within 0.06 of its exact coverage (the first pass
    alone gave 0 or 1)."""
    x0 = y0 = 5.7
    x1 = y1 = 11.3
    value = image(render_scene(flat_scene([(square(x0, x1, y0, y1), 0)],
                                          antialiasing="ADAPTIVE", samples=8)))
    coverage = square_coverage(x0, x1, y0, y1)
    assert np.abs(value - coverage).max() <= 0.06
    assert np.abs(value[5, 5] - 0.09) <= 0.03


def test_adaptive_estimate_is_uniform_where_refined_and_the_first_pass_elsewhere():
    """Refined pixels drop their first-pass sample and get exactly UNIFORM's n x n samples
    (same positions, same order: bit for bit UNIFORM's value); the rest keep the centre
    sample (bit for bit NONE's value). The estimate of a refined pixel is therefore
    UNIFORM's, unbiased."""
    scene = mixed_scene()
    films = {}
    for mode in ("NONE", "UNIFORM", "ADAPTIVE"):
        s = replace(scene, settings=replace(scene.settings, antialiasing=mode, samples=3))
        renderer = render_scene(s)
        films[mode] = (renderer.film.rgba(), renderer.film.count.copy(), renderer)
    rgba, count, renderer = films["ADAPTIVE"]
    refined = count == 9
    assert 0.05 < refined.mean() < 0.6, refined.mean()
    assert renderer.refined_pixels == refined.sum()
    np.testing.assert_array_equal(rgba[refined], films["UNIFORM"][0][refined])
    np.testing.assert_array_equal(rgba[~refined], films["NONE"][0][~refined])
    np.testing.assert_array_equal(count[~refined], 1.0)
    np.testing.assert_array_equal(films["UNIFORM"][1], 9.0)
    np.testing.assert_array_equal(films["NONE"][1], 1.0)


# --- ADAPTIVE: what counts as an edge ------------------------------------------------------

def test_depth_jump_within_one_object_is_an_edge():
    """One object, one emissive material (the first pass sees no contrast), two levels 3
    units apart: the step is a depth jump (> 10 % of the nearer depth) and is refined."""
    scene = flat_scene([(square(0, 8, 0, 16), 0), (square(8, 16, 0, 16), 0)],
                       antialiasing="ADAPTIVE", samples=2)
    scene.vertices[4:, 2] = 3.0  # right half nearer the camera: depth 7 against 10
    scene.face_object[:] = 0
    refined = counts(render_scene(scene)) == 4
    np.testing.assert_array_equal(np.flatnonzero(refined.any(axis=0)), [7, 8])
    assert refined[:, 7:9].all()


def test_normal_jump_within_one_object_is_an_edge():
    """A ridge: two faces of one emissive object meet at x = 8, tilted +-40 degrees
    (normals 80 degrees apart, past acos 0.9 = 25.8 degrees), seen from 50 units up. No
    contrast anywhere, and the depth changes smoothly (0.84 per pixel, far below 10 % of
    ~45): only the normal turns, between columns 7 and 8."""
    top = 8.0 * math.tan(math.radians(40.0))
    left = [(0, 0, 0), (8, 0, top), (8, 16, top), (0, 16, 0)]
    right = [(8, 0, top), (16, 0, 0), (16, 16, 0), (8, 16, top)]
    scene = flat_scene([(left, 0), (right, 0)], near_z=50.0, antialiasing="ADAPTIVE",
                       samples=2)
    scene.face_object[:] = 0
    renderer = render_scene(scene)
    np.testing.assert_array_equal(image(renderer), 1.0)
    refined = counts(renderer) == 4
    np.testing.assert_array_equal(np.flatnonzero(refined.any(axis=0)), [7, 8])
    assert refined[:, 7:9].all()


def sunlit_plane_with_shadow(threshold):
    """A grey plane (one object, one material) under a sun, and a blocker the camera cannot
    see (at z = 12, behind the camera at z = 10) whose shadow covers x < 14 - 12 * 0.5 = 8:
    a contrast-only edge down the middle of the frame."""
    mats = Materials.from_list([dict(diffuse=(0.5, 0.5, 0.5), ambient=0.0)])
    vertices = np.array([(-10, -10, 0), (30, -10, 0), (30, 30, 0), (-10, 30, 0),
                         (-20, -20, 12), (14, -20, 12), (14, 40, 12), (-20, 40, 12)],
                        np.float64)
    lights = Lights.from_list([sun_light((-0.5, 0.0, -1.0), (1.0, 1.0, 1.0), 2.0)])
    return SceneData(vertices=vertices, faces=[[0, 1, 2], [0, 2, 3], [4, 6, 5], [4, 7, 6]],
                     face_material=[0, 0, 0, 0], materials=mats, lights=lights,
                     camera=top_down_camera(16, 16), world_color=(0.0, 0.0, 0.0),
                     face_object=np.array([0, 0, 1, 1], np.int32),
                     settings=Settings(antialiasing="ADAPTIVE", samples=2,
                                       adaptive_threshold=threshold))


def test_shadow_boundary_is_refined_by_contrast():
    """The shadow edge on one plane differs in colour only: refined at the default
    threshold (columns 7 and 8, either side of x = 8), not when the threshold is above the
    shadow's contrast."""
    renderer = render_scene(sunlit_plane_with_shadow(0.05))
    value = image(renderer)
    lit, dark = value[:, 9:].min(), value[:, :7].max()
    assert dark == 0.0 and lit > 0.1, (dark, lit)  # the blocker is not seen; its shadow is
    refined = counts(renderer) == 4
    np.testing.assert_array_equal(np.flatnonzero(refined.any(axis=0)), [7, 8])
    assert refined[:, 7:9].all()
    assert render_scene(sunlit_plane_with_shadow(lit + 0.01)).refined_pixels == 0


def test_material_boundary_within_one_object_is_an_edge():
    """A change of material between first-pass neighbours is an edge whatever the colour
    contrast: one object, emissions 0.2 and 0.6 meeting at x = 8.3, threshold 0.5 (above
    the 0.4 contrast): columns 7 and 8 are refined."""
    grey = dict(diffuse=(0.0, 0.0, 0.0), emission=(0.2, 0.2, 0.2), ambient=0.0)
    light = dict(diffuse=(0.0, 0.0, 0.0), emission=(0.6, 0.6, 0.6), ambient=0.0)
    scene = flat_scene([(square(0, 8.3, 0, 16), 0), (square(8.3, 16, 0, 16), 1)],
                       materials=(grey, light), antialiasing="ADAPTIVE", samples=2,
                       adaptive_threshold=0.5)
    scene.face_object[:] = 0
    refined = counts(render_scene(scene)) == 4
    np.testing.assert_array_equal(np.flatnonzero(refined.any(axis=0)), [7, 8])
    assert refined.sum() == 32
    # One material on both halves: no edge at all (contrast 0).
    scene.face_material[:] = 0
    assert render_scene(scene).refined_pixels == 0


def test_edge_pixels_marks_both_sides_and_nothing_on_flat_regions():
    """edge_pixels on a hand-made first pass (6 x 4, rows bottom up): a colour step is
    marked on both sides; the row next to the background is marked with the background
    row; equal neighbours elsewhere, misses next to misses included, are not edges."""
    w, h = 6, 4
    colour = np.zeros((3, w * h), np.float32)
    colour[:, [3, 4, 5]] = 0.5  # row 0, x = 3..5
    object_id = np.zeros(w * h, np.int32)
    object_id[12:] = -1  # rows 2 and 3 are background
    depth = np.where(object_id >= 0, 5.0, np.inf).astype(np.float32)
    normal = np.zeros((3, w * h), np.float32)
    normal[2, object_id >= 0] = 1.0
    edges = edge_pixels(w, h, colour, object_id, depth, normal, 0.05).reshape(h, w)
    expected = np.zeros((h, w), bool)
    expected[0, 2:] = True  # the step between x = 2 and 3, and x = 3..5 against row 1
    expected[1, :] = True  # row 1: x = 3..5 against row 0, all against the background
    expected[2, :] = True  # the background against row 1
    np.testing.assert_array_equal(edges, expected)
    # A threshold above the step's contrast leaves the colour step out.
    edges = edge_pixels(w, h, colour, object_id, depth, normal, 0.6).reshape(h, w)
    assert not edges[0].any() and edges[1].all() and edges[2].all() and not edges[3].any()


# --- determinism ---------------------------------------------------------------------------

def mixed_scene():
    """Everything that splits or extends a camera sample: a mirror icosphere, an analytic
    glass sphere with absorption, a glossy box, a ground, a point light and a sun
    (perspective, 48 x 36)."""
    mats = Materials.from_list([
        dict(name="ground", diffuse=(0.6, 0.6, 0.55)),
        dict(name="red", diffuse=(0.8, 0.2, 0.15), specular=(0.4, 0.4, 0.4), shininess=40.0),
        dict(name="mirror", diffuse=(0.05, 0.05, 0.05), mirror=(0.8, 0.8, 0.8)),
        dict(name="glass", diffuse=(0.0, 0.0, 0.0), transmission=True, ior=1.5,
             absorption_color=(0.5, 0.9, 0.7)),
    ])
    ball = icosphere((0.8, 0.3, 0.5), 0.5, 1)
    mesh = (MeshBuilder()
            .add(ground(4.0), 0)
            .add(box((-1.0, 0.6, 0.5), (0.8, 0.8, 1.0), yaw_degrees=25.0), 1)
            .add(ball[:2], 2, corner_normals=ball[2]))
    lights = Lights.from_list([point_light((2.5, -3.0, 3.5), (1.0, 0.9, 0.8), 500.0),
                               sun_light((0.4, 0.7, -0.6), (0.5, 0.6, 0.9), 0.8)])
    camera = perspective_camera((0.5, -5.0, 2.4), (0.0, 0.0, 0.5), lens=40.0)
    scene = mesh.scene(mats, lights, camera, world=(0.05, 0.06, 0.08), smooth=True)
    scene.face_object[:] = np.repeat([0, 1, 2], [2, 12, len(ball[1])])
    spheres = Spheres.from_list([dict(centre=(-0.2, -1.0, 0.4), radius=0.4, material=3)])
    spheres.object_id[:] = 3
    return replace(scene, spheres=spheres)


def film_state(renderer):
    film = renderer.film
    return {"rgb_sum": film.rgb_sum.copy(), "alpha_sum": film.alpha_sum.copy(),
            "count": film.count.copy(), "depth": film.depth.copy(), "rgba": film.rgba()}


@pytest.mark.parametrize("mode", ["UNIFORM", "ADAPTIVE"])
def test_identical_across_threads_and_chunk_sizes(mode):
    """The same seed, scene and settings give the same film bit for bit whatever the
    thread count and the band / refinement-group size."""
    scene = mixed_scene()
    states, bands = [], set()
    for threads, chunk in ((1, 1 << 15), (2, 200), (3, 2000)):
        settings = replace(scene.settings, antialiasing=mode, samples=3, threads=threads,
                           chunk_rays=chunk)
        renderer = render_scene(replace(scene, settings=settings))
        bands.add(len(renderer.bands))
        states.append(film_state(renderer))
    assert len(bands) >= 2  # the band layout did change
    for other in states[1:]:
        for key in states[0]:
            np.testing.assert_array_equal(other[key], states[0][key], err_msg=key)


def test_the_seed_changes_the_samples_not_the_edges():
    scene = mixed_scene()

    def render(seed, mode="UNIFORM"):
        settings = replace(scene.settings, antialiasing=mode, samples=3, seed=seed)
        return render_scene(replace(scene, settings=settings))

    a, b = render(1), render(2)
    differs = np.any(a.film.rgba() != b.film.rgba(), axis=1)
    assert 0.05 < differs.mean() < 0.9  # edges move; flat, evenly lit regions may not
    np.testing.assert_array_equal(render(1).film.rgba(), a.film.rgba())
    assert render(1, "ADAPTIVE").refined_pixels == render(2, "ADAPTIVE").refined_pixels


def test_uniform_render_region_is_the_full_frame_cropped():
    """Jitter is seeded by the frame-wide pixel number: a render region traces the same
    samples as the full frame in its pixels (UNIFORM; ADAPTIVE sees fewer neighbours at
    the region's border)."""
    scene = mixed_scene()
    settings = replace(scene.settings, antialiasing="UNIFORM", samples=3)
    full = render_scene(replace(scene, settings=settings)).film
    region = (7, 5, 40, 29)
    cropped = render_scene(replace(scene, settings=settings,
                                   camera=replace(scene.camera, region=region))).film
    x0, y0, x1, y1 = region
    full_rgba = full.rgba().reshape(36, 48, 4)[y0:y1, x0:x1]
    np.testing.assert_array_equal(cropped.rgba().reshape(y1 - y0, x1 - x0, 4), full_rgba)


# --- modes, counts and the Samples pass ----------------------------------------------------

def test_sample_counts_and_camera_rays_per_mode():
    scene = mixed_scene()
    pixels = 48 * 36
    for mode, n in (("NONE", 4), ("UNIFORM", 4), ("UNIFORM", 1), ("ADAPTIVE", 1)):
        renderer = render_scene(replace(scene, settings=replace(
            scene.settings, antialiasing=mode, samples=n)))
        per_pixel = n * n if mode == "UNIFORM" else 1
        np.testing.assert_array_equal(renderer.film.count, per_pixel)
        np.testing.assert_array_equal(renderer.film.samples_pass(), per_pixel)
        assert renderer.film.samples_pass().shape == (pixels, 1)
        assert renderer.accel.stats.rays["camera"] == pixels * per_pixel
        assert renderer.refined_pixels == 0
    # samples = 1 is NONE whatever the mode: the centre ray, not a jittered one.
    none = render_scene(replace(scene, settings=replace(scene.settings, antialiasing="NONE")))
    one = render_scene(replace(scene, settings=replace(scene.settings, antialiasing="UNIFORM",
                                                       samples=1)))
    np.testing.assert_array_equal(one.film.rgba(), none.film.rgba())


def test_depth_output_traces_one_centre_ray_per_pixel():
    scene = mixed_scene()
    for mode in ("UNIFORM", "ADAPTIVE"):
        renderer = render_scene(replace(scene, settings=replace(
            scene.settings, antialiasing=mode, samples=4, output="DEPTH")))
        assert renderer.mode == "NONE"
        assert renderer.accel.stats.rays["camera"] == 48 * 36
        np.testing.assert_array_equal(renderer.film.count, 1.0)


def test_film_reset_forgets_samples_but_keeps_the_nearest_depth():
    film = Film((0, 0, 2, 1))

    class Samples:
        rgb = np.ones((3, 2), np.float32)
        alpha = np.ones(2, np.float32)
        depth = np.array([3.0, 4.0], np.float32)

    film.add_stratum(slice(None), Samples)
    film.reset(np.array([1]))
    np.testing.assert_array_equal(film.count, [1.0, 0.0])
    np.testing.assert_array_equal(film.rgb_sum[:, 1], 0.0)
    np.testing.assert_array_equal(film.depth, [3.0, 4.0])


class _SlowZerosInWorkers:
    """Stands in for numpy inside engine.tracer.film: np.zeros called from a worker thread sleeps
    first (releasing the GIL), which widens the window between the first-pass buffers'
    allocations in Film.keep_first_pass to 0.3 s; everything else is numpy itself."""

    def __init__(self, module):
        self._np = module

    def __getattr__(self, name):
        return getattr(self._np, name)

    def zeros(self, *args, **kwargs):
        import threading
        import time

        if threading.current_thread() is not threading.main_thread():
            time.sleep(0.3)
        return self._np.zeros(*args, **kwargs)


def test_first_pass_buffers_are_safe_with_concurrent_bands(monkeypatch):
    """Four bands finishing together on four threads while numpy allocations in workers
    are slow: the adaptive first-pass buffers must exist before the workers start (a lazy
    allocation by the first worker to finish once raced with the second: TypeError, or a
    band's first pass silently lost). The render equals the single-thread one."""
    import engine.tracer.film

    scene = mixed_scene()
    settings = replace(scene.settings, antialiasing="ADAPTIVE", samples=2)
    expected = render_scene(replace(scene, settings=replace(settings, threads=1)))
    monkeypatch.setattr(engine.tracer.film, "np", _SlowZerosInWorkers(np))
    # Four bands of 9 rows on four threads: they finish together, one allocates slowly.
    raced = render_scene(replace(scene, settings=replace(settings, threads=4,
                                                         chunk_rays=48 * 9)))
    np.testing.assert_array_equal(raced.film.rgba(), expected.film.rgba())


def test_a_work_item_traces_about_chunk_rays_camera_rays(monkeypatch):
    """chunk_rays bounds the camera rays of one work item in every mode (at least one row
    of pixels): UNIFORM bands hold chunk_rays / n^2 pixels. Bands of chunk_rays pixels
    under UNIFORM once traced n^2 times that in one batch: 4.9 GB and 39 s for one band of
    the showcase at n = 16, against 0.4 GB and 21 s in bands of 32k rays."""
    import engine.tracer.bands

    batches = []
    original = engine.tracer.bands.trace_camera_samples

    def counting(scene, accel, px, py, plan=None):
        batches.append(len(px))
        return original(scene, accel, px, py, plan)

    monkeypatch.setattr(engine.tracer.bands, "trace_camera_samples", counting)
    scene = mixed_scene()
    n, chunk = 4, 1000
    for mode in ("ADAPTIVE", "UNIFORM"):
        batches.clear()
        render_scene(replace(scene, settings=replace(scene.settings, antialiasing=mode,
                                                     samples=n, chunk_rays=chunk)))
        # At least one whole row of n x n samples per band.
        limit = max(chunk, 48 * n * n)
        assert max(batches) <= limit, (mode, max(batches), limit)
