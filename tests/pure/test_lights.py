"""Lights with a size in the pure tracer (engine/tracer/lights.py): closed-form irradiance under
area, sphere, disk and sun lights, limits (a tiny light is a point light), stratification,
ray counts, penumbrae, determinism and bad input. Cycles parity: test_lights_cycles.py.

Scenes: a diffuse ground (albedo 0.5) seen straight down by an orthographic camera, one
camera ray through each pixel centre, so pixel (row, column) shows a known ground point
whose radiance is albedo / pi x irradiance. Measured errors are printed (pytest -s) and
recorded in docs/lights.md.
"""

import math
from dataclasses import replace

import numpy as np
import pytest

from engine.tracer.bands import render_scene
from engine.tracer.lights import (
    concentric_disk,
    cone_directions,
    orthonormal_basis,
    point_key,
    sample_soft_light,
    stratum_sample,
)
from engine.tracer.scene import LIGHT_AREA, LIGHT_POINT, LIGHT_SPOT, LIGHT_SUN, Lights, Materials
from tests.support.scenes_pure import MeshBuilder, ground, orthographic_camera, quad

ALBEDO = 0.5
WIDTH, HEIGHT, SCALE = 64, 48, 8.0  # the camera sees 8 x 6 scene units of ground


def report(name, value):
    print(f"\nLIGHTS | {name} | {value:.4g}")


def ground_scene(lights, occluders=(), light_samples=8, camera_height=10.0, scale=SCALE,
                 **settings):
    """The ground, quads `occluders`, `lights` and a camera looking down from
    camera_height (below an occluder, so that the camera sees the ground, not its top)."""
    mats = Materials.from_list([dict(name="ground", diffuse=(ALBEDO,) * 3),
                                dict(name="occluder", diffuse=(0.2, 0.2, 0.2))])
    mesh = MeshBuilder().add(ground(60.0), 0)
    for corners in occluders:
        mesh.add(quad(corners), 1)
    camera = orthographic_camera((0.0, 0.0, camera_height), (0.0, 0.0, 0.0), scale,
                                 up=(0.0, 1.0, 0.0), size=(WIDTH, HEIGHT), clip=(0.1, 50.0))
    scene = mesh.scene(mats, Lights.from_list(lights), camera)
    return replace(scene, settings=replace(scene.settings, light_samples=light_samples,
                                           **settings))


def ground_points(scale=SCALE):
    """(3, H, W) ground positions at the pixel centres, rows bottom to top (the film's)."""
    x = ((np.arange(WIDTH) + 0.5) / WIDTH - 0.5) * scale
    y = ((np.arange(HEIGHT) + 0.5) / HEIGHT - 0.5) * scale * HEIGHT / WIDTH
    gx, gy = np.meshgrid(x, y)
    return np.stack([gx, gy, np.zeros_like(gx)])


def rendered_irradiance(scene):
    """Irradiance of the ground seen in each pixel (H, W), from the red channel."""
    renderer = render_scene(scene)
    rgba = renderer.film.rgba().reshape(HEIGHT, WIDTH, 4)
    return rgba[..., 0].astype(np.float64) * math.pi / ALBEDO, renderer


def mean_relative_error(estimate, expected):
    return float(np.abs(estimate - expected).sum() / np.abs(expected).sum())


def area_light(centre, size_u, size_v, power, ellipse=False, direction=(0.0, 0.0, -1.0),
               axis_u=(1.0, 0.0, 0.0), axis_v=(0.0, 1.0, 0.0), normalize=True):
    """An area light as export_light writes it: on-axis intensity I = L A = power / pi."""
    u, v = np.asarray(axis_u, float) * size_u, np.asarray(axis_v, float) * size_v
    return dict(kind=LIGHT_AREA, position=centre, direction=direction, extent_u=u,
                extent_v=v, ellipse=ellipse, intensity=np.full(3, power / math.pi))


# --- closed forms ---------------------------------------------------------------------------

