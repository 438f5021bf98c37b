"""Depth of field in the pure tracer (issue 18 item 1): thin-lens camera rays as Cycles
builds them, the analytic circle of confusion, the aperture's shape (disk, blades and their
rotation, anamorphic ratio), which pixels are refined, and what must not change: in-focus
pixels and the Depth pass are the pinhole render's, and images do not depend on threads or
bands.

The defocus scenes are an emissive square facing the camera on a black world with no
lights. A plane at one depth blurs by a shift-invariant kernel (the aperture scaled by
|1/z - 1/f|, docs/camera.md), so the image is the pinhole image convolved with that kernel
and the pixel's box: their second moments add, <r^2> = <r^2>_aperture + a^2 / 6 + 1 / 6 for
a square of side a pixels, which gives the kernel's size without fitting an edge.
"""

import math
from dataclasses import replace

import numpy as np
import pytest

from engine.tracer.bands import BandRenderer, render_scene
from engine.tracer.camera import (
    aperture_points,
    circle_of_confusion_pixels,
    concentric_disk,
    generate_camera_rays,
    lens_camera_rays,
    pixel_size,
    regular_polygon,
)
from engine.tracer.sampling import dilate, lens_positions
from engine.tracer.scene import Lights, Materials, Settings
from tests.support.scenes_pure import (
    MeshBuilder,
    box,
    ground,
    perspective_camera,
    point_light,
    quad,
    smooth_spheres,
)

SIZE = 96
DISTANCE = 2.0  # camera to the square
FOCUS = 10.0
SIDE = 0.12  # the square's side in scene units


def defocus_scene(aperture, blades=0, rotation=0.0, ratio=1.0, samples=8, mode="ADAPTIVE",
                  focus=FOCUS, orthographic=False):
    """An emissive square of SIDE at DISTANCE in front of a camera focused at `focus`."""
    mats = Materials.from_list([dict(name="lamp", diffuse=(0.0, 0.0, 0.0),
                                     emission=(1.0, 1.0, 1.0))])
    h = SIDE / 2.0
    square = quad([(-h, 0.0, -h), (h, 0.0, -h), (h, 0.0, h), (-h, 0.0, h)])
    camera = perspective_camera((0.0, -DISTANCE, 0.0), (0.0, 0.0, 0.0), size=(SIZE, SIZE))
    camera = replace(camera, aperture_size=aperture, focus_distance=focus,
                     aperture_blades=blades, aperture_rotation=rotation,
                     aperture_ratio=ratio)
    if orthographic:
        camera = replace(camera, orthographic=True, plane_min=(-0.5, -0.5),
                         plane_max=(0.5, 0.5))
    settings = Settings(antialiasing=mode, samples=samples)
    return MeshBuilder().add(square, 0).scene(mats, Lights.from_list([]), camera,
                                             settings=settings)


def image(renderer):
    return renderer.film.rgba()[:, 0].reshape(SIZE, SIZE)


def moments(img):
    """Centroid and the intensity-weighted <x^2>, <y^2> about it, in pixels."""
    ys, xs = np.mgrid[0:img.shape[0], 0:img.shape[1]] + 0.5
    total = img.sum()
    cx, cy = (img * xs).sum() / total, (img * ys).sum() / total
    return cx, cy, (img * (xs - cx) ** 2).sum() / total, (img * (ys - cy) ** 2).sum() / total


def square_side_pixels(scene):
    return SIDE / DISTANCE / pixel_size(scene.camera)


def kernel_second_moment(img, side):
    """<x^2> + <y^2> of the defocus kernel alone: the image's minus the square's (a^2/6)
    and the pixel box's (1/6)."""
    _, _, mxx, myy = moments(img)
    return mxx + myy - side * side / 6.0 - 1.0 / 6.0


def expected_coc(scene, depth=DISTANCE):
    return float(circle_of_confusion_pixels(scene.camera, depth))


