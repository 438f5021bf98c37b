"""End to end in real Blender: the add-on registered as the package `lumina`, scenes built
with bpy, F12 (bpy.ops.render.render(write_still=True)) and the written image read back.

Every test starts from scenes.reset_scene() (factory settings, empty) and leaves Lumina
registered, so the order of tests (and of other test files in the same process) does not
matter.
"""

import math

import bpy
import numpy as np
import pytest

from tests.support.cycles import (
    assert_finite,
    diffuse_bsdf_material,
    ensure_lumina,
    fresh_scene,
    linear_colour_management,
    lumina_engine_available,
    plane,
    render_linear,
    render_to,
    scenes,
    srgb_encode,
    stats,
)


def top_down_camera(scale, height=10.0):
    """An orthographic camera above the origin looking down -Z (+X right, +Y up in the
    image), so pixels map to ground positions without any projection maths."""
    camera = scenes.add_camera((0.0, 0.0, height), (0.0, 0.0, 0.0))
    camera.rotation_euler = (0.0, 0.0, 0.0)
    camera.data.type = "ORTHO"
    camera.data.ortho_scale = scale
    return camera


def ground_pixel(x, y, width, height, scale):
    """(row from the top, column) of the pixel that sees ground point (x, y) through
    top_down_camera(scale) at width x height (width >= height)."""
    column = int((x / scale + 0.5) * width)
    row = int((0.5 - y / (scale * height / width)) * height)
    return row, column


# --- registration ------------------------------------------------------------------------

def test_factory_reset_keeps_lumina_usable():
    scenes.reset_scene()
    addon = ensure_lumina()
    scene = bpy.context.scene
    scene.render.engine = "LUMINA"
    assert scene.render.engine == "LUMINA"
    assert scene.lumina.max_depth == 8 and scene.lumina.shadows
    assert addon.engine.render_engine.LuminaRenderEngine.is_registered


def test_unregister_and_register_twice_then_render(lumina, tmp_path):
    for cycle in range(2):
        lumina.unregister()
        assert not hasattr(bpy.types.Scene, "lumina")
        assert not lumina_engine_available()
        assert "LUMINA" not in bpy.types.RENDER_PT_format.COMPAT_ENGINES
        lumina.register()
        assert hasattr(bpy.types.Scene, "lumina")
        assert "LUMINA" in bpy.types.RENDER_PT_format.COMPAT_ENGINES

        scene = fresh_scene("LUMINA", 64, 48, world=(0.1, 0.1, 0.1))
        plane("Ground", 10.0, diffuse_bsdf_material("Grey", (0.8, 0.8, 0.8)))
        scenes.add_light("POINT", "Lamp", (0.0, 0.0, 2.0), 200.0)
        top_down_camera(4.0)
        image = render_linear(scene, tmp_path / f"cycle{cycle}.exr", "LUMINA")
        assert image.shape == (48, 64, 4)
        assert_finite(image)
        assert not stats()["cancelled"]
        assert stats()["rays"]["camera"] == 64 * 48
        # The centre, under the lamp, is lit well above the ambient 0.8 * 0.1.
        assert image[24, 32, 0] > 0.5


# --- what the image shows ----------------------------------------------------------------

def test_lit_plane_falloff_and_shadow(tmp_path):
    """Point light of power P at height h above a diffuse ground of albedo a: the radiance
    straight below is a / pi * P / (4 pi h^2) (Cycles' units), it falls off as cos / d^2,
    and a floating occluder casts a black shadow (black world: no ambient)."""
    width = height = 100
    scale, power, h, albedo = 10.0, 400.0, 2.0, 0.8
    scene = fresh_scene("LUMINA", width, height)
    plane("Ground", 20.0, diffuse_bsdf_material("Ground", (albedo,) * 3))
    # An occluder at half the lamp's height over (2, 0): its shadow is centred on (4, 0).
    plane("Occluder", 0.8, diffuse_bsdf_material("Occluder", (0.5, 0.5, 0.5)),
          location=(2.0, 0.0, 1.0))
    scenes.add_light("POINT", "Lamp", (0.0, 0.0, h), power)
    top_down_camera(scale)
    image = render_linear(scene, tmp_path / "lit.exr", "LUMINA")
    assert image.shape == (height, width, 4)
    assert_finite(image)
    red = image[..., 0]

    def expected(x, y):
        d2 = x * x + y * y + h * h
        return albedo / math.pi * power / (4.0 * math.pi) * (h / math.sqrt(d2)) / d2

    under = red[ground_pixel(0.05, 0.05, width, height, scale)]
    far = red[ground_pixel(-4.55, 4.55, width, height, scale)]
    lit_side = red[ground_pixel(0.05, 4.05, width, height, scale)]  # as far as the shadow
    shadow = red[ground_pixel(4.05, 0.05, width, height, scale)]
    assert under > 10.0 * far > 0.0
    assert under == pytest.approx(expected(0.05, 0.05), rel=0.01)
    assert far == pytest.approx(expected(-4.55, 4.55), rel=0.01)
    assert lit_side == pytest.approx(expected(0.05, 4.05), rel=0.01)
    assert shadow < 1e-6 < lit_side


