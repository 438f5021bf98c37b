"""Colour spaces in real Blender: what image.pixels holds for float files (already scene
linear: Blender converts them at load, so Lumina must not convert again), and that byte
images reach the Texture and the world's environment converted by Blender's config."""

import bpy
import numpy as np

from tests.support import scenes
from tests.support import shader_graphs as graphs
from tests.support.cycles import ensure_lumina, fresh_scene

STORED = np.array([0.5, 0.2, 0.1, 1.0, 0.1, 0.3, 0.9, 1.0], np.float32)


def config():
    addon = ensure_lumina()
    return addon.engine.export.images.colour_config(), addon


def test_float_files_hold_scene_linear_values(tmp_path):
    """A float EXR read in ACEScg: image.pixels are its values taken to Rec.709 by Blender
    (ACEScg -> Rec.709 of the stored floats), and Lumina's Texture keeps them as they are."""
    fresh_scene()
    written = bpy.data.images.new("written", 2, 1, float_buffer=True)
    written.pixels.foreach_set(STORED)
    written.filepath_raw = str(tmp_path / "acescg.exr")
    written.file_format = "OPEN_EXR"
    written.save()
    image = bpy.data.images.load(str(tmp_path / "acescg.exr"))
    image.colorspace_settings.name = "Linear Rec.709"
    image.reload()
    stored = np.array(image.pixels[:], np.float32).reshape(-1, 4)[:, :3]
    image.colorspace_settings.name = "ACEScg"
    image.reload()
    held = np.array(image.pixels[:], np.float32).reshape(-1, 4)[:, :3]
    ocio, addon = config()
    np.testing.assert_allclose(held, ocio.to_scene_linear("ACEScg")(stored), rtol=1e-4,
                               atol=1e-5)
    report = addon.engine.export.ExportReport()
    texture = addon.engine.export.images.TextureCache().texture(image, None, report, "test")
    np.testing.assert_array_equal(texture.texels[..., :3].reshape(-1, 3), held)
    assert report.warnings == []


def test_byte_textures_and_environments_are_converted():
    scene = fresh_scene("LUMINA", 16, 12)
    rgba = graphs.smooth_rgba(8, 4)
    image = graphs.packed_image("rec2020", rgba, "Linear Rec.2020")
    ocio, addon = config()
    report = addon.engine.export.ExportReport()
    texture = addon.engine.export.images.TextureCache().texture(image, None, report, "test")
    codes = np.array(image.pixels[:], np.float32).reshape(rgba.shape)[..., :3]  # code / 255
    assert texture.texels.dtype == np.float32 and report.warnings == []
    np.testing.assert_allclose(texture.texels[..., :3].reshape(-1, 3),
                               ocio.to_scene_linear("Linear Rec.2020")(codes.reshape(-1, 3)),
                               rtol=3e-3, atol=3e-3)  # half floats cut toward zero
    np.testing.assert_array_equal(texture.texels[..., 3], 1.0)
    world_image = graphs.packed_image("world", rgba, "ACEScg")
    scenes.add_camera((0.0, -4.0, 0.0), (0.0, 0.0, 0.0))
    scenes.set_environment_world(scene, world_image)
    data = addon.engine.export.export_scene(bpy.context.evaluated_depsgraph_get(), report)
    assert not data.environment.srgb
    assert not [w for w in report.warnings if "colour space" in w], report.warnings
    np.testing.assert_allclose(data.environment.image.reshape(-1, 3),
                               ocio.to_scene_linear("ACEScg")(codes.reshape(-1, 3)), rtol=3e-3,
                               atol=3e-3)


def test_an_unconverted_space_is_reported_on_every_render():
    """A cached Texture's warning is said again by the next export that uses it."""
    fresh_scene()
    # Khronos PBR Neutral sRGB is only the inverse of a 3D LUT away from scene linear in
    # Blender 4.2's config and 5.0's alike (4.2's AgX Base sRGB has an analytic way back).
    image = graphs.packed_image("neutral", graphs.smooth_rgba(4, 4), "Khronos PBR Neutral sRGB")
    _, addon = config()
    cache = addon.engine.export.images.TextureCache()
    for _ in range(2):
        report = addon.engine.export.ExportReport()
        cache.texture(image, None, report, "Material 'M'")
        assert len(report.warnings) == 1, report.warnings
        assert "'Khronos PBR Neutral sRGB'" in report.warnings[0]
        assert "3D LUT pbrNeutral.cube" in report.warnings[0]
    assert cache.reads == 1
