"""Focused tests of the pure tracer's parts: the view plane, ray-origin offsets and
self-shadowing, the spot cone, the film, and determinism across threads and band sizes."""

import math
from dataclasses import replace

import numpy as np
import pytest

from engine.tracer.accel import TriangleTable
from engine.tracer.bands import render_scene
from engine.tracer.camera import generate_camera_rays, region_pixel_centres, view_plane
from engine.tracer.film import Film
from engine.tracer.integrate import CameraSamples
from engine.tracer.interaction import offset_ray_origin, triangle_interaction
from engine.tracer.lights import spot_attenuation
from engine.tracer.scene import Lights, Materials
from tests.support.scenes_pure import (
    SCENES,
    MeshBuilder,
    perspective_camera,
    point_light,
    quad,
    sun_light,
    tangent_frame,
)

# --- view plane: Blender's BKE_camera_params_compute_viewplane, by hand ----------------------

def assert_plane(actual, expected):
    np.testing.assert_allclose(np.ravel(actual), np.ravel(expected), rtol=0, atol=1e-12)


def test_view_plane_auto_fit_landscape_is_horizontal():
    # 36 mm sensor across the 48 px width, 50 mm lens: half-width 0.36, half-height 0.27.
    assert_plane(view_plane(48, 36, 36.0, 24.0, "AUTO", lens=50.0),
                 ((-0.36, -0.27), (0.36, 0.27)))


def test_view_plane_auto_fit_portrait_is_vertical():
    # AUTO fits sensor_width to the larger side, here the 48 px height.
    assert_plane(view_plane(36, 48, 36.0, 24.0, "AUTO", lens=50.0),
                 ((-0.27, -0.36), (0.27, 0.36)))


def test_view_plane_explicit_fits():
    # VERTICAL uses sensor_height over the height: half-height 0.5 * 24 / 50 = 0.24.
    assert_plane(view_plane(48, 36, 36.0, 24.0, "VERTICAL", lens=50.0),
                 ((-0.32, -0.24), (0.32, 0.24)))
    # HORIZONTAL uses sensor_width over the width even on a portrait frame.
    assert_plane(view_plane(36, 48, 36.0, 24.0, "HORIZONTAL", lens=50.0),
                 ((-0.36, -0.48), (0.36, 0.48)))


def test_view_plane_shift_is_in_units_of_the_fitted_side():
    # Full width 0.72; shift (0.1, -0.2) moves the plane by (0.072, -0.144).
    assert_plane(view_plane(48, 36, 36.0, 24.0, "AUTO", lens=50.0, shift=(0.1, -0.2)),
                 ((-0.288, -0.414), (0.432, 0.126)))


def test_view_plane_pixel_aspect_stretches_y():
    # Aspect y/x = 2: 36 rows look like 72, so AUTO turns vertical; pixels are 0.01 x 0.02.
    assert_plane(view_plane(48, 36, 36.0, 24.0, "AUTO", lens=50.0, pixel_aspect=(1.0, 2.0)),
                 ((-0.24, -0.36), (0.24, 0.36)))
    # Aspect x = 2 widens the frame: still horizontal, and y shrinks by 1/2.
    assert_plane(view_plane(48, 36, 36.0, 24.0, "AUTO", lens=50.0, pixel_aspect=(2.0, 1.0)),
                 ((-0.36, -0.135), (0.36, 0.135)))


def test_view_plane_orthographic():
    assert_plane(view_plane(48, 36, 36.0, 24.0, "AUTO", ortho_scale=6.0),
                 ((-3.0, -2.25), (3.0, 2.25)))
    assert_plane(view_plane(36, 48, 36.0, 24.0, "AUTO", ortho_scale=6.0, shift=(0.5, 0.0)),
                 ((0.75, -3.0), (5.25, 3.0)))