# --- the aperture --------------------------------------------------------------------------

def test_the_concentric_map_fills_the_unit_disk_uniformly():
    u, v = np.meshgrid((np.arange(200) + 0.5) / 200, (np.arange(200) + 0.5) / 200)
    x, y = concentric_disk(u.ravel(), v.ravel())
    r2 = x * x + y * y
    assert r2.max() <= 1.0 + 1e-12
    assert abs(r2.mean() - 0.5) < 1e-3  # a uniform disk: <r^2> = 1/2
    # Equal areas of the square land in equal areas of the disk: a quarter inside r = 1/2.
    assert abs((r2 < 0.25).mean() - 0.25) < 2e-3
    assert concentric_disk(np.array([0.5]), np.array([0.5])) == (0.0, 0.0)


@pytest.mark.parametrize("blades", [3, 5, 6, 8])
def test_polygon_samples_fill_the_regular_polygon(blades):
    # 240 columns: every blade count's share of u is a whole midpoint grid.
    u, v = np.meshgrid((np.arange(240) + 0.5) / 240, (np.arange(240) + 0.5) / 240)
    x, y = regular_polygon(blades, 0.3, u.ravel(), v.ravel())
    r2 = x * x + y * y
    assert r2.max() <= 1.0 + 1e-9
    # <r^2> of a regular n-gon of circumradius 1: (2 + cos(2 pi / n)) / 6.
    assert abs(r2.mean() - (2.0 + math.cos(2.0 * math.pi / blades)) / 6.0) < 2e-3
    # Corners at rotation + (2k + 1) pi / n: the extreme radius is reached there.
    angles = np.arctan2(y, x)
    corner = 0.3 + math.pi / blades
    near = np.abs(np.angle(np.exp(1j * (angles - corner)))) < 0.02
    assert r2[near].max() > 0.98


def test_the_anamorphic_ratio_divides_the_aperture_in_x():
    scene = defocus_scene(0.2, ratio=2.0)
    u, v = np.meshgrid((np.arange(100) + 0.5) / 100, (np.arange(100) + 0.5) / 100)
    x, y = aperture_points(scene.camera, u.ravel(), v.ravel())
    assert abs(np.abs(x).max() / 0.1 - 1.0) < 0.015 and abs(np.abs(y).max() / 0.2 - 1.0) < 0.015


def test_lens_samples_are_stratified_per_pixel_and_deterministic():
    n = 4
    ids = np.array([7, 65536 * 3 + 11, 123456])
    u, v = lens_positions(ids, n, seed=5)
    assert ((u >= 0) & (u < 1) & (v >= 0) & (v < 1)).all()
    strata = (np.floor(u * n) + n * np.floor(v * n)).reshape(n * n, len(ids))
    for column in strata.T:  # each pixel covers every lens stratum once
        assert sorted(column) == list(range(n * n))
    # Different pixels deal their lens strata in different orders (no lockstep with the
    # pixel strata), and the same call gives the same numbers.
    assert not np.array_equal(strata[:, 0], strata[:, 1])
    u2, v2 = lens_positions(ids, n, seed=5)
    assert np.array_equal(u, u2) and np.array_equal(v, v2)


def test_dilate_grows_a_mask_by_a_square():
    mask = np.zeros((9, 11), bool)
    mask[4, 5] = True
    grown = dilate(mask, 2)
    assert grown.sum() == 25 and grown[2:7, 3:8].all()
    assert dilate(mask, 0) is mask


# --- rays ----------------------------------------------------------------------------------