def disk_irradiance(points, centre, radius, radiance):
    """A Lambertian disk of radiance L parallel to the receiving plane, height h, at
    horizontal distance rho: E = pi L / 2 (1 - (h^2 + rho^2 - r^2) /
    sqrt((h^2 + rho^2 + r^2)^2 - 4 r^2 rho^2)) (the disk-to-parallel-point form factor,
    Howell's catalogue of configuration factors, B-13); on the axis pi L r^2 / (r^2 + h^2)."""
    h = centre[2] - points[2]
    rho2 = (points[0] - centre[0]) ** 2 + (points[1] - centre[1]) ** 2
    r2 = radius * radius
    root = np.sqrt((h * h + rho2 + r2) ** 2 - 4.0 * r2 * rho2)
    return 0.5 * math.pi * radiance * (1.0 - (h * h + rho2 - r2) / root)


def rectangle_irradiance(points, centre, size_u, size_v, radiance):
    """A Lambertian rectangle parallel to the receiving plane: the corner form factor
    F(a, b) = 1 / (2 pi) (A / sqrt(1 + A^2) atan(B / sqrt(1 + A^2)) + B / sqrt(1 + B^2)
    atan(A / sqrt(1 + B^2))), A = a / h, B = b / h (Howell, B-3), odd in a and b, summed
    over the four corners with signs; E = pi L F."""
    h = centre[2] - points[2]

    def corner(a, b):
        a, b = a / h, b / h
        sa, sb = np.sqrt(1.0 + a * a), np.sqrt(1.0 + b * b)
        return (a / sa * np.arctan(b / sa) + b / sb * np.arctan(a / sb)) / (2.0 * math.pi)

    x0, x1 = centre[0] - size_u / 2 - points[0], centre[0] + size_u / 2 - points[0]
    y0, y1 = centre[1] - size_v / 2 - points[1], centre[1] + size_v / 2 - points[1]
    return math.pi * radiance * (corner(x1, y1) - corner(x0, y1) - corner(x1, y0)
                                 + corner(x0, y0))


def ellipse_irradiance(points, centre, size_u, size_v, radiance, n=600):
    """Midpoint quadrature in float64 of L cos cos' / d^2 over an ellipse parallel to the
    receiving plane (no closed form): n x n cells of the bounding box, inside the ellipse."""
    s = (np.arange(n) + 0.5) / n - 0.5
    qx, qy = np.meshgrid(s * size_u, s * size_v)
    inside = (qx / size_u) ** 2 + (qy / size_v) ** 2 <= 0.25
    qx, qy = qx[inside] + centre[0], qy[inside] + centre[1]
    cell = size_u * size_v / (n * n)
    flat = points.reshape(3, -1)
    out = np.empty(flat.shape[1])
    h = centre[2]
    for i in range(flat.shape[1]):
        d2 = (qx - flat[0, i]) ** 2 + (qy - flat[1, i]) ** 2 + h * h
        out[i] = radiance * cell * (h * h / (d2 * d2)).sum()
    return out.reshape(points.shape[1:])


# --- area lights ----------------------------------------------------------------------------

def test_disk_area_light_matches_the_closed_form():
    centre, radius, power = (0.3, -0.2, 1.5), 1.0, 400.0
    scene = ground_scene([area_light(centre, 2 * radius, 2 * radius, power, ellipse=True)],
                         light_samples=16)
    irradiance, _ = rendered_irradiance(scene)
    radiance = power / (math.pi * math.pi * radius * radius)  # Cycles: P / (pi A)
    expected = disk_irradiance(ground_points(), centre, radius, radiance)
    error = mean_relative_error(irradiance, expected)
    report("disk area light vs closed form, k = 16", error)
    assert error < 0.005
    # On the axis the closed form is L pi r^2 / (r^2 + h^2): the pixel under the centre.
    row = int((centre[1] / (SCALE * HEIGHT / WIDTH) + 0.5) * HEIGHT)
    col = int((centre[0] / SCALE + 0.5) * WIDTH)
    p = ground_points()[:, row, col]
    on_axis = radiance * math.pi * radius**2 / (radius**2 + centre[2]**2)
    assert abs(expected[row, col] / on_axis - 1.0) < 0.02 * np.hypot(*(p[:2] - centre[:2]))
    assert irradiance[row, col] == pytest.approx(expected[row, col], rel=0.03)


