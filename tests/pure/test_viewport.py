"""The viewport without Blender: the progressive scheduler (engine/tracer/progressive.py) and the
viewport camera maths (engine/tracer/camera.py).

The scheduler's passes must come in order (coarse, full, anti-aliased), end in exactly the
F12 image of the view, stop when a new view arrives, and keep the BVH across views. The
camera maths must turn Blender's view and window matrices, and a camera view's zoom and
offset, into the rays Blender and Cycles would trace.
"""

import copy
import dataclasses
import math
import time

import numpy as np
import pytest

from engine.tracer.bands import render_scene
from engine.tracer.camera import (
    camera_zoom_factor,
    generate_camera_rays,
    view_plane,
    window_camera,
    window_view_plane,
)
from engine.tracer.progressive import (
    ProgressiveRenderer,
    ViewportSession,
    pass_plan,
    pass_scene,
    preview_settings,
    scaled_camera,
    upscale_nearest,
    with_camera,
)
from engine.tracer.scene import Camera
from tests.support import scenes_pure as sp

SIZE = (96, 64)


class RecordingRenderer(ProgressiveRenderer):
    """Keeps a copy of the image of every finished pass."""

    def __init__(self, *args, **kwargs):
        self.images = {}
        super().__init__(*args, **kwargs)

    def _finish(self, view, name, image, started):
        super()._finish(view, name, image, started)
        self.images[(view, name)] = np.array(image, np.float32)


def boxes(antialiasing="NONE", samples=3, size=SIZE, **settings):
    scene = sp.boxes_point_lights()
    scene.camera = sp.perspective_camera((3.9, -4.6, 3.1), (0.0, 0.2, 0.4), lens=32.0,
                                         size=size)
    scene.settings = dataclasses.replace(scene.settings, antialiasing=antialiasing,
                                         samples=samples, **settings)
    return scene


def f12(scene):
    """The F12 path's image of a SceneData: (height, width, 4), rows bottom to top."""
    film = render_scene(scene).film
    return film.rgba().reshape(film.height, film.width, 4)


@pytest.fixture
def renderer():
    made = []

    def make(**kwargs):
        made.append(RecordingRenderer(**kwargs))
        return made[-1]

    yield make
    for r in made:
        assert r.close(timeout=30.0), "the viewport thread did not end"


# --- the pass plan ------------------------------------------------------------------------

@pytest.mark.parametrize("mode, names", [
    ("NONE", ["coarse", "full"]),
    ("UNIFORM", ["coarse", "full", "antialiased"]),
    ("ADAPTIVE", ["coarse", "full", "antialiased"]),
])
def test_passes_come_coarse_then_full_then_antialiased(renderer, mode, names):
    r = renderer()
    view = r.restart(boxes(mode))
    assert r.wait(60) and r.error is None
    assert [name for v, name, _ in r.passes] == names
    assert all(v == view for v, _, _ in r.passes)
    seconds = [s for _, _, s in r.passes]
    assert seconds == sorted(seconds)
    assert r.snapshot().pass_name == names[-1]


def test_one_sample_or_the_depth_map_has_no_antialiased_pass():
    settings = boxes("UNIFORM", samples=1).settings
    assert [p.name for p in pass_plan(settings)] == ["coarse", "full"]
    depth = dataclasses.replace(boxes("ADAPTIVE").settings, output="DEPTH")
    assert [p.name for p in pass_plan(depth)] == ["coarse", "full"]


@pytest.mark.parametrize("mode", ["NONE", "UNIFORM", "ADAPTIVE"])
def test_the_last_pass_is_the_f12_image_bit_for_bit(renderer, mode):
    scene = boxes(mode)
    r = renderer()
    r.restart(scene)
    assert r.wait(60) and r.error is None
    final = r.snapshot()
    assert final.size == SIZE
    np.testing.assert_array_equal(final.image, f12(scene))
    # The full pass is the one-ray-per-pixel F12 image, whatever the anti-aliasing.
    none = dataclasses.replace(scene.settings, antialiasing="NONE")
    np.testing.assert_array_equal(r.images[(1, "full")],
                                  f12(dataclasses.replace(scene, settings=none)))