def test_camera_rays_through_pixel_centres():
    """A 2 x 2 film on the plane [-0.5, 0.5]^2 of a camera at (1, 2, 3) looking down -Z:
    pixel (0, 0) is the bottom-left one and its centre maps to (-0.25, -0.25, -1)."""
    camera = perspective_camera((1.0, 2.0, 3.0), (1.0, 2.0, 0.0), up=(0.0, 1.0, 0.0),
                                clip=(0.5, 10.0))
    camera = replace(camera, width=2, height=2, plane_min=(-0.5, -0.5), plane_max=(0.5, 0.5),
                     region=None)
    px, py = region_pixel_centres(0, 0, 2, 2)
    origins, directions, t_max, cos_axis = generate_camera_rays(camera, px, py)
    local = np.array([[-0.25, -0.25, -1.0], [0.25, -0.25, -1.0],
                      [-0.25, 0.25, -1.0], [0.25, 0.25, -1.0]])
    cos = 1.0 / np.linalg.norm(local, axis=1)
    # Float32 tolerances: Embree takes float32 rays, so the engine may build them so.
    np.testing.assert_allclose(directions, (local * cos[:, None]).T, atol=1e-6)
    np.testing.assert_allclose(origins, ((1.0, 2.0, 3.0) + 0.5 * local).T, atol=1e-6)
    np.testing.assert_allclose(t_max, 9.5 / cos, rtol=1e-6)
    np.testing.assert_allclose(cos_axis, cos, rtol=1e-6)


def test_orthographic_rays_start_on_the_clip_plane():
    camera = perspective_camera((0.0, 0.0, 5.0), (0.0, 0.0, 0.0), up=(0.0, 1.0, 0.0),
                                clip=(0.5, 10.0))
    camera = replace(camera, width=2, height=1, plane_min=(-2.0, -1.0), plane_max=(2.0, 1.0),
                     orthographic=True, region=None)
    origins, directions, t_max, _ = generate_camera_rays(camera, *region_pixel_centres(0, 0, 2, 1))
    np.testing.assert_allclose(origins, [[-1.0, 1.0], [0.0, 0.0], [4.5, 4.5]], atol=1e-6)
    np.testing.assert_allclose(directions, [[0.0, 0.0], [0.0, 0.0], [-1.0, -1.0]], atol=1e-6)
    np.testing.assert_allclose(t_max, [9.5, 9.5], rtol=1e-6)


# --- offset ray origins ------------------------------------------------------------------

def interactions_on(vertices, faces, u, v, directions):
    """The engine's SurfaceInteraction of hits at barycentrics (u, v) on each face."""
    vertices = np.asarray(vertices, np.float32)
    faces = np.asarray(faces, np.int32)
    prim = np.arange(len(faces), dtype=np.int32)
    return triangle_interaction(TriangleTable(vertices, faces), np.zeros(len(faces), np.int32),
                                prim, np.asarray(u, np.float32), np.asarray(v, np.float32),
                                np.asarray(directions, np.float64),
                                np.ones(len(faces), np.float32))


def signed_plane_distance(vertices, faces, points):
    """Signed distance of (3, N) points from each face's plane, along the face's normal
    cross(p1 - p0, p2 - p0), in float64 from the float32 corners the tracer sees."""
    tri = np.asarray(vertices, np.float32).astype(np.float64)[np.asarray(faces)]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    offset = np.asarray(points, np.float64).T - tri[:, 0]
    return np.einsum("ij,ij->i", offset, n), n.T


@pytest.mark.parametrize("scale", [1e-3, 1.0, 1e3, 1e5])
def test_offset_origin_is_strictly_on_the_requested_side(scale):
    rng = np.random.default_rng(int(scale * 1000) % 2**32)
    n = 2000
    centre = rng.uniform(-1.0, 1.0, 3) * scale
    size = scale * rng.choice([1e-3, 1.0, 30.0], (n, 1, 1))  # tiny, unit and huge triangles
    corners = centre + rng.normal(size=(n, 3, 3)) * size
    # Barycentrics as Embree returns them: float32, on vertices and edges too.
    u = rng.uniform(0.0, 1.0, n)
    v = rng.uniform(0.0, 1.0, n) * (1.0 - u)
    u[:200], v[:200] = 0.0, 0.0  # vertex 0
    u[200:400] = 1.0 - v[200:400]  # edge 1-2
    vertices = corners.reshape(-1, 3)
    faces = np.arange(3 * n).reshape(n, 3)
    d = rng.normal(size=(3, n))
    si = interactions_on(vertices, faces, u, v, d / np.linalg.norm(d, axis=0))
    _, normal = signed_plane_distance(vertices, faces, si.p)
    magnitude = np.abs(vertices.reshape(n, 3, 3)).max(axis=(1, 2))
    for towards in (+1.0, -1.0):
        w = towards * si.ng
        origin = offset_ray_origin(si.p, si.p_error, si.ng, w)
        assert origin.dtype == np.float32
        height, _ = signed_plane_distance(vertices, faces, origin)
        side = np.sign(np.einsum("ij,ij->j", normal, w))
        assert np.all(height * side > 0.0), "an offset origin is on or behind its surface"
        # ... and not much further than the error bound: a few float32 ulps of the corners.
        assert np.all(np.abs(height) < 1e-5 * magnitude + 1e-30)