@pytest.mark.parametrize("size_u, size_v", [(1.5, 1.5), (2.5, 0.8)])
def test_rectangle_area_light_matches_the_closed_form(size_u, size_v):
    centre, power = (-0.4, 0.3, 1.2), 300.0
    scene = ground_scene([area_light(centre, size_u, size_v, power)])
    irradiance, _ = rendered_irradiance(scene)
    radiance = power / (math.pi * size_u * size_v)
    expected = rectangle_irradiance(ground_points(), centre, size_u, size_v, radiance)
    error = mean_relative_error(irradiance, expected)
    report(f"rectangle {size_u} x {size_v} vs closed form, k = 8", error)
    assert error < 0.01


def test_ellipse_area_light_matches_a_float64_quadrature():
    centre, size_u, size_v, power = (0.2, 0.1, 1.0), 2.4, 0.9, 250.0
    # A light 1 m above the ground and 2.4 m wide, sampled by area: k = 16 (k = 8 measured
    # 1.2 %, k = 32 0.07 %: the noise falls as 1 / k^2; the bias is below the quadrature's
    # 1.5e-4).
    scene = ground_scene([area_light(centre, size_u, size_v, power, ellipse=True)],
                         light_samples=16)
    irradiance, _ = rendered_irradiance(scene)
    radiance = power / (math.pi * math.pi / 4.0 * size_u * size_v)
    points = ground_points()[:, ::4, ::4]  # every 4th pixel keeps the quadrature quick
    expected = ellipse_irradiance(points, centre, size_u, size_v, radiance)
    error = mean_relative_error(irradiance[::4, ::4], expected)
    report("ellipse 2.4 x 0.9 vs quadrature, k = 16", error)
    assert error < 0.005


def test_area_light_is_one_sided():
    """Facing up (+Z), a light above the ground gives it nothing; facing down, light."""
    up = area_light((0.0, 0.0, 1.0), 1.0, 1.0, 100.0, direction=(0.0, 0.0, 1.0))
    down = area_light((0.0, 0.0, 1.0), 1.0, 1.0, 100.0)
    assert rendered_irradiance(ground_scene([up]))[0].max() == 0.0
    assert rendered_irradiance(ground_scene([down]))[0].min() > 0.0


def test_small_area_light_is_a_cosine_lobed_point_light():
    """As its size goes to 0 an area light of power P is a point of intensity
    I(theta) = (P / pi) cos theta (a Lambertian emitter): E = (P / pi) cos' cos / d^2."""
    centre, power = np.array([0.5, 0.0, 2.0]), 200.0
    scene = ground_scene([area_light(centre, 0.002, 0.002, power)], light_samples=2)
    irradiance, _ = rendered_irradiance(scene)
    delta = centre[:, None, None] - ground_points()
    d2 = (delta ** 2).sum(axis=0)
    cos = delta[2] / np.sqrt(d2)
    expected = power / math.pi * cos * cos / d2
    error = mean_relative_error(irradiance, expected)
    report("area light 0.002 x 0.002 vs cosine-lobed point", error)
    assert error < 1e-4


# --- point and spot lights with a radius ----------------------------------------------------

def point(position, power, radius=0.0, sphere=False, kind=LIGHT_POINT, **spot):
    """A point (or, with spot keys, a spot) light of `power` W: I = P / (4 pi) W/sr."""
    return dict(kind=kind, position=position, radius=radius, sphere=sphere,
                intensity=np.full(3, power / (4.0 * math.pi)), **spot)


@pytest.mark.parametrize("sphere", [False, True])
def test_point_light_with_a_radius_matches_the_closed_form(sphere):
    """Facing disk (Cycles' Soft Falloff): E = I cos / (r^2 + d^2), the disk being symmetric
    about the direction to the light; sphere: E = I cos / d^2 while the whole sphere is above
    the horizon (the sphere's cap is pi sin^2 of its solid angle, L = I / (pi r^2))."""
    centre, radius, power = np.array([-0.3, 0.4, 1.6]), 0.6, 300.0
    scene = ground_scene([point(centre, power, radius, sphere)])
    irradiance, _ = rendered_irradiance(scene)
    delta = centre[:, None, None] - ground_points()
    d2 = (delta ** 2).sum(axis=0)
    cos = delta[2] / np.sqrt(d2)
    intensity = power / (4.0 * math.pi)
    expected = intensity * cos / (d2 if sphere else radius**2 + d2)
    above = cos > radius / np.sqrt(d2) if sphere else cos > 0.0  # cap above the horizon
    error = mean_relative_error(irradiance[above], expected[above])
    report(f"point r = 0.6, {'sphere' if sphere else 'facing disk'} vs closed form", error)
    assert above.mean() > 0.9
    assert error < 0.005