def test_the_coarse_pass_is_an_eighth_of_the_resolution_upscaled_nearest(renderer):
    scene = boxes("NONE")
    r = renderer()
    r.restart(scene)
    assert r.wait(60)
    coarse = r.images[(1, "coarse")]
    assert coarse.shape == (SIZE[1], SIZE[0], 4)
    small = scaled_camera(scene.camera, 8)
    assert (small.width, small.height) == (12, 8)
    reference = f12(with_camera(scene, small))
    # Every 8 x 8 block is one coarse pixel, the one traced through that block's centre.
    np.testing.assert_array_equal(coarse, np.repeat(np.repeat(reference, 8, 0), 8, 1))
    assert len(np.unique(coarse.reshape(-1, 4), axis=0)) < 12 * 8 + 1


def test_upscale_of_a_size_not_divisible_by_the_scale():
    coarse = np.arange(3 * 2 * 4, dtype=np.float32).reshape(6, 4)  # 3 x 2 pixels
    image = upscale_nearest(coarse, 3, 2, 7, 5)
    assert image.shape == (5, 7, 4)
    # Output pixel centres (x + 0.5) * 3 / 7 fall in coarse columns 0 0 1 1 1 2 2, and
    # (y + 0.5) * 2 / 5 in coarse rows 0 0 1 1 1.
    assert [int(p[0]) // 4 for p in image[0]] == [0, 0, 1, 1, 1, 2, 2]
    assert [int(row[0][0]) // 12 for row in image] == [0, 0, 1, 1, 1]


# --- restarts -----------------------------------------------------------------------------

def test_a_restart_cancels_the_work_in_flight(renderer):
    slow = boxes("UNIFORM", samples=4, size=(320, 240))  # 1.2 M rays in 38 work items
    other = with_camera(slow, sp.perspective_camera((-3.0, -4.0, 2.5), (0.0, 0.0, 0.5),
                                                    lens=28.0, size=(320, 240)))
    r = renderer()
    first = r.restart(slow)
    while True:  # until the first bands of the anti-aliasing pass are on show
        snapshot = r.snapshot()
        if snapshot is not None and snapshot.pass_name == "antialiased":
            break
        assert r.busy and r.error is None
        time.sleep(0.001)
    second = r.restart(other)
    assert r.wait(120) and r.error is None
    cancelled = [h for h in r.history if h[0] == first and h[1] == "antialiased"]
    assert cancelled, "the first view's anti-aliasing pass never started"
    _, _, finished, items, was_cancelled, _ = cancelled[0]
    assert was_cancelled and finished < items
    assert (first, "antialiased") not in r.images
    assert [name for v, name, _ in r.passes if v == second] == ["coarse", "full",
                                                                  "antialiased"]
    np.testing.assert_array_equal(r.snapshot().image, f12(other))
    assert r.bvh_builds == 1


def test_a_view_change_keeps_the_bvh_a_geometry_change_rebuilds_it(renderer):
    scene = boxes("NONE")
    r = renderer()
    r.restart(scene)
    assert r.wait(60)
    turned = sp.perspective_camera((-3.9, -4.6, 3.1), (0.0, 0.2, 0.4), lens=32.0, size=SIZE)
    r.restart(with_camera(scene, turned))
    assert r.wait(60)
    recoloured = copy.copy(scene)
    recoloured.materials = sp.Materials.from_list([dict(diffuse=(0.1, 0.9, 0.1))] * 4)
    r.restart(recoloured)
    assert r.wait(60) and r.bvh_builds == 1
    np.testing.assert_array_equal(r.snapshot().image, f12(recoloured))
    moved = dataclasses.replace(scene, vertices=scene.vertices + np.float32(0.25))
    r.restart(moved)
    assert r.wait(60) and r.bvh_builds == 2
    np.testing.assert_array_equal(r.snapshot().image, f12(moved))


def test_bands_of_a_pass_show_before_the_pass_ends(renderer):
    """With work items of a few rows, the image changes many times within a pass."""
    scene = boxes("UNIFORM", samples=2)
    r = renderer(chunk_rays=SIZE[0] * 8)
    r.restart(scene)
    assert r.wait(60)
    passes = len(r.passes)
    assert r.generation > passes + 8  # bands of 8 rows: 8 per full-resolution pass
    np.testing.assert_array_equal(r.snapshot().image, f12(scene))


def test_a_bad_setting_is_an_error_message_not_a_dead_thread(renderer):
    scene = boxes("NONE", output="DEPTH", depth_auto=False, depth_near=5.0, depth_far=1.0)
    r = renderer()
    r.restart(scene)
    assert r.wait(60)
    assert r.error is not None and "near" in r.error[0].lower()
    r.restart(boxes("NONE"))
    assert r.wait(60) and r.error is None and r.snapshot().pass_name == "full"


def test_the_depth_map_output_shows_its_greys(renderer):
    scene = boxes("NONE", output="DEPTH")
    r = renderer()
    r.restart(scene)
    assert r.wait(60) and r.error is None
    image = r.snapshot().image
    assert np.allclose(image[..., 0], image[..., 1]) and np.allclose(image[..., 0],
                                                                      image[..., 2])
    assert image[..., 0].max() > image[..., 0].min()


def test_the_session_restarts_only_on_a_change():
    session = ViewportSession(RecordingRenderer())
    try:
        scene = boxes("NONE")
        assert session.show(scene, scene.camera)
        assert not session.show(scene, copy.deepcopy(scene.camera))  # equal view
        assert not session.show()
        moved = copy.deepcopy(scene.camera)
        moved.cam_to_world[0, 3] += 1e-3
        assert session.show(camera=moved)
        assert not session.show(scene=with_camera(scene, moved))  # the same export
        assert session.show(scene=dataclasses.replace(scene))  # a new export
        assert session.renderer.wait(60)
        assert session.renderer.view == 3
    finally:
        assert session.close()


def test_pass_scenes_share_the_arrays_and_keep_the_settings():
    scene = boxes("ADAPTIVE", samples=4, max_depth=3)
    plan = pass_plan(scene.settings)
    coarse = pass_scene(scene, plan[0])
    assert coarse.vertices is scene.vertices and coarse.faces is scene.faces
    assert coarse.settings.antialiasing == "NONE" and coarse.settings.max_depth == 3
    assert (coarse.camera.width, coarse.camera.height) == (12, 8)
    assert coarse.camera.plane_min == scene.camera.plane_min
    assert scene.settings.antialiasing == "ADAPTIVE"  # the view's own settings untouched


def test_preview_settings_are_shallow_and_lightly_antialiased():
    settings = preview_settings(sp.Settings(max_depth=12, antialiasing="UNIFORM", samples=8))
    assert (settings.max_depth, settings.antialiasing, settings.samples) == (4, "ADAPTIVE", 2)
    assert preview_settings(sp.Settings(max_depth=1)).max_depth == 1
    assert preview_settings(sp.Settings(antialiasing="NONE")).antialiasing == "NONE"


# --- camera maths -------------------------------------------------------------------------

def perspective_m4(left, right, bottom, top, near, far):
    """Blender's perspective_m4 (BLI math_geom.cc), as the row-major matrix mathutils shows."""
    m = np.zeros((4, 4))
    m[0, 0] = 2.0 * near / (right - left)
    m[1, 1] = 2.0 * near / (top - bottom)
    m[0, 2] = (right + left) / (right - left)
    m[1, 2] = (top + bottom) / (top - bottom)
    m[2, 2] = -(far + near) / (far - near)
    m[3, 2] = -1.0
    m[2, 3] = -2.0 * near * far / (far - near)
    return m


def orthographic_m4(left, right, bottom, top, near, far):
    m = np.eye(4)
    m[0, 0] = 2.0 / (right - left)
    m[0, 3] = -(right + left) / (right - left)
    m[1, 1] = 2.0 / (top - bottom)
    m[1, 3] = -(top + bottom) / (top - bottom)
    m[2, 2] = -2.0 / (far - near)
    m[2, 3] = -(far + near) / (far - near)
    return m


def window_matrix_of(camera):
    """The window matrix Blender builds for a camera: the view plane scaled to the near
    plane (BKE_camera_params_compute_matrix), in float32 like RegionView3D's."""
    (x0, y0), (x1, y1) = camera.plane_min, camera.plane_max
    if camera.orthographic:
        m = orthographic_m4(x0, x1, y0, y1, camera.clip_start, camera.clip_end)
    else:
        n = camera.clip_start
        m = perspective_m4(x0 * n, x1 * n, y0 * n, y1 * n, n, camera.clip_end)
    return m.astype(np.float32)


def rays(camera, width, height):
    px, py = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    return generate_camera_rays(camera, px.ravel(), py.ravel())


@pytest.mark.parametrize("plane, clip", [(((-0.7, -0.4), (0.7, 0.4)), (0.01, 1000.0)),
                                         (((-0.2, 0.1), (0.9, 0.5)), (0.5, 40.0))])
def test_window_matrix_gives_back_its_view_plane_and_clip(plane, clip):
    (x0, y0), (x1, y1) = plane
    n, f = clip
    lo, hi, ortho, near, far = window_view_plane(perspective_m4(x0 * n, x1 * n, y0 * n,
                                                                y1 * n, n, f))
    assert not ortho
    np.testing.assert_allclose([*lo, *hi], [x0, y0, x1, y1], rtol=1e-12)
    np.testing.assert_allclose([near, far], clip, rtol=1e-9)
    lo, hi, ortho, near, far = window_view_plane(orthographic_m4(x0, x1, y0, y1, -f / 2,
                                                                 f / 2))
    assert ortho
    np.testing.assert_allclose([*lo, *hi], [x0, y0, x1, y1], rtol=1e-12)
    np.testing.assert_allclose([near, far], [-f / 2, f / 2], rtol=1e-12)


@pytest.mark.parametrize("kind", ["perspective", "orthographic"])
def test_a_viewport_camera_from_view_matrices_reproduces_the_scene_cameras_rays(kind):
    width, height = 64, 40
    if kind == "perspective":
        scene_camera = sp.perspective_camera((3.0, -5.0, 2.0), (0.2, 0.5, 0.3), lens=27.0,
                                             shift=(0.1, -0.05), clip=(0.05, 200.0),
                                             size=(width, height))
    else:
        # Blender's orthographic viewport: ortho scale = view distance x 36 / lens, and
        # clip from -clip_end / 2 to +clip_end / 2 (BKE_camera_params_from_view3d).
        scene_camera = sp.orthographic_camera((3.0, -5.0, 2.0), (0.2, 0.5, 0.3),
                                              ortho_scale=8.0 * 36.0 / 50.0,
                                              clip=(-500.0, 500.0), size=(width, height))
    view_matrix = np.linalg.inv(scene_camera.cam_to_world).astype(np.float32)
    clip = (scene_camera.clip_start, scene_camera.clip_end)
    viewport = window_camera(view_matrix, window_matrix_of(scene_camera), width, height,
                             clip=clip)
    assert viewport.orthographic == (kind == "orthographic")
    # The float32 window matrix alone gives the clip distances to about 2e-4 (perspective).
    unclipped = window_camera(view_matrix, window_matrix_of(scene_camera), width, height)
    np.testing.assert_allclose([unclipped.clip_start, unclipped.clip_end], clip, rtol=1e-3)
    o_ref, d_ref, t_ref, _ = rays(scene_camera, width, height)
    o, d, t, _ = rays(viewport, width, height)
    # float32 matrices (mathutils): a few float32 ulps of the ray frame.
    scale = np.abs(o_ref).max()
    np.testing.assert_allclose(d, d_ref, atol=2e-6)
    np.testing.assert_allclose(o, o_ref, atol=2e-6 * scale)
    np.testing.assert_allclose(t, t_ref, rtol=1e-5)


def test_a_degenerate_window_matrix_is_a_clear_error():
    with pytest.raises(ValueError, match="projection"):
        window_camera(np.eye(4), np.zeros((4, 4)), 10, 10)


def cycles_camera_view_plane(width, height, sensor_width, sensor_height, fit, lens,
                             view_camera_zoom, offset, shift=(0.0, 0.0), ortho_scale=None):
    """Cycles' blender_camera_from_view + blender_camera_viewplane (blender/camera.cpp) for
    a camera view, then the view plane at distance 1 (viewplane * tan(fov / 2)), written
    independently of engine/tracer/camera.py."""
    zoom = 2.0 / (1.41421 + view_camera_zoom / 50.0) ** 2 * 2.0
    xratio, yratio = float(width), float(height)
    if fit == "AUTO":
        horizontal, sensor = xratio > yratio, sensor_width
    elif fit == "HORIZONTAL":
        horizontal, sensor = True, sensor_width
    else:
        horizontal, sensor = False, sensor_height
    if horizontal:
        aspectratio = xratio / yratio
        aspect = np.array([aspectratio, 1.0])
    else:
        aspectratio = yratio / xratio
        aspect = np.array([1.0, aspectratio])
    if ortho_scale is not None:
        aspect *= ortho_scale / (aspectratio * 2.0)
        aspectratio = ortho_scale / 2.0
    dv = 2.0 * (aspectratio * np.array(shift) + np.array(offset) * aspect * 2.0)
    lo, hi = -aspect * zoom + dv, aspect * zoom + dv
    if ortho_scale is None:
        tan_half = 0.5 * sensor / lens / aspectratio
        lo, hi = lo * tan_half, hi * tan_half
    return tuple(lo), tuple(hi)


@pytest.mark.parametrize("size, fit, zoom, offset, shift, ortho", [
    ((800, 450), "AUTO", 0.0, (0.0, 0.0), (0.0, 0.0), None),
    ((800, 450), "AUTO", 12.5, (0.11, -0.07), (0.2, 0.1), None),
    ((450, 800), "AUTO", -20.0, (0.05, 0.2), (0.0, -0.3), None),
    ((600, 500), "VERTICAL", 30.0, (-0.1, 0.1), (0.1, 0.0), None),
    ((640, 360), "HORIZONTAL", 5.0, (0.02, 0.03), (0.0, 0.0), 6.5),
])
def test_camera_view_plane_matches_cycles(size, fit, zoom, offset, shift, ortho):
    width, height = size
    ours = view_plane(width, height, 36.0, 24.0, fit, lens=42.0, ortho_scale=ortho,
                      shift=shift, zoom=camera_zoom_factor(zoom), offset=offset)
    cycles = cycles_camera_view_plane(width, height, 36.0, 24.0, fit, 42.0, zoom, offset,
                                      shift, ortho)
    # Cycles writes sqrt(2) as 1.41421f: a relative 3e-6 in the zoom.
    np.testing.assert_allclose(np.ravel(ours), np.ravel(cycles), rtol=2e-5, atol=1e-7)


def test_camera_view_zoom_factor():
    assert camera_zoom_factor(0.0) == pytest.approx(2.0)  # the frame fills half the view
    assert camera_zoom_factor(50.0 * (2.0 - math.sqrt(2.0))) == pytest.approx(1.0)
    assert camera_zoom_factor(30.0) < camera_zoom_factor(0.0) < camera_zoom_factor(-30.0)


def test_a_camera_view_at_zoom_one_is_the_f12_camera_bit_for_bit():
    f12_plane = view_plane(800, 450, 36.0, 24.0, "AUTO", lens=35.0, shift=(0.1, -0.2))
    viewport = view_plane(800, 450, 36.0, 24.0, "AUTO", lens=35.0, shift=(0.1, -0.2),
                          zoom=1.0, offset=(0.0, 0.0))
    assert viewport == f12_plane
    # An offset of (0.25, 0) moves the plane by half the image width (2 x offset).
    moved = view_plane(800, 450, 36.0, 24.0, "AUTO", lens=35.0, offset=(0.25, 0.0))
    still = view_plane(800, 450, 36.0, 24.0, "AUTO", lens=35.0)
    width = still[1][0] - still[0][0]
    assert moved[0][0] - still[0][0] == pytest.approx(0.5 * width)
    assert moved[0][1] == pytest.approx(still[0][1])


def test_viewport_camera_is_a_plain_camera():
    camera = window_camera(np.eye(4), perspective_m4(-0.1, 0.1, -0.05, 0.05, 0.1, 100.0),
                           40, 20)
    assert isinstance(camera, Camera) and camera.region == (0, 0, 40, 20)
    assert camera.clip_start == pytest.approx(0.1) and camera.clip_end == pytest.approx(100.0)


def test_pass_records_stay_bounded():
    from engine.tracer.progressive import HISTORY, trim
    records = list(range(2 * HISTORY + 1))
    trim(records)
    assert records == list(range(HISTORY + 1, 2 * HISTORY + 1))
    short = list(range(10))
    trim(short)
    assert short == list(range(10))