def test_background_is_world_colour_through_standard_view(tmp_path):
    world = (0.2, 0.3, 0.4)
    scene = fresh_scene("LUMINA", 64, 48, world=world)
    scenes.add_camera((0.0, -5.0, 0.0), (0.0, 0.0, 0.0))
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_depth = "8"
    image = render_to(scene, tmp_path / "world.png")
    assert image.shape == (48, 64, 4)
    error = np.abs(image[..., :3] - srgb_encode(world)).max()
    assert error <= 1.0 / 255.0, f"background off the world colour by {error * 255:.2f}/255"


def test_blender_output_settings_png_and_jpeg(tmp_path):
    scene = fresh_scene("LUMINA", 96, 64, world=(0.3, 0.3, 0.3))
    bpy.ops.mesh.primitive_uv_sphere_add(radius=1.0)
    scenes.add_light("SUN", "Sun", (0.0, 0.0, 5.0), 3.0)
    scenes.add_camera((0.0, -6.0, 0.0), (0.0, 0.0, 0.0))
    scene.render.film_transparent = True

    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_mode = "RGBA"
    png = render_to(scene, tmp_path / "out.png")
    assert (tmp_path / "out.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert png.shape == (64, 96, 4)
    # film_transparent: the background is transparent, the sphere opaque.
    assert png[0, 0, 3] == 0.0 and png[32, 48, 3] == 1.0

    scene.render.image_settings.file_format = "JPEG"
    scene.render.image_settings.quality = 90
    jpeg = render_to(scene, tmp_path / "out.jpg")
    assert (tmp_path / "out.jpg").read_bytes()[:3] == b"\xff\xd8\xff"
    assert jpeg.shape == (64, 96, 4)
    assert np.abs(jpeg[..., :3] - png[..., :3] * png[..., 3:]).mean() < 0.02


def test_resolution_percentage_halves_the_image(tmp_path):
    scene = fresh_scene("LUMINA", 160, 120, world=(0.2, 0.2, 0.2))
    bpy.ops.mesh.primitive_cube_add()
    scenes.add_camera((4.0, -5.0, 3.0), (0.0, 0.0, 0.0))
    scene.render.resolution_percentage = 50
    scene.render.image_settings.file_format = "PNG"
    image = render_to(scene, tmp_path / "half.png")
    assert image.shape == (60, 80, 4)
    assert stats()["rays"]["camera"] == 80 * 60


def test_render_border_with_and_without_crop(tmp_path):
    """A border render traces only the region: cropped it is the region's size; uncropped
    it sits in a full-size frame with nothing outside. Either way it equals the same region
    of a full render."""
    scene = scenes.build_showcase(160, 90)
    linear_colour_management(scene)
    # One ray per pixel: adaptive refinement looks at neighbours, which a border cuts off.
    scene.lumina.antialiasing = "NONE"
    full = render_linear(scene, tmp_path / "full.exr", "LUMINA")
    render = scene.render
    render.use_border = True
    render.border_min_x, render.border_max_x = 0.25, 0.75
    render.border_min_y, render.border_max_y = 0.2, 0.6
    rows, cols = slice(90 - 54, 90 - 18), slice(40, 120)  # top-to-bottom rows of the border

    render.use_crop_to_border = True
    cropped = render_linear(scene, tmp_path / "crop.exr", "LUMINA")
    assert cropped.shape == (36, 80, 4)
    assert stats()["rays"]["camera"] == 36 * 80
    # Equal up to float32 rounding (a pixel's radiance may differ in the last bit with the
    # band layout: numpy's vectorised arithmetic is not bit-stable across array lengths).
    np.testing.assert_allclose(cropped, full[rows, cols], rtol=1e-5, atol=1e-7)

    render.use_crop_to_border = False
    framed = render_linear(scene, tmp_path / "frame.exr", "LUMINA")
    assert framed.shape == (90, 160, 4)
    inside = np.zeros((90, 160), bool)
    inside[rows, cols] = True
    np.testing.assert_allclose(framed[inside], full[inside], rtol=1e-5, atol=1e-7)
    assert framed[~inside].max() == 0.0


# --- cancelling --------------------------------------------------------------------------

def test_cancel_mid_render_then_render_again(lumina, tmp_path, monkeypatch):
    """Esc during a 1920x1080 render of a dense scene: the stop request (test_break, here
    simulated: RenderEngine.test_break is an RNA function and cannot be patched) is honoured
    after the first band, the render returns at once with the finished bands written, and
    the next render is complete."""
    bands = lumina.engine.tracer.bands
    original_run = bands.BandRenderer.run
    seen = {}

    def run_with_escape(self, on_band=None, should_stop=None):
        seen["renderer"] = self
        seen["engine_should_stop"] = should_stop
        return original_run(self, on_band=on_band,
                            should_stop=lambda: self.finished_bands >= 1)

    monkeypatch.setattr(bands.BandRenderer, "run", run_with_escape)
    scene = scenes.build_showcase(1920, 1080)
    suzanne = bpy.data.objects["Suzanne"]
    suzanne.modifiers["Subdivision"].render_levels = 4  # ~250k triangles
    linear_colour_management(scene)  # no dither: pixels never written stay exactly 0
    scene.lumina.antialiasing = "NONE"  # the ray counts below are one per pixel
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_mode = "RGB"
    image = render_to(scene, tmp_path / "cancelled.png")
    cancelled_stats = dict(stats())

    renderer = seen["renderer"]
    assert seen["engine_should_stop"] is not None  # the engine hands test_break over
    assert cancelled_stats["cancelled"] is True
    assert len(renderer.bands) >= 32
    # Only the bands in flight when Esc came finished (one per thread, plus the first).
    threads = bands.thread_count(renderer.scene.settings.threads)
    assert 1 <= renderer.finished_bands <= threads + 1
    band_rows = renderer.bands[0].size[1]
    assert cancelled_stats["rays"]["camera"] == renderer.finished_bands * band_rows * 1920
    # The finished bands are kept: their rows are rendered, the rest never was (which bands
    # finish first depends on the workers: each holds two, so not always the bottom ones).
    assert image.shape == (1080, 1920, 4)
    rendered_rows = np.flatnonzero(image[..., :3].max(axis=(1, 2)) > 0.0)
    assert len(renderer.done) == renderer.finished_bands
    finished_rows = sorted(row for band in renderer.done  # film rows count from the bottom
                           for row in range(1080 - band.y1, 1080 - band.y0))
    assert rendered_rows.tolist() == finished_rows

    monkeypatch.setattr(bands.BandRenderer, "run", original_run)
    scene.render.resolution_percentage = 25
    image = render_to(scene, tmp_path / "complete.png")
    assert stats()["cancelled"] is False
    assert stats()["rays"]["camera"] == 480 * 270
    # Returned at once: tracing stopped after about as many rays as this whole 480x270
    # render traces (the full frame has 16 times more), in comparable time.
    assert cancelled_stats["render_seconds"] < 2.0 * stats()["render_seconds"] + 0.5
    assert image.shape == (270, 480, 4)
    # Every pixel was written: the world colour is not black, so nothing is.
    assert image[..., :3].max(axis=2).min() > 0.0


# --- errors and warnings -----------------------------------------------------------------

def test_scene_without_camera_reports_a_clear_error(tmp_path):
    scene = fresh_scene("LUMINA", 64, 48)
    plane("Ground", 4.0)
    scene.render.image_settings.file_format = "PNG"
    scene.render.filepath = str(tmp_path / "nocamera.png")
    # Blender refuses before the engine runs, with an error the operator raises.
    with pytest.raises(RuntimeError, match="no camera"):
        bpy.ops.render.render(write_still=True)
    assert not (tmp_path / "nocamera.png").exists()
    # Lumina's own export says the same, for callers that reach it without the operator.
    export = ensure_lumina().engine.export
    with pytest.raises(ValueError, match="no active camera"):
        export.export_scene(bpy.context.evaluated_depsgraph_get())
    # Blender is still fine: add a camera and render.
    scenes.add_camera((0.0, -4.0, 3.0), (0.0, 0.0, 0.0))
    image = render_to(scene, tmp_path / "camera.png")
    assert image.shape == (48, 64, 4)


def test_hostile_geometry_gives_no_nan(tmp_path, export_reports):
    """Degenerate and non-finite triangles, a zero-scale object and a huge triangle: all
    pixels finite, the bad triangles reported, the good geometry still rendered."""
    scene = fresh_scene("LUMINA", 80, 60, world=(0.1, 0.1, 0.1))
    material = diffuse_bsdf_material("Grey", (0.8, 0.8, 0.8))
    plane("Ground", 10.0, material)
    nan = float("nan")
    scenes.mesh_object("Bad", [(0, 0, 1), (1, 0, 1), (2, 0, 1), (0, 1, 1), (nan, 0, 1),
                               (0, 2, 1), (0, 0, 0.5), (0, 0, 0.5), (1, 1, 0.5)],
                       [(0, 1, 2), (3, 4, 5), (6, 7, 8)], material)
    flat = scenes.mesh_object("Flat", [(0, 0, 0), (1, 0, 0), (0, 1, 0)], [(0, 1, 2)], material,
                              location=(-1.0, -1.0, 0.5))
    flat.scale = (0.0, 0.0, 0.0)
    scenes.mesh_object("Huge", [(-1e6, -1e6, -50), (1e6, -1e6, -50), (0, 1e6, -50)],
                       [(0, 1, 2)], material)
    scenes.add_light("POINT", "Lamp", (0.5, 0.5, 3.0), 300.0)
    scenes.add_light("SUN", "Sun", (0.0, 0.0, 5.0), 1.0)
    scenes.add_camera((3.0, -5.0, 4.0), (0.0, 0.0, 0.0))
    image = render_linear(scene, tmp_path / "hostile.exr", "LUMINA")
    assert_finite(image)
    assert image[..., :3].min() >= 0.0
    assert image[30, 40, :3].max() > 0.1
    warnings = export_reports[0].warnings
    assert any("degenerate triangles" in w for w in warnings), warnings
