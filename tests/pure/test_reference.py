"""Lumina against the independent float64 reference tracer (tests/support/reference_tracer.py).

Both renders are compared as a viewer sees them: linear radiance clipped to [0, 1], encoded
with the sRGB transfer function and scaled to 0..255, not rounded (stricter: a difference
under one step never rounds to more than one). The float32 tracer may
differ from the float64 one by a step where a pixel centre lies within float32 noise of a
silhouette or a shadow edge; it must agree within one 8-bit step on 99.5% of pixels and
within four everywhere. Alpha must match exactly.
"""

import math

import numpy as np
import pytest

from engine.tracer.bands import render_scene
from engine.tracer.scene import LIGHT_POINT, LIGHT_SUN, Lights, Materials
from tests.support.reference_tracer import (
    TriangleSoup,
    camera_ray,
    compare,
    intersect_triangle,
    render_reference,
    trace_pixel,
)
from tests.support.scenes_pure import SCENES, MeshBuilder, ground, look_at, perspective_camera

WITHIN_ONE_STEP_FRACTION = 0.995  # pixels within one 8-bit step
MAX_STEPS = 4.0  # 8-bit steps, anywhere


@pytest.fixture(scope="module")
def renders():
    """Each scene rendered once by both tracers, shared by the tests of this module."""
    cache = {}

    def get(name):
        if name not in cache:
            scene = SCENES[name]()
            cache[name] = scene, render_scene(scene).film.rgba(), render_reference(scene)
        return cache[name]
    return get


@pytest.mark.parametrize("name", list(SCENES))
def test_lumina_matches_reference(name, renders):
    scene, lumina, reference = renders(name)
    assert lumina.shape == reference.shape
    assert np.isfinite(lumina).all(), "Lumina's film holds NaN or Inf"
    steps = compare(lumina, reference)
    within_one = float(np.mean(steps <= 1.0))
    worst = int(np.argmax(steps))
    x0, y0, x1, _ = scene.camera.region
    where = (x0 + worst % (x1 - x0), y0 + worst // (x1 - x0))
    print(f"\n{name}: {within_one:.4%} of {len(steps)} pixels within 1/255, "
          f"max {steps.max():.4f}/255 at pixel {where}")
    np.testing.assert_array_equal(lumina[:, 3], reference[:, 3].astype(np.float32))
    assert within_one >= WITHIN_ONE_STEP_FRACTION, (
        f"only {within_one:.4%} of pixels within one 8-bit step of the reference")
    assert steps.max() <= MAX_STEPS, (
        f"pixel {where} differs by {steps.max():.2f} steps: Lumina "
        f"{lumina[worst]}, reference {reference[worst]}")


@pytest.mark.parametrize("name", list(SCENES))
def test_no_non_finite_radiance_before_sanitizing(name, non_finite_samples):
    """The integrator turns NaN / Inf samples black before they reach the film, which would
    hide them from the comparison above; count them where they are made."""
    bad = non_finite_samples
    render_scene(SCENES[name]())
    assert bad, "trace_camera_samples no longer calls sanitize: update this test"
    assert sum(bad) == 0, f"{sum(bad)} non-finite radiance values"


@pytest.mark.parametrize("name", list(SCENES))
def test_scene_is_small(name):
    """The budget that keeps the reference fast."""
    scene = SCENES[name]()
    assert len(scene.faces) <= 300
    assert (scene.camera.width, scene.camera.height) == (48, 36)


# --- the reference checked on its own -------------------------------------------------------

def test_vectorised_moeller_trumbore_matches_scalar():
    """The per-ray numpy loop over triangles is the scalar algorithm, hit for hit."""
    rng = np.random.default_rng(7)
    vertices = rng.uniform(-1.0, 1.0, (60, 3))
    faces = rng.integers(0, 60, (40, 3))
    faces = faces[(faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2])
                  & (faces[:, 0] != faces[:, 2])]
    soup = TriangleSoup(vertices, faces)
    for _ in range(200):
        origin = tuple(rng.uniform(-2.0, 2.0, 3))
        d = rng.normal(size=3)
        direction = tuple(d / np.linalg.norm(d))
        t, u, v, mask = soup.hits(origin, direction, -np.inf, np.inf)
        for k, face in enumerate(faces):
            scalar = intersect_triangle(origin, direction, *(tuple(vertices[i]) for i in face))
            assert (scalar is not None) == bool(mask[k])
            if scalar is not None:
                np.testing.assert_allclose((t[k], u[k], v[k]), scalar, rtol=1e-12, atol=1e-12)


