"""Blender's output settings through real Blender (issue 8): the resolution percentage and the
render region (border, with and without crop) land where Cycles puts them, in Blender's
integer pixel arithmetic; film transparency gives alpha exactly 0 where camera rays miss,
1 on geometry, fractions at anti-aliased edges, with premultiplied colour, as Blender's
render result is (Blender un-premultiplies when it writes a straight-alpha PNG)."""

import bpy
import numpy as np
import pytest

from tests.support.cycles import (
    dilate,
    erode,
    fresh_scene,
    local_contrast,
    plane,
    render_to,
    scenes,
    set_cycles,
    srgb_encode,
)
from tests.support.exr import render_layers, set_png_output

LAYER = "ViewLayer"
# 29 % of 400 x 200 is 116 x 58 in Blender's integer arithmetic, but 115 x 57 as
# int(400 * 0.29) (= int(115.99...)); the border's y edges 0.1319 and 0.6313 of 58 rows are
# 7.65 and 36.6: Blender truncates them to 7 and 36 (rounding gives 8 and 37).
WIDTH, HEIGHT, PERCENTAGE = 400, 200, 29
BORDER = (0.2537, 0.7781, 0.1319, 0.6313)  # min x, max x, min y, max y


def depth_scene(engine):
    """A ground seen obliquely (its depth changes along every column and row), a UV sphere,
    sky in the top rows, a transparent film, the Z pass."""
    scene = fresh_scene(engine, WIDTH, HEIGHT, world=(0.1, 0.1, 0.1))
    scene.render.resolution_percentage = PERCENTAGE
    scene.render.film_transparent = True
    plane("Ground", 14.0, scenes.diffuse_material("Ground", (0.6, 0.6, 0.6)))
    bpy.ops.mesh.primitive_uv_sphere_add(radius=1.0, location=(0.5, 1.0, 1.0))
    scenes.add_light("POINT", "Lamp", (2.0, -3.0, 4.0), 600.0)
    scenes.add_camera((1.0, -8.0, 2.5), (0.0, 1.0, 0.8), lens=30.0)
    scene.view_layers[0].use_pass_z = True
    set_cycles(scene, samples=1)
    return scene


def set_border(scene, crop):
    render = scene.render
    render.use_border, render.use_crop_to_border = True, crop
    render.border_min_x, render.border_max_x, render.border_min_y, render.border_max_y = BORDER


def blender_region(width, height):
    """Blender's disprect (render_init_from_main): float32 border x size, truncated."""
    x0, x1, y0, y1 = (int(np.float32(f) * np.float32(s)) for f, s in
                      zip(BORDER, (width, width, height, height)))
    return x0, y0, x1, y1


def depth_and_alpha(scene, path):
    layers = render_layers(scene, path)
    return layers[f"{LAYER}.Depth.Z"], layers[f"{LAYER}.Combined.A"], layers


def assert_depth_matches_cycles(lumina_depth, cycles_depth, what):
    """Away from silhouettes (2 px from a miss, a pixel from a depth step) within 1e-4."""
    covered = erode((lumina_depth < 1e9) & (cycles_depth < 1e9), 2)
    covered &= ~dilate((local_contrast(lumina_depth) > 0.1)
                       | (local_contrast(cycles_depth) > 0.1), 1)
    assert covered.sum() > 200, what
    relative = np.abs(lumina_depth[covered] / cycles_depth[covered] - 1.0)
    print(f"OUTPUT | {what} | {int(covered.sum())} px | depth max relative "
          f"{relative.max():.2e}")
    assert relative.max() <= 1e-4, what


@pytest.mark.cycles
def test_resolution_percentage_in_blenders_integer_arithmetic(tmp_path):
    passes = {}
    for engine in ("LUMINA", "CYCLES"):
        scene = depth_scene(engine)
        passes[engine] = depth_and_alpha(scene, tmp_path / f"{engine}.exr")
    (lumina_depth, lumina_alpha, _), (cycles_depth, cycles_alpha, _) = (passes["LUMINA"],
                                                                       passes["CYCLES"])
    assert lumina_depth.shape == cycles_depth.shape == (58, 116)
    # One column or row too few in the projection would stretch the image by 1/58.
    assert_depth_matches_cycles(lumina_depth, cycles_depth, "29 % of 400 x 200")
    assert ((lumina_alpha > 0) == (cycles_alpha > 0)).mean() > 0.995