@pytest.mark.parametrize("kind, sphere", [(LIGHT_POINT, False), (LIGHT_POINT, True),
                                          (LIGHT_SPOT, False), (LIGHT_SPOT, True)])
def test_tiny_radius_converges_to_the_hard_light(kind, sphere):
    """Radius 1e-4 m at 1.5 m renders the hard light's image (same power) to 1e-5 (1e-4 for
    spots, whose blend zone moves by r / d = 7e-5 rad between the samples)."""
    spot = dict(kind=kind, direction=(0.2, 0.1, -1.0), spot_cos_half=math.cos(math.radians(35)),
                spot_smooth=(1 - math.cos(math.radians(35))) * 0.4)
    hard = point((0.2, -0.1, 1.5), 250.0, **spot)
    soft = point((0.2, -0.1, 1.5), 250.0, radius=1e-4, sphere=sphere, **spot)
    a, _ = rendered_irradiance(ground_scene([hard]))
    b, _ = rendered_irradiance(ground_scene([soft], light_samples=2))
    error = mean_relative_error(b, a)
    report(f"kind {kind} sphere {sphere}: radius 1e-4 vs hard", error)
    assert error < (1e-4 if kind == LIGHT_SPOT else 1e-5)


def test_inside_a_sphere_light_the_estimate_is_its_radiance_times_pi():
    """A point inside a sphere light of radiance L sees L over its whole hemisphere:
    E = pi L, with L = I / (pi r^2)."""
    radius, power = 3.0, 500.0
    scene = ground_scene([point((0.0, 0.0, 0.5), power, radius, sphere=True)])
    irradiance, _ = rendered_irradiance(scene)
    inside = (ground_points()[:2] ** 2).sum(axis=0) + 0.25 < radius * radius
    expected = power / (4.0 * math.pi) / (math.pi * radius * radius) * math.pi
    error = mean_relative_error(irradiance[inside], np.full(inside.sum(), expected))
    report("inside a sphere light vs pi L", error)
    assert error < 1e-5  # uniform hemisphere x cosine: exact up to float32


def test_soft_spot_cone_is_taken_per_sample():
    """A spot with a radius: its cone is evaluated from each sampled point of the disk, so
    the cone's edge blurs by about r / h; the hard spot's edge is a step."""
    spot = dict(kind=LIGHT_SPOT, direction=(0.0, 0.0, -1.0),
                spot_cos_half=math.cos(math.radians(30)), spot_smooth=0.0)
    hard, _ = rendered_irradiance(ground_scene([point((0, 0, 2.0), 300.0, **spot)]))
    soft, _ = rendered_irradiance(ground_scene([point((0, 0, 2.0), 300.0, 0.5, **spot)]))
    edge = 2.0 * math.tan(math.radians(30))
    rho = np.hypot(*ground_points()[:2])
    ring = np.abs(rho - edge) < 0.1
    full = 0.9 * hard[ring].max()  # the hard spot's irradiance just inside its edge
    assert ((hard[ring] == 0) | (hard[ring] > full)).all()  # a step
    assert ((soft[ring] > 0.1 * full) & (soft[ring] < 0.9 * full)).mean() > 0.9


# --- suns with an angle ---------------------------------------------------------------------

def sun(direction, strength, angle_degrees):
    return dict(kind=LIGHT_SUN, direction=direction, intensity=np.full(3, strength),
                half_angle=math.radians(angle_degrees) / 2.0)


def test_soft_sun_on_open_ground_is_the_hard_sun():
    """Over a fully visible cone the estimate's mean is E cos theta_0 exactly."""
    direction = np.array([0.3, -0.2, -1.0])
    irradiance, _ = rendered_irradiance(ground_scene([sun(direction, 3.0, 20.0)]))
    expected = 3.0 * -direction[2] / np.linalg.norm(direction)
    error = mean_relative_error(irradiance, np.full(irradiance.shape, expected))
    report("sun 20 deg on open ground vs E cos", error)
    assert error < 2e-3


