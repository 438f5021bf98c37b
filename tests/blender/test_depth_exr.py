"""The tests' OpenEXR reader (tests/support/exr.py) against Blender's own reader."""

import bpy
import numpy as np
import pytest

from tests.support import scenes
from tests.support.cycles import fresh_scene, plane, render_to, set_exr_output
from tests.support.exr import read_exr, set_multilayer_exr


@pytest.mark.parametrize("codec", ["NONE", "ZIPS", "ZIP"])
def test_reader_matches_blender_on_single_and_multilayer_files(tmp_path, codec):
    scene = fresh_scene("LUMINA", 48, 37, world=(0.2, 0.3, 0.4))  # odd height: a short chunk
    plane("Ground", 6.0)
    bpy.ops.mesh.primitive_uv_sphere_add(radius=0.8, location=(0.0, 0.0, 0.8))
    scenes.add_light("SUN", "Sun", (0.0, 0.0, 5.0), 2.0)
    scenes.add_camera((0.0, -5.0, 2.5), (0.0, 0.0, 0.5))
    set_exr_output(scene)
    scene.render.image_settings.exr_codec = codec
    single = render_to(scene, tmp_path / "single.exr")  # bpy's reader, top to bottom
    ours = read_exr(tmp_path / "single.exr")
    assert sorted(ours) == ["A", "B", "G", "R"]
    np.testing.assert_array_equal(np.stack([ours[c] for c in "RGBA"], axis=-1), single)

    set_multilayer_exr(scene, codec)
    scene.render.filepath = str(tmp_path / "multi.exr")
    bpy.ops.render.render(write_still=True)
    layers = read_exr(tmp_path / "multi.exr")
    combined = np.stack([layers[f"ViewLayer.Combined.{c}"] for c in "RGBA"], axis=-1)
    np.testing.assert_array_equal(combined, single)