def single_quad_scene(light, diffuse=(0.5, 0.5, 0.5), specular=(0.0, 0.0, 0.0), shininess=1.0):
    mats = Materials.from_list([dict(diffuse=diffuse, specular=specular, shininess=shininess,
                                     ambient=0.0)])
    camera = perspective_camera((0.0, 0.0, 5.0), (0.0, 0.0, 0.0), up=(0.0, 1.0, 0.0))
    return MeshBuilder().add(ground(10.0), 0).scene(mats, Lights.from_list([light]), camera)


def test_reference_diffuse_plane_under_point_light():
    """Closed form: L = kd / pi * I cos(theta) / d^2 at the centre pixel's hit point."""
    light = dict(kind=LIGHT_POINT, position=(1.0, 2.0, 3.0), intensity=(4.0, 4.0, 4.0))
    scene = single_quad_scene(light)
    ray = camera_ray(scene.camera, 24.5, 18.5)
    p = np.add(ray.origin, np.multiply(ray.direction, ray.origin[2] / -ray.direction[2]))
    to_light = np.subtract((1.0, 2.0, 3.0), p)
    d2 = to_light @ to_light
    expected = 0.5 / math.pi * 4.0 * (to_light[2] / math.sqrt(d2)) / d2
    rgba = trace_pixel(scene, TriangleSoup(scene.vertices, scene.faces), 24.5, 18.5, 1e-9)
    np.testing.assert_allclose(rgba, (expected, expected, expected, 1.0), rtol=1e-6)


def test_reference_specular_peak_and_sun():
    """Sun straight down, camera straight down: at the centre ns = h = l = wo, so
    L = (kd / pi + ks (s + 8) / (8 pi)) E."""
    sun = dict(kind=LIGHT_SUN, direction=(0.0, 0.0, -1.0), intensity=(2.0, 2.0, 2.0))
    scene = single_quad_scene(sun, diffuse=(0.25, 0.25, 0.25), specular=(0.5, 0.5, 0.5),
                              shininess=30.0)
    soup = TriangleSoup(scene.vertices, scene.faces)
    # The pixel centres straddle the axis; sample the exact film centre instead.
    rgba = trace_pixel(scene, soup, 24.0, 18.0, 1e-9)
    expected = (0.25 / math.pi + 0.5 * 38.0 / (8.0 * math.pi)) * 2.0
    np.testing.assert_allclose(rgba[:3], (expected,) * 3, rtol=1e-9)


def test_reference_camera_ray_spans_the_clip_range():
    camera = perspective_camera((1.0, 2.0, 3.0), (0.0, 0.0, 0.0), clip=(0.5, 20.0))
    axis = -np.asarray(look_at((1.0, 2.0, 3.0), (0.0, 0.0, 0.0))[:3, 2])
    for fx, fy in [(0.5, 0.5), (47.5, 35.5), (24.0, 18.0), (3.5, 30.5)]:
        ray = camera_ray(camera, fx, fy)
        start = np.subtract(ray.origin, (1.0, 2.0, 3.0))
        end = start + np.multiply(ray.direction, ray.t_max)
        assert start @ axis == pytest.approx(0.5, rel=1e-12)
        assert end @ axis == pytest.approx(20.0, rel=1e-12)