@pytest.mark.parametrize("orthographic", [False, True])
def test_lens_rays_meet_the_pinhole_ray_on_the_plane_in_focus(orthographic):
    scene = defocus_scene(0.3, blades=6, rotation=0.4, ratio=1.5, orthographic=orthographic)
    camera = scene.camera
    rng = np.random.default_rng(1)
    px, py = rng.uniform(0, SIZE, 50), rng.uniform(0, SIZE, 50)
    lu, lv = rng.uniform(0, 1, 50), rng.uniform(0, 1, 50)
    o0, d0, _, cos0 = generate_camera_rays(camera, px, py)
    o1, d1, t1, cos1 = lens_camera_rays(camera, px, py, lu, lv)
    assert np.allclose(np.linalg.norm(d1, axis=0), 1.0)
    axis = -camera.cam_to_world[:3, 2]
    eye = camera.cam_to_world[:3, 3]

    def on_focus_plane(o, d):
        depth0 = (o - eye[:, None]).T @ axis
        t = (FOCUS - depth0) / (d.T @ axis)
        return o + d * t

    assert np.allclose(on_focus_plane(o0, d0), on_focus_plane(o1, d1), atol=1e-9)
    # The origins are on the near clip plane's side of the lens, as Cycles starts them.
    assert np.allclose(cos0, cos1)
    assert (t1 > 0).all()


def test_the_circle_of_confusion_is_the_thin_lens_formula():
    scene = defocus_scene(0.25)
    pix = pixel_size(scene.camera)
    for z in (1.0, 2.0, 10.0, 40.0, np.inf):
        want = 2.0 * 0.25 * abs(1.0 / z - 1.0 / FOCUS) / pix
        assert math.isclose(float(circle_of_confusion_pixels(scene.camera, z)), want,
                            rel_tol=1e-12, abs_tol=1e-12)
    assert float(circle_of_confusion_pixels(scene.camera, FOCUS)) == 0.0


# --- the image of an out-of-focus square ---------------------------------------------------

def test_an_out_of_focus_square_blurs_into_the_thin_lens_circle_of_confusion():
    """A disk aperture: <r^2> of a uniform disk of diameter c is c^2 / 8."""
    scene = defocus_scene(0.3)
    coc = expected_coc(scene)
    assert 30.0 < coc < 60.0
    renderer = render_scene(scene)
    diameter = math.sqrt(8.0 * kernel_second_moment(image(renderer),
                                                    square_side_pixels(scene)))
    assert abs(diameter / coc - 1.0) < 0.02, (diameter, coc)
    # Nothing of the square is left outside the blurred disk (plus the square itself).
    img = image(renderer)
    cx, cy, _, _ = moments(img)
    ys, xs = np.mgrid[0:SIZE, 0:SIZE] + 0.5
    reach = np.hypot(xs - cx, ys - cy)[img > 0]
    limit = 0.5 * coc + square_side_pixels(scene) / math.sqrt(2.0) + 1.0
    assert reach.max() <= limit


def test_a_square_beyond_the_plane_in_focus_blurs_by_the_same_formula():
    near = defocus_scene(0.3, focus=1.0)  # |1/2 - 1/1| = 0.5: the image is upright
    coc = expected_coc(near)
    diameter = math.sqrt(8.0 * kernel_second_moment(image(render_scene(near)),
                                                    square_side_pixels(near)))
    assert abs(diameter / coc - 1.0) < 0.02, (diameter, coc)


@pytest.mark.parametrize("rotation", [0.0, math.radians(20.0)])
def test_six_blades_image_a_hexagon_turned_by_the_rotation(rotation):
    scene = defocus_scene(0.3, blades=6, rotation=rotation)
    coc = expected_coc(scene)  # the hexagon's circumscribed circle
    img = image(render_scene(scene))
    second = kernel_second_moment(img, square_side_pixels(scene))
    radius = 0.5 * coc
    assert abs(second / (radius * radius * 5.0 / 12.0) - 1.0) < 0.04
    # The hexagon's corners: the sixth angular harmonic of the image points at them
    # (corners at rotation + (2k + 1) pi / 6, so 6 theta = 6 rotation + pi there; the
    # square in front of the focus plane images the aperture upside down, which a hexagon
    # does not notice).
    cx, cy, _, _ = moments(img)
    ys, xs = np.mgrid[0:SIZE, 0:SIZE] + 0.5
    theta = np.arctan2(ys - cy, xs - cx)
    r = np.hypot(xs - cx, ys - cy)
    harmonic = (img * r ** 6 * np.exp(6j * theta)).sum()
    turned = np.angle(harmonic * np.exp(-1j * (6.0 * rotation + math.pi))) / 6.0
    # Within 3 degrees (the blades are 60 degrees apart; the pixel grid and the square's
    # corners pull the harmonic by about 2).
    assert abs(turned) < math.radians(3.0)


