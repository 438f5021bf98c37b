"""The Normal pass in the tracer (no Blender): Cycles' definition (kernel/film/data_passes.h)
is the world-space shading normal of each camera sample's first hit, zero for a miss,
summed and divided by the sample count. Checked against analytic normals of a plane and
an analytic sphere, against alpha x n on a flat plane's anti-aliased silhouette, and for
its cost: no buffer and no work unless the pass is asked for."""

from dataclasses import replace

import numpy as np
import pytest

from engine.tracer.bands import render_scene
from engine.tracer.camera import generate_camera_rays, region_pixel_centres
from engine.tracer.film import Film
from engine.tracer.scene import LIGHT_POINT, Lights, Materials, SceneData, Settings, Spheres
from tests.support.scenes_pure import perspective_camera

WIDTH, HEIGHT = 40, 30
SPHERE_CENTRE, SPHERE_RADIUS = np.array([0.4, 0.3, 0.9]), 0.9
GROUND_HALF = 2.0


def plane_and_sphere(**settings):
    """A square ground (z = 0, |x|, |y| < 2, sky beyond it) and an analytic sphere, seen
    obliquely."""
    h = GROUND_HALF
    vertices = [(-h, -h, 0), (h, -h, 0), (h, h, 0), (-h, h, 0)]
    camera = perspective_camera((1.0, -6.0, 3.5), (0.0, 0.5, 0.4), lens=40.0,
                                size=(WIDTH, HEIGHT))
    return SceneData(
        vertices=vertices, faces=[(0, 1, 2), (0, 2, 3)], face_material=[0, 0],
        materials=Materials.from_list([{"diffuse": (0.8, 0.8, 0.8)}]),
        lights=Lights.from_list([{"kind": LIGHT_POINT, "position": (2.0, -3.0, 4.0),
                                  "intensity": (30.0, 30.0, 30.0)}]),
        camera=camera, world_color=(0.1, 0.1, 0.1),
        spheres=Spheres.from_list([{"centre": SPHERE_CENTRE, "radius": SPHERE_RADIUS,
                                    "material": 0}]),
        settings=Settings(**{"passes": frozenset({"NORMAL"}), **settings}))


def analytic_normals(camera):
    """Float64 normals of the first hit of each pixel-centre ray (rows bottom to top),
    zero where the ray misses: the ray-sphere quadratic and the ray-plane distance."""
    px, py = region_pixel_centres(0, 0, camera.width, camera.height)
    o, d, _, _ = generate_camera_rays(camera, px, py)
    f = o - SPHERE_CENTRE[:, None]
    b = (f * d).sum(axis=0)
    disc = b * b - ((f * f).sum(axis=0) - SPHERE_RADIUS ** 2)
    t_sphere = np.where(disc >= 0, -b - np.sqrt(np.maximum(disc, 0.0)), np.inf)
    t_plane = np.where(d[2] < 0, -o[2] / np.where(d[2] < 0, d[2], -1.0), np.inf)
    p_plane = o + t_plane * d
    on_ground = (np.abs(p_plane[0]) < GROUND_HALF) & (np.abs(p_plane[1]) < GROUND_HALF)
    t_plane = np.where(on_ground, t_plane, np.inf)
    normal = np.zeros((3, len(px)))
    sphere = t_sphere < t_plane
    normal[:, sphere] = (o + t_sphere * d - SPHERE_CENTRE[:, None])[:, sphere] / SPHERE_RADIUS
    normal[2, ~sphere & np.isfinite(t_plane)] = 1.0
    # Rays within 1e-4 of an outline (the sphere's or the ground's edge) may go either way
    # in float32; they are left out of the comparison.
    graze = (np.abs(disc) < 1e-4) | (np.abs(np.abs(p_plane[:2]) - GROUND_HALF) < 1e-4).any(0)
    return normal.T, graze


def test_normal_pass_is_the_analytic_normal_of_the_first_hit():
    scene = plane_and_sphere()
    film = render_scene(scene).film
    normal = film.normal_pass()
    expected, graze = analytic_normals(scene.camera)
    assert normal.shape == (WIDTH * HEIGHT, 3) and normal.dtype == np.float32
    sphere = np.abs(expected[:, 2] - 1.0) > 1e-12
    miss = ~expected.any(axis=1)
    assert sphere.sum() > 100 and miss.sum() > 50 and (~sphere & ~miss).sum() > 100
    keep = ~graze
    error = np.abs(normal[keep] - expected[keep]).max()
    print(f"NORMAL PASS | analytic plane and sphere | max abs error {error:.2e}")
    assert error < 2e-6
    np.testing.assert_array_equal(normal[miss & keep], 0.0)  # background: exactly zero


def test_normal_pass_averages_samples_and_counts_misses_as_zero():
    """On a flat plane every hit has the same normal, so the mean over n x n jittered
    samples is (hit fraction) x n = alpha x n, fractional on the silhouette against the
    sky; ADAPTIVE's refinement drops the first-pass sample from the normal too."""
    for mode in ("UNIFORM", "ADAPTIVE"):
        scene = plane_and_sphere(antialiasing=mode, samples=3, film_transparent=True)
        scene = replace(scene, spheres=Spheres.empty())
        film = render_scene(scene).film
        alpha = film.alpha()
        partial = (alpha > 0) & (alpha < 1)
        assert partial.sum() > 20, mode
        expected = alpha[:, None] * np.array([0.0, 0.0, 1.0], np.float32)
        np.testing.assert_allclose(film.normal_pass(), expected, atol=1e-6, err_msg=mode)


def test_normal_pass_in_depth_output_is_the_colour_outputs():
    colour = render_scene(plane_and_sphere()).film.normal_pass()
    depth = render_scene(plane_and_sphere(output="DEPTH")).film.normal_pass()
    np.testing.assert_array_equal(depth, colour)


def test_no_normal_buffer_unless_the_pass_is_asked_for():
    assert Film((0, 0, 4, 3)).normal_sum is None
    film = render_scene(plane_and_sphere(passes=frozenset())).film
    assert film.normal_sum is None
    with pytest.raises(TypeError):
        film.normal_pass()


def test_film_normal_sum_and_reset():
    film = Film((0, 0, 2, 1), passes={"NORMAL"})

    class Samples:
        rgb = np.zeros((3, 2), np.float32)
        alpha = np.ones(2, np.float32)
        depth = np.ones(2, np.float32)

    first, second = Samples(), Samples()
    first.normal = np.array([[0, 1], [0, 0], [1, 0]], np.float32)
    second.normal = np.array([[0, 0], [0, 0], [0, 1]], np.float32)  # pixel 0 missed
    film.add_stratum(slice(None), first)
    film.add_stratum(slice(None), second)
    np.testing.assert_allclose(film.normal_pass(), [[0.0, 0.0, 0.5], [0.5, 0.0, 0.5]])
    film.reset(np.array([1]))
    np.testing.assert_array_equal(film.normal_pass()[1], 0.0)


def test_the_normal_pass_counts_in_the_film_memory_check():
    from engine.tracer.film import BYTES_PER_PIXEL, NORMAL_BYTES_PER_PIXEL, check_film_fits

    memory = 2 * 1000 * 1000 * (BYTES_PER_PIXEL + NORMAL_BYTES_PER_PIXEL // 2)
    check_film_fits(1000, 1000, memory=memory)
    with pytest.raises(MemoryError, match="lower the resolution"):
        check_film_fits(1000, 1000, memory=memory, passes={"NORMAL"})