def test_offset_origin_on_axis_planes_and_at_the_world_origin():
    """Exactly representable hit points (z = 0, a vertex at the origin) have zero error
    along the normal; the one-ulp floor must still move them off the plane."""
    vertices = [(0, 0, 0), (1, 0, 0), (0, 1, 0), (-3, -3, 0), (5, -3, 0), (-3, 5, 0),
                (1e5, 1e5, 0), (1e5 + 1, 1e5, 0), (1e5, 1e5 + 1, 0)]
    faces = [(0, 1, 2), (3, 4, 5), (6, 7, 8)]
    si = interactions_on(vertices, faces, [0.0, 0.375, 0.0], [0.0, 0.375, 0.0],
                         np.tile([[0.1], [0.2], [-1.0]], 3))
    for towards in (+1.0, -1.0):
        origin = offset_ray_origin(si.p, si.p_error, si.ng, towards * si.ng)
        assert np.all(towards * origin[2] > 0.0)
        assert np.all(origin[:2] == si.p[:2].astype(np.float32))


# --- self-shadowing ------------------------------------------------------------------------

WHITE = Materials.from_list([dict(diffuse=(0.8, 0.8, 0.8), ambient=0.0)])


def shadowed_pixels(scene):
    """(pixels darker with shadows on than off, pixels lit at all): with nothing but the
    receiver in the scene, every darker pixel is a surface shadowing itself."""
    lit = render_scene(scene).film.rgba()[:, :3]
    unshadowed = render_scene(
        replace(scene, settings=replace(scene.settings, shadows=False))).film.rgba()[:, :3]
    receives = unshadowed.max(axis=1) > 0.0
    darker = (lit < unshadowed * (1.0 - 1e-5)).any(axis=1) & receives
    return int(darker.sum()), int(receives.sum())


def grazing_sun(tangent, normal, degrees, strength=1.0):
    """A sun whose light arrives `degrees` above a plane, travelling along -tangent."""
    a = math.radians(degrees)
    return sun_light(-(math.cos(a) * np.asarray(tangent) + math.sin(a) * np.asarray(normal)),
                     (1.0, 1.0, 1.0), strength)


@pytest.mark.parametrize("slope", [(0.0, 0.0), (1e-3, -2e-3), (0.3, -0.2)])
def test_no_self_shadowing_on_a_huge_quad_seen_near_the_origin(slope):
    """A +-1e5 quad (z = sx x + sy y + 0.25): the hit points are near the origin but the
    corners, which set Embree's float32 error, are 1e5 away."""
    h = 1e5

    def height(x, y):
        return slope[0] * x + slope[1] * y + 0.25

    mesh = quad([(x, y, height(x, y)) for x, y in ((-h, -h), (h, -h), (h, h), (-h, h))])
    normal = np.array([-slope[0], -slope[1], 1.0]) / math.hypot(*slope, 1.0)
    t1, t2 = tangent_frame(normal)
    target = np.array([0.0, 0.0, 0.25])
    lights = Lights.from_list([grazing_sun(t1, normal, 2.0), grazing_sun(t2, normal, 0.5),
                               point_light(target + 3.0 * t1 + 0.05 * normal, (1, 1, 1), 50.0)])
    camera = perspective_camera(target + 1.5 * normal - 2.0 * t2, target)
    shadowed, receiving = shadowed_pixels(MeshBuilder().add(mesh, 0).scene(WHITE, lights, camera))
    assert receiving == 48 * 36
    assert shadowed == 0