def test_the_anamorphic_ratio_squeezes_the_blur_in_x():
    ratio = 2.0
    scene = defocus_scene(0.3, ratio=ratio)
    img = image(render_scene(scene))
    side = square_side_pixels(scene)
    _, _, mxx, myy = moments(img)
    # A uniform disk's <x^2> is radius^2 / 4; the square and the pixel box add a^2/12, 1/12.
    radius_y = 0.5 * expected_coc(defocus_scene(0.3))
    kernel_x = mxx - side * side / 12.0 - 1.0 / 12.0
    kernel_y = myy - side * side / 12.0 - 1.0 / 12.0
    assert abs(math.sqrt(4.0 * kernel_y) / radius_y - 1.0) < 0.03
    assert abs(math.sqrt(kernel_x / kernel_y) * ratio - 1.0) < 0.03


def test_an_orthographic_lens_blurs_by_its_own_formula():
    scene = defocus_scene(0.3, orthographic=True, focus=4.0)
    coc = expected_coc(scene)  # 2 A |1 - z / f| / pixel, z from the camera
    assert 10.0 < coc < 60.0
    pix = pixel_size(scene.camera)
    side = SIDE / pix
    diameter = math.sqrt(8.0 * kernel_second_moment(image(render_scene(scene)), side))
    assert abs(diameter / coc - 1.0) < 0.03, (diameter, coc)


# --- what must not change ------------------------------------------------------------------

def focus_scene(aperture, mode="ADAPTIVE", threads=0, chunk_rays=1 << 16):
    """smooth_spheres' ground and spheres with the camera focused on the big sphere and a
    box close to the lens, far out of focus."""
    scene = smooth_spheres()
    eye = scene.camera.cam_to_world[:3, 3]
    focus = float(np.linalg.norm(np.array([-0.9, 0.0, 0.8]) - eye))
    camera = replace(scene.camera, aperture_size=aperture, focus_distance=focus)
    scene.camera = camera
    scene.settings = Settings(antialiasing=mode, samples=4, threads=threads,
                              chunk_rays=chunk_rays)
    return scene


def with_foreground_box(scene):
    near = box((0.2, -4.0, 1.6), (0.3, 0.3, 0.3))
    mesh = MeshBuilder().add(ground(4.0), 0).add(near, 3)
    extra = mesh.scene(scene.materials, scene.lights, scene.camera)
    n = len(scene.vertices)
    scene.vertices = np.concatenate([scene.vertices, extra.vertices[4:]])
    scene.faces = np.concatenate([scene.faces, extra.faces[2:] - 4 + n])
    scene.face_material = np.concatenate([scene.face_material, extra.face_material[2:]])
    scene.corner_normals = np.concatenate([scene.corner_normals,
                                           np.zeros((len(extra.faces) - 2, 3, 3), np.float32)
                                           + np.float32([0, 0, 1])])
    scene.face_object = np.concatenate([scene.face_object,
                                        np.full(len(extra.faces) - 2, 9, np.int32)])
    scene.validate()
    return scene