@pytest.mark.cycles
@pytest.mark.parametrize("crop", [False, True])
def test_region_with_percentage_lands_where_cycles_puts_it(tmp_path, crop):
    full = depth_and_alpha(depth_scene("LUMINA"), tmp_path / "full.exr")[2]
    passes = {}
    for engine in ("LUMINA", "CYCLES"):
        scene = depth_scene(engine)
        set_border(scene, crop)
        passes[engine] = depth_and_alpha(scene, tmp_path / f"{engine}.exr")
    lumina_depth, lumina_alpha, region_layers = passes["LUMINA"]
    cycles_depth, cycles_alpha, _ = passes["CYCLES"]
    x0, y0, x1, y1 = blender_region(116, 58)
    assert (x0, y0, x1, y1) == (29, 7, 90, 36)
    expected_shape = (y1 - y0, x1 - x0) if crop else (58, 116)
    assert lumina_depth.shape == cycles_depth.shape == expected_shape
    assert_depth_matches_cycles(lumina_depth, cycles_depth, f"region, crop={crop}")
    # Rendered exactly the region's pixels: outside it (without crop) transparent black.
    inside = np.zeros((58, 116), bool)
    inside[58 - y1:58 - y0, x0:x1] = True  # EXR rows run top to bottom
    if not crop:
        assert (lumina_alpha[~inside] == 0).all() and (cycles_alpha[~inside] == 0).all()
    assert ((lumina_alpha > 0) == (cycles_alpha > 0)).mean() > 0.995
    # Every region pixel is the full frame's pixel, bit for bit, and the same in each pass.
    for key, image in region_layers.items():
        window = full[key][inside].reshape(y1 - y0, x1 - x0)
        np.testing.assert_array_equal(image[inside] if not crop else image,
                                      window.reshape(-1) if not crop else window, err_msg=key)


# --- film transparency -------------------------------------------------------------------

EMISSION = np.array([0.6, 0.3, 0.1], np.float32)


def emission_card_scene(antialiasing="UNIFORM", samples=4):
    """A square card of constant emission against a coloured world, a transparent film: a
    sample is the emission colour on the card and 0 off it, so a pixel's premultiplied
    colour is alpha x emission exactly."""
    scene = fresh_scene("LUMINA", 48, 36, world=(0.2, 0.4, 0.8))
    scene.render.film_transparent = True
    material = scenes.shader_material("Card", "ShaderNodeEmission", Color=(*EMISSION, 1.0),
                                      Strength=1.0)
    card = plane("Card", 2.0, material)
    card.rotation_euler = (0.0, 0.0, 0.4)  # slanted edges: many fractional coverages
    scenes.add_camera((0.0, 0.0, 5.0), (0.0, 0.0, 0.0), lens=50.0)
    scene.lumina.antialiasing, scene.lumina.samples = antialiasing, samples
    return scene


def test_film_transparent_alpha_is_coverage_and_colour_premultiplied(tmp_path):
    scene = emission_card_scene("UNIFORM", 4)
    layers = render_layers(scene, tmp_path / "card.exr")
    rgb = np.stack([layers[f"{LAYER}.Combined.{c}"] for c in "RGB"], axis=-1)
    alpha = layers[f"{LAYER}.Combined.A"]
    empty, full = alpha == 0.0, alpha == 1.0
    partial = ~empty & ~full
    assert empty.sum() > 300 and full.sum() > 100 and partial.sum() > 40
    # Alpha is the fraction of the 16 samples that hit: multiples of 1/16, nothing else.
    np.testing.assert_array_equal(alpha * 16, np.rint(alpha * 16))
    # Premultiplied: colour = alpha x emission, no world colour leaking in at the edges
    # (the world would add 0.2, 0.4, 0.8 x (1 - alpha)), and exactly 0 where nothing is hit.
    np.testing.assert_allclose(rgb, alpha[..., None] * EMISSION, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(rgb[empty], 0.0)


def test_straight_alpha_png_holds_the_unpremultiplied_colour(tmp_path):
    """Blender takes Lumina's result as premultiplied: writing an RGBA PNG (straight
    alpha) divides by alpha, so an edge pixel shows the card's own colour. Were Lumina's
    colours straight already, the PNG's edges would be darker by the factor alpha."""
    scene = emission_card_scene("UNIFORM", 4)
    set_png_output(scene, "RGBA")
    png = render_to(scene, tmp_path / "card.png")
    alpha = png[..., 3]
    edge = (alpha >= 0.25) & (alpha < 0.99)
    assert edge.sum() > 20
    expected = srgb_encode(EMISSION)  # the Standard view transform on an sRGB display
    error = np.abs(png[..., :3][edge] - expected).max()
    print(f"OUTPUT | straight-alpha PNG edge pixels | max error {error * 255:.2f} / 255")
    assert error <= 2.5 / 255


def test_opaque_film_fills_misses_with_the_world(tmp_path):
    scene = emission_card_scene("UNIFORM", 4)
    scene.render.film_transparent = False
    layers = render_layers(scene, tmp_path / "opaque.exr")
    rgb = np.stack([layers[f"{LAYER}.Combined.{c}"] for c in "RGB"], axis=-1)
    np.testing.assert_array_equal(layers[f"{LAYER}.Combined.A"], 1.0)
    transparent = render_layers(emission_card_scene("UNIFORM", 4), tmp_path / "t.exr")
    coverage = transparent[f"{LAYER}.Combined.A"][..., None]
    world = np.array([0.2, 0.4, 0.8], np.float32)
    # Each pixel: the card over the world, in proportion to the samples that hit the card.
    np.testing.assert_allclose(rgb, coverage * EMISSION + (1 - coverage) * world, atol=1e-6)