def penumbra_profile(light, light_samples=8):
    """Column means of the ground's irradiance next to the straight edge (x = 0, height 1)
    of a large occluder over x < 0, in a 2 m wide view (3 cm pixels)."""
    occluder = [(-40.0, -40.0, 1.0), (0.0, -40.0, 1.0), (0.0, 40.0, 1.0), (-40.0, 40.0, 1.0)]
    irradiance, _ = rendered_irradiance(ground_scene([light], [occluder], camera_height=0.5,
                                                     scale=2.0, light_samples=light_samples))
    return irradiance.mean(axis=0), ground_points(2.0)[0, 0]


def test_sun_penumbra_is_monotonic_and_as_wide_as_the_angle():
    half = math.radians(10.0)
    profile, x = penumbra_profile(sun((0.0, 0.0, -1.0), 2.0, 20.0))
    full = 2.0
    umbra, lit = x < -math.tan(half) - 0.07, x > math.tan(half) + 0.07  # 1 m above
    assert profile[umbra].max() == 0.0
    np.testing.assert_allclose(profile[lit], full, rtol=2e-3)
    inner = ~umbra & ~lit
    assert (np.diff(profile) >= -0.01 * full).all()  # monotonic up to noise
    assert ((profile[inner] > 0.01 * full) & (profile[inner] < 0.99 * full)).sum() >= 8
    # Half the cone is hidden right under the edge.
    assert np.interp(0.0, x, profile) == pytest.approx(0.5 * full, rel=0.05)
    hard, _ = penumbra_profile(sun((0.0, 0.0, -1.0), 2.0, 0.0))
    assert set(np.unique(np.round(hard, 4))) <= {0.0, full}  # a hard sun has none


def test_area_light_penumbra_is_monotonic():
    """A 1 m light 3 m up, an edge 1 m up: umbra for x < -0.25, penumbra to x = 0.25."""
    light = area_light((0.0, 0.0, 3.0), 1.0, 1.0, 300.0)
    profile, x = penumbra_profile(light)
    penumbra = np.abs(x) < 0.23
    assert profile[x < -0.26].max() == 0.0 and profile[penumbra].min() > 0.0
    assert (np.diff(profile[penumbra]) > 0.0).all()
    assert np.interp(0.0, x, profile) == pytest.approx(0.5 * profile.max(), rel=0.03)


# --- sampling ------------------------------------------------------------------------------

@pytest.mark.parametrize("k", [1, 3, 4, 7])
def test_k_by_k_samples_hit_each_stratum_once(k):
    rng = np.random.default_rng(1)
    key = point_key(rng.normal(size=(3, 500)))
    cells = np.zeros((500, k * k), int)
    for stratum in range(k * k):
        u, v = stratum_sample(5, key, 2, stratum, k)
        assert ((0 <= u) & (u < 1) & (0 <= v) & (v < 1)).all()
        np.testing.assert_array_equal(np.floor(u * k) + k * np.floor(v * k), stratum)
        cells[:, stratum] += 1
    assert (cells == 1).all()


def test_jitter_differs_per_point_light_and_seed():
    key = point_key(np.array([[0.0, 1.0], [0.0, 0.0], [0.0, 0.0]]))
    base = stratum_sample(0, key, 0, 0, 1)[0]
    assert base[0] != base[1]  # two points
    assert (stratum_sample(0, key, 1, 0, 1)[0] != base).all()  # another light
    assert (stratum_sample(1, key, 0, 0, 1)[0] != base).all()  # another seed
    # A float32 point and the same point in float64 have one key (batch independence).
    p32 = np.array([[0.1], [0.2], [0.3]], np.float32)
    assert point_key(p32) == point_key(p32.astype(np.float64))