@pytest.mark.parametrize("mode", ["NONE", "ADAPTIVE"])
def test_in_focus_pixels_and_the_depth_pass_are_the_pinhole_render(mode):
    pinhole = render_scene(with_foreground_box(focus_scene(0.0, mode)))
    lens = BandRenderer(with_foreground_box(focus_scene(0.08, mode)))
    lens.run()
    defocused = lens.lens_mask
    assert 0 < lens.lens_pixels == defocused.sum() < 0.9 * defocused.size
    same = ~defocused
    assert np.array_equal(pinhole.film.rgba()[same], lens.film.rgba()[same])
    assert np.array_equal(pinhole.film.depth, lens.film.depth)
    # The blurred pixels did change, and took n x n samples.
    assert not np.array_equal(pinhole.film.rgba()[defocused], lens.film.rgba()[defocused])
    assert (lens.film.count[defocused] == 16).all()
    edges = lens.refined_pixels - lens.lens_pixels  # in-focus edges: pinhole strata
    assert lens.accel.stats.rays.get("pinhole depth", 0) <= 16 * defocused.sum()
    assert mode == "ADAPTIVE" or (edges == 0 and "pinhole depth" not in lens.accel.stats.rays)


def test_uniform_sampling_keeps_the_pinhole_depth_pass():
    pinhole = render_scene(focus_scene(0.0, "UNIFORM"))
    lens = render_scene(focus_scene(0.08, "UNIFORM"))
    assert np.array_equal(pinhole.film.depth, lens.film.depth)
    assert lens.lens_pixels == lens.film.pixel_count
    assert not np.array_equal(pinhole.film.rgba(), lens.film.rgba())


def test_the_pixels_a_blurred_foreground_spreads_over_are_refined():
    scene = with_foreground_box(focus_scene(0.08, "NONE"))
    renderer = BandRenderer(scene)
    renderer.run()
    coc = circle_of_confusion_pixels(scene.camera, renderer.film.depth)
    coc[~np.isfinite(renderer.film.depth)] = 0.0
    blurred = coc > 0.5
    grow = math.ceil(0.5 * coc[blurred].max())
    w, h = renderer.film.width, renderer.film.height
    ys, xs = np.divmod(np.flatnonzero(blurred), w)
    flagged = renderer.defocused_pixels().reshape(h, w)
    # Every pixel within the widest half circle of a blurred one is refined.
    for y, x in zip(ys[::7], xs[::7]):
        assert flagged[max(0, y - grow):y + grow + 1, max(0, x - grow):x + grow + 1].all()


def test_images_do_not_depend_on_threads_or_bands():
    a = render_scene(with_foreground_box(focus_scene(0.08, "ADAPTIVE", threads=1,
                                                     chunk_rays=1 << 16)))
    b = render_scene(with_foreground_box(focus_scene(0.08, "ADAPTIVE", threads=2,
                                                     chunk_rays=700)))
    assert np.array_equal(a.film.rgba(), b.film.rgba())
    assert np.array_equal(a.film.depth, b.film.depth)
    c = render_scene(focus_scene(0.08, "UNIFORM", threads=2, chunk_rays=500))
    d = render_scene(focus_scene(0.08, "UNIFORM", threads=1))
    assert np.array_equal(c.film.rgba(), d.film.rgba())


def test_without_an_aperture_nothing_changes():
    """A camera without depth of field (aperture 0, whatever its other lens fields) renders
    exactly as one that never had them, and traces no pinhole-depth ray."""
    plain = render_scene(focus_scene(0.0))
    scene = focus_scene(0.0)
    scene.camera = replace(scene.camera, focus_distance=3.0, aperture_blades=6,
                           aperture_rotation=1.0, aperture_ratio=2.0)
    other = render_scene(scene)
    assert np.array_equal(plain.film.rgba(), other.film.rgba())
    assert "pinhole depth" not in other.accel.stats.rays
    assert other.lens_pixels == 0


def test_one_sample_per_pixel_stays_the_pinhole_render():
    pinhole = render_scene(focus_scene(0.0, "NONE"))
    scene = focus_scene(0.08, "NONE")
    scene.settings = replace(scene.settings, samples=1)
    lens = render_scene(scene)
    assert np.array_equal(pinhole.film.rgba(), lens.film.rgba())