def test_no_self_shadowing_far_from_the_origin():
    """A 64-unit quad (as an 8 x 8 grid, so shared edges are crossed too) centred at
    (1e5, 1e5, 1e5) with normal (0.3, 0.2, 1), lit 2 degrees above its plane."""
    centre = np.full(3, 1e5)
    normal = np.array([0.3, 0.2, 1.0]) / np.linalg.norm([0.3, 0.2, 1.0])
    t1, t2 = tangent_frame(normal)
    mesh = MeshBuilder()
    edges = np.linspace(-32.0, 32.0, 9)
    for a0, a1 in zip(edges[:-1], edges[1:]):
        for b0, b1 in zip(edges[:-1], edges[1:]):
            mesh.add(quad([centre + a * t1 + b * t2
                           for a, b in ((a0, b0), (a1, b0), (a1, b1), (a0, b1))]), 0)
    lights = Lights.from_list([grazing_sun(t1, normal, 2.0), grazing_sun(t2, normal, 2.0),
                               grazing_sun(-(t1 + t2) / math.sqrt(2.0), normal, 2.0)])
    for eye in (centre + 40.0 * normal - 20.0 * t2, centre + 12.0 * normal - 40.0 * t2):
        camera = perspective_camera(eye, centre, lens=35.0)
        shadowed, receiving = shadowed_pixels(mesh.scene(WHITE, lights, camera))
        assert receiving > 1000
        assert shadowed == 0


def test_no_self_shadowing_on_the_plane_z_equals_zero():
    """A 10 x 10 grid of unit squares exactly at z = 0 under a sun 0.1 degrees up and point
    lights barely above the plane."""
    mesh = MeshBuilder()
    for i in range(-5, 5):
        for j in range(-5, 5):
            mesh.add(quad([(i, j, 0.0), (i + 1, j, 0.0), (i + 1, j + 1, 0.0), (i, j + 1, 0.0)]), 0)
    lights = Lights.from_list([grazing_sun((1.0, 0.3, 0.0), (0.0, 0.0, 1.0), 0.1),
                               point_light((0.3, -0.2, 0.05), (1, 1, 1), 5.0),
                               point_light((7.0, 2.0, 1e-3), (1, 1, 1), 50.0)])
    for eye, target, up in (((0.0, -6.0, 3.0), (0.0, 0.0, 0.0), (0, 0, 1)),
                            ((1.0, -2.0, 0.4), (0.0, 1.0, 0.0), (0, 0, 1)),
                            ((0.01, 0.02, 8.0), (0.0, 0.0, 0.0), (0, 1, 0))):
        camera = perspective_camera(eye, target, up=up)
        shadowed, receiving = shadowed_pixels(mesh.scene(WHITE, lights, camera))
        assert receiving > 1000
        assert shadowed == 0


# --- the spot cone -----------------------------------------------------------------------

def test_spot_attenuation_hard_edge():
    cos_half = math.cos(math.radians(20.0))
    cos = np.array([1.0, cos_half + 1e-6, cos_half, cos_half - 1e-6, -1.0])
    np.testing.assert_array_equal(spot_attenuation(cos, cos_half, 0.0), [1, 1, 0, 0, 0])


def test_spot_attenuation_blend_is_a_smoothstep():
    cos_half = math.cos(math.radians(22.5))
    smooth = (1.0 - cos_half) * 0.4
    x = np.array([-0.5, 0.0, 0.25, 0.5, 0.75, 1.0, 2.0])
    expected = [0.0, 0.0, 0.15625, 0.5, 0.84375, 1.0, 1.0]  # 3x^2 - 2x^3
    np.testing.assert_allclose(spot_attenuation(cos_half + x * smooth, cos_half, smooth),
                               expected, atol=1e-6)


# --- the film --------------------------------------------------------------------------------

def samples(rgb, alpha, depth):
    rgb = np.asarray(rgb, np.float32).T
    n = rgb.shape[1]
    return CameraSamples(rgb=rgb, alpha=np.asarray(alpha, np.float32),
                         depth=np.asarray(depth, np.float32), prim=np.zeros(n, np.int32))