def test_concentric_map_is_area_preserving_onto_the_disk():
    """The map's Jacobian is pi everywhere (the unit square onto the disk of area pi), off
    the seams where the map changes wedge, and every image point is in the disk."""
    n = 400
    s = (np.arange(n) + 0.5) / n
    u, v = np.meshgrid(s, s)
    x, y = concentric_disk(u.ravel(), v.ravel())
    assert (x * x + y * y <= 1.0 + 1e-12).all()
    # The Jacobian by finite differences of neighbouring grid points.
    xs, ys = x.reshape(n, n), y.reshape(n, n)
    jac = np.abs(np.gradient(xs, axis=1) * np.gradient(ys, axis=0)
                 - np.gradient(xs, axis=0) * np.gradient(ys, axis=1)) * n * n
    interior = jac[2:-2, 2:-2]
    assert np.median(interior) == pytest.approx(math.pi, rel=1e-4)
    i = np.arange(n)
    seam = (np.abs(i[:, None] - i[None, :]) < 3) | (np.abs(i[:, None] + i[None, :] - n) < 3)
    seam |= (np.abs(i - n / 2) < 3)[:, None] | (np.abs(i - n / 2) < 3)[None, :]
    np.testing.assert_allclose(jac[~seam][2:-2], math.pi, rtol=0.01)


def test_cone_directions_are_unit_and_inside_the_cone():
    rng = np.random.default_rng(3)
    w = rng.normal(size=(3, 1000))
    w /= np.linalg.norm(w, axis=0)
    b1, b2 = orthonormal_basis(w)
    for a, b in ((w, b1), (w, b2), (b1, b2)):
        np.testing.assert_allclose((a * b).sum(axis=0), 0.0, atol=1e-12)
    u, v = rng.random(1000), rng.random(1000)
    for omc in (1e-8, 0.01, 1.0):
        d, cos_theta, _ = cone_directions(w, np.full(1000, omc), u, v)
        np.testing.assert_allclose(np.linalg.norm(d, axis=0), 1.0, rtol=1e-12)
        assert ((w * d).sum(axis=0) >= 1.0 - omc - 1e-12).all()


def test_more_light_samples_converge():
    """Error against the closed form falls as k grows (k = 1, 2, 4, 8)."""
    centre, size = (0.0, 0.0, 1.0), 2.0
    radiance = 300.0 / (math.pi * size * size)
    expected = rectangle_irradiance(ground_points(), centre, size, size, radiance)
    errors = []
    for k in (1, 2, 4, 8):
        scene = ground_scene([area_light(centre, size, size, 300.0)], light_samples=k)
        errors.append(mean_relative_error(rendered_irradiance(scene)[0], expected))
    report("rectangle errors k = 1, 2, 4, 8: " + ", ".join(f"{e:.2e}" for e in errors), 0)
    assert errors == sorted(errors, reverse=True)
    assert errors[-1] < errors[0] / 8.0


# --- rays, determinism, switches ----------------------------------------------------------

def test_hard_lights_trace_one_shadow_ray_and_soft_lights_k_squared():
    pixels = WIDTH * HEIGHT
    hard = [point((0, 0, 2.0), 100.0), sun((0.1, 0.0, -1.0), 1.0, 0.0)]
    _, renderer = rendered_irradiance(ground_scene(hard, light_samples=5))
    assert renderer.accel.stats.rays["shadow"] == 2 * pixels
    soft = [point((0, 0, 2.0), 100.0, 0.2), sun((0.1, 0.0, -1.0), 1.0, 2.0),
            area_light((0, 0, 2.0), 1.0, 1.0, 100.0)]
    _, renderer = rendered_irradiance(ground_scene(soft, light_samples=3))
    assert renderer.accel.stats.rays["shadow"] == 3 * 9 * pixels