def test_a_bad_aperture_is_refused_with_a_sentence():
    scene = defocus_scene(0.1)
    for bad in (dict(aperture_size=np.nan), dict(aperture_size=-1.0),
                dict(focus_distance=0.0), dict(aperture_ratio=0.0)):
        with pytest.raises(ValueError, match="aperture"):
            replace(scene.camera, **bad)


def test_depth_of_field_is_cheap_where_nothing_is_blurred():
    """Focused at infinity on a scene far away, a tiny aperture refines nothing."""
    scene = focus_scene(1e-6)
    renderer = render_scene(scene)
    assert renderer.lens_pixels == 0


def test_lights_and_shading_see_lens_rays_like_camera_rays():
    """A lit, in-focus plane: lens samples of pixels on the focus plane see the same
    surface point's shading as the pinhole ray (a diffuse plane under a point light changes
    slowly), so the blurred image of a uniformly lit wall stays that wall's colour."""
    mats = Materials.from_list([dict(name="wall", diffuse=(0.6, 0.6, 0.6))])
    wall = quad([(-20, 5, -20), (20, 5, -20), (20, 5, 20), (-20, 5, 20)])
    camera = perspective_camera((0.0, -DISTANCE, 0.0), (0.0, 0.0, 0.0), size=(32, 32))
    lights = Lights.from_list([point_light((0.0, -1.0, 0.0), (1, 1, 1), 50000.0)])
    pinhole = MeshBuilder().add(wall, 0).scene(mats, lights, camera,
                                               settings=Settings(antialiasing="UNIFORM"))
    lens = MeshBuilder().add(wall, 0).scene(
        mats, lights, replace(camera, aperture_size=0.05, focus_distance=2.0),
        settings=Settings(antialiasing="UNIFORM"))
    a, b = render_scene(pinhole).film.rgba(), render_scene(lens).film.rgba()
    assert np.allclose(a, b, rtol=0.03)


# --- the viewport --------------------------------------------------------------------------

def test_the_viewport_shows_depth_of_field_after_a_pinhole_coarse_pass():
    from engine.tracer.progressive import pass_plan, pass_scene, same_view

    scene = focus_scene(0.08, "ADAPTIVE")
    coarse, final = pass_plan(scene.settings)
    assert not pass_scene(scene, coarse).camera.depth_of_field
    assert pass_scene(scene, final).camera.aperture_size == 0.08
    # A new F-stop or focus is a new view (the progressive renderer restarts).
    assert not same_view(scene.camera, replace(scene.camera, aperture_size=0.04))
    assert not same_view(scene.camera, replace(scene.camera, focus_distance=2.0))
    assert same_view(focus_scene(0.0).camera,
                     replace(focus_scene(0.0).camera, focus_distance=2.0))


# --- export of bad lens values (the export module without Blender) -------------------------

@pytest.mark.parametrize("bad", [dict(aperture_fstop=math.nan), dict(focus_distance=math.inf),
                                 dict(aperture_ratio=math.nan), dict(aperture_rotation=-math.inf)])
def test_a_non_finite_lens_value_is_reported_and_renders_without_depth_of_field(bad):
    from types import SimpleNamespace

    from engine.export.camera import depth_of_field
    from engine.export.report import ExportReport

    dof = dict(use_dof=True, aperture_fstop=2.8, focus_distance=5.0, focus_object=None,
               focus_subtarget="", aperture_blades=0, aperture_rotation=0.0,
               aperture_ratio=1.0)
    dof.update(bad)
    cam = SimpleNamespace(lens=50.0, dof=SimpleNamespace(**dof))
    report = ExportReport()
    assert depth_of_field(cam, np.eye(4), False, None, report) == {}
    assert len(report.warnings) == 1 and "not a finite number" in report.warnings[0]