def test_film_averages_strata_in_linear_light():
    film = Film((2, 1, 5, 3))  # 3 x 2 pixels of a larger frame
    assert (film.width, film.height) == (3, 2)
    # Film points to pixels: x relative to x0 = 2, rows from y0 = 1, row-major.
    np.testing.assert_array_equal(film.pixel_index([2.5, 4.9, 2.0, 3.5], [1.5, 1.0, 2.99, 2.5]),
                                  [0, 2, 3, 4])
    film.add_stratum(np.array([0, 1, 4]), samples([(1, 2, 3), (0, 0, 0), (4, 4, 4)],
                                                  [1, 0, 1], [2.0, np.inf, 5.0]))
    film.add_stratum(np.array([0, 4]), samples([(3, 0, 1), (0, 2, 0)], [0, 1], [1.0, 7.0]))
    rgba = film.rgba()
    assert rgba.shape == (6, 4) and rgba.dtype == np.float32
    np.testing.assert_allclose(rgba[0], (2.0, 1.0, 2.0, 0.5))
    np.testing.assert_allclose(rgba[1], (0.0, 0.0, 0.0, 0.0))
    np.testing.assert_allclose(rgba[4], (2.0, 3.0, 2.0, 1.0))
    np.testing.assert_array_equal(rgba[[2, 3, 5]], 0.0)  # never sampled: black, transparent
    # Depth is the nearest sample, never an average of two surfaces.
    np.testing.assert_array_equal(film.depth, [1.0, np.inf, np.inf, np.inf, 5.0, np.inf])


def test_film_band_addresses_whole_rows():
    film = Film((0, 10, 4, 16))
    film.add_stratum(film.band(12, 14), samples(np.ones((8, 3)), np.ones(8), np.ones(8)))
    rows_sampled = film.count.reshape(6, 4).sum(axis=1)
    np.testing.assert_array_equal(rows_sampled, [0, 0, 4, 4, 0, 0])


# --- determinism -----------------------------------------------------------------------

def render_outputs(scene):
    film = render_scene(scene).film
    return film.rgba(), film.depth.copy()


def with_settings(scene, **changes):
    return replace(scene, settings=replace(scene.settings, **changes))


def assert_identical(a, b, what):
    for x, y in zip(a, b):
        if x.tobytes() != y.tobytes():
            differ = np.flatnonzero((x != y).reshape(len(x), -1).any(axis=1))
            raise AssertionError(f"{what}: {len(differ)} pixels differ (first {differ[:5]}), "
                                 f"by up to {np.nanmax(np.abs(x - y)):.3g}")


# A render is cheap here; repeating it catches a result that depends on where numpy happens
# to allocate (a 1-ulp difference that shows up in only some runs).
REPEATS = 16


@pytest.mark.parametrize("name", ["spots_and_sun", "smooth_spheres"])
def test_renders_are_bit_identical_across_runs_threads_and_bands(name):
    scene = SCENES[name]()
    baseline = render_outputs(with_settings(scene, threads=1))
    for run in range(REPEATS):
        assert_identical(baseline, render_outputs(with_settings(scene, threads=1)),
                         f"run {run + 2}, same settings")
    # Bands of the whole frame on two threads, of 2 rows (100 // 48), of 5 and of 1 row.
    for threads, chunk_rays in ((2, 1 << 15), (2, 100), (1, 240), (2, 1)):
        for _ in range(REPEATS):
            assert_identical(
                baseline, render_outputs(with_settings(scene, threads=threads,
                                                       chunk_rays=chunk_rays)),
                f"threads={threads}, chunk_rays={chunk_rays}")


def test_render_region_matches_the_full_frame():
    """A border render is the matching window of the full frame, pixel for pixel."""
    scene = SCENES["boxes_point_lights"]()
    full = render_scene(scene).film.rgba().reshape(36, 48, 4)
    region = (7, 5, 31, 29)
    cropped = replace(scene, camera=replace(scene.camera, region=region))
    part = render_scene(cropped).film.rgba().reshape(24, 24, 4)
    assert part.tobytes() == full[5:29, 7:31].tobytes()