def test_light_with_cast_shadow_off_traces_no_shadow_rays():
    occluder = [(-1, -1, 1.0), (1, -1, 1.0), (1, 1, 1.0), (-1, 1, 1.0)]
    light = area_light((0, 0, 2.0), 0.5, 0.5, 100.0)
    shadowed, _ = rendered_irradiance(ground_scene([light], [occluder], camera_height=0.5))
    light["cast_shadow"] = False
    unshadowed, renderer = rendered_irradiance(ground_scene([light], [occluder],
                                                            camera_height=0.5))
    assert renderer.accel.stats.rays.get("shadow", 0) == 0
    assert shadowed[HEIGHT // 2, WIDTH // 2] == 0.0
    assert unshadowed[HEIGHT // 2, WIDTH // 2] > 0.0


def test_identical_across_threads_and_band_sizes():
    lights = [area_light((0.3, 0.0, 2.0), 1.0, 0.5, 200.0), point((1, 1, 2), 100.0, 0.3),
              sun((0.3, 0.2, -1.0), 1.0, 5.0), point((-1, 1, 1.5), 80.0, 0.3, sphere=True)]
    occluder = [(-0.5, -0.5, 0.8), (0.5, -0.5, 0.8), (0.5, 0.5, 0.8), (-0.5, 0.5, 0.8)]
    images = []
    for threads, chunk in ((1, 1 << 16), (2, 300), (3, 1000)):
        scene = ground_scene(lights, [occluder], light_samples=3, threads=threads,
                             chunk_rays=chunk, antialiasing="ADAPTIVE", samples=2)
        images.append(render_scene(scene).film.rgba())
    for other in images[1:]:
        np.testing.assert_array_equal(other, images[0])


def test_the_seed_changes_the_light_samples():
    light = [area_light((0.0, 0.0, 2.0), 1.0, 1.0, 200.0)]
    occluder = [(-0.5, -0.5, 0.8), (0.5, -0.5, 0.8), (0.5, 0.5, 0.8), (-0.5, 0.5, 0.8)]
    a = rendered_irradiance(ground_scene(light, [occluder], light_samples=2, seed=1))[0]
    b = rendered_irradiance(ground_scene(light, [occluder], light_samples=2, seed=2))[0]
    assert (a != b).mean() > 0.5


def test_specular_highlight_of_an_area_light_is_sampled_per_direction():
    """Blinn-Phong with each sample's direction: a glossy ground under a wide light keeps
    its energy (the mean over samples), a highlight wider than a point light's."""
    mats = Materials.from_list([dict(name="glossy", diffuse=(0, 0, 0), specular=(1, 1, 1),
                                     shininess=200.0)])
    camera = orthographic_camera((0.0, 0.0, 10.0), (0.0, 0.0, 0.0), SCALE, up=(0, 1, 0),
                                 size=(WIDTH, HEIGHT), clip=(0.1, 50.0))

    def render(light):
        scene = MeshBuilder().add(ground(60.0), 0).scene(mats, Lights.from_list([light]),
                                                         camera)
        return render_scene(replace(scene, settings=replace(scene.settings,
                                                            light_samples=8))).film.rgba()[:, 0]

    wide = render(area_light((0.0, 0.0, 2.0), 2.0, 2.0, 300.0))
    small = render(area_light((0.0, 0.0, 2.0), 0.05, 0.05, 300.0))
    assert (wide > 1e-3 * wide.max()).sum() > 2 * (small > 1e-3 * small.max()).sum()
    assert np.isfinite(wide).all()


# --- bad input ------------------------------------------------------------------------------

@pytest.mark.parametrize("row, message", [
    (dict(kind=LIGHT_AREA, extent_u=(0, 0, 0), extent_v=(0, 1, 0)), "zero size"),
    (dict(kind=LIGHT_POINT, radius=-1.0), "radius"),
    (dict(kind=LIGHT_POINT, radius=float("nan")), "radius"),
    (dict(kind=LIGHT_SUN, half_angle=2.0), "angle"),
])
def test_bad_light_rows_are_clear_errors(row, message):
    with pytest.raises(ValueError, match=message):
        Lights.from_list([row])


def test_points_on_and_at_lights_give_finite_samples():
    """Shaded points in an area light's plane, at a facing disk's centre, at a sphere's
    centre and on its surface: finite directions, distances and scales."""
    lights = Lights.from_list([area_light((0, 0, 0), 1.0, 1.0, 10.0),
                               point((0, 0, 0), 10.0, 0.5), point((0, 0, 0), 10.0, 0.5, True)])
    p = np.array([[0.0, 0.2, 0.5, 0.0], [0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.5]])
    ns = np.tile(np.array([[0.0], [0.0], [1.0]], np.float32), 4)
    for index in range(3):
        for u, v in ((0.0, 0.0), (0.5, 0.5), (0.999, 0.3)):
            d, dist, scale = sample_soft_light(lights, index, p, ns, np.full(4, u),
                                               np.full(4, v))
            assert np.isfinite(d).all() and np.isfinite(dist).all() and np.isfinite(scale).all()
            assert (scale >= 0).all()
