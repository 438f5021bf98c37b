"""Blender's render region (border), with and without crop, lands where Cycles puts it."""


import bpy
import numpy as np

from tests.support import scenes
from tests.support.blender import read_image, register_addon


def render_with_border(tmp_path, crop):
    register_addon()
    scene = scenes.build_showcase(160, 90)
    scene.render.use_border = True
    scene.render.use_crop_to_border = crop
    scene.render.border_min_x, scene.render.border_max_x = 0.25, 0.75
    scene.render.border_min_y, scene.render.border_max_y = 0.1, 0.6
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_mode = "RGBA"
    scene.render.dither_intensity = 0.0  # dither noise differs between two renders
    scene.render.filepath = str(tmp_path / f"border_{crop}.png")
    bpy.ops.render.render(write_still=True)
    return read_image(scene.render.filepath)


def test_border_without_crop_fills_only_the_region(tmp_path):
    image = render_with_border(tmp_path, crop=False)
    assert image.shape[:2] == (90, 160)
    alpha = image[::-1, :, 3] > 0  # rows bottom to top, as the region is given
    expected = np.zeros_like(alpha)
    expected[9:54, 40:120] = True  # y 0.1..0.6 of 90 rows, x 0.25..0.75 of 160 columns
    assert (alpha == expected).all()


def test_border_with_crop_is_the_region_alone(tmp_path):
    image = render_with_border(tmp_path, crop=True)
    assert image.shape[:2] == (45, 80)
    assert (image[..., 3] > 0).all()
    full = render_with_border(tmp_path, crop=False)[::-1][9:54, 40:120]
    np.testing.assert_allclose(image[::-1], full, atol=1.5 / 255)
