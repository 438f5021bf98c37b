"""Environment worlds against Cycles: the background and a perfect mirror reflecting an image
made in code (two Mapping rotations, both projections), a diffuse ball lit by the
environment alone (SH9 against Cycles' exact world lighting), a Mix of the texture with a
colour, and the world's camera ray visibility. docs/world.md quotes the numbers."""

import bpy
import numpy as np
import pytest

from engine.tracer.environment import cosine_irradiance, sphere_grid
from tests.support import scenes
from tests.support.cycles import (
    comparison_mask,
    ensure_lumina,
    erode,
    fresh_scene,
    record_parity,
    relative_difference,
    render_linear,
    set_cycles,
)
from tests.support.scenes_pure import smooth_environment_texels


def environment_scene(engine, projection="EQUIRECTANGULAR", rotation=None, size=(96, 64)):
    scene = fresh_scene(engine, *size)
    set_cycles(scene, samples=1)
    shape = (128, 256) if projection == "EQUIRECTANGULAR" else (128, 128)
    image = scenes.float_image("Environment", smooth_environment_texels(shape[1], shape[0]))
    texture = scenes.set_environment_world(scene, image, projection=projection,
                                           rotation=rotation)
    scenes.add_camera((0.0, 0.0, 0.0), (1.0, 0.3, 0.2), lens=12.0)
    return scene, texture


def mirror_ball(location=(3.0, 1.0, 0.6), radius=0.8):
    return scenes.smooth_sphere("Mirror", location, radius,
                                scenes.metal_material("Mirror", (1.0, 1.0, 1.0)), 64, 32)


def both_engines(tmp_path, build, name):
    images = {}
    for engine in ("LUMINA", "CYCLES"):
        scene = build(engine)
        images[engine] = render_linear(scene, tmp_path / f"{name}_{engine}.exr", engine)
    return images["LUMINA"], images["CYCLES"]


@pytest.mark.parametrize("projection, rotation", [
    ("EQUIRECTANGULAR", None), ("EQUIRECTANGULAR", (0.3, -0.5, 1.1)),
    ("MIRROR_BALL", (0.0, 0.0, 0.4)), ("MIRROR_BALL", (0.2, 0.1, 0.7))])
def test_background_and_mirror_reflection_match_cycles(tmp_path, projection, rotation):
    def build(engine):
        scene, _ = environment_scene(engine, projection, rotation)
        mirror_ball()
        return scene

    lumina, cycles = both_engines(tmp_path, build, "env")
    mask = comparison_mask(lumina, cycles, erosion=1)
    value, bias = relative_difference(lumina, cycles, mask)
    record_parity(f"environment {projection.lower()} {rotation}", "mean relative", value, 0.01)
    assert mask.mean() > 0.5
    assert value < 0.01 and abs(bias) < 0.01


@pytest.mark.parametrize("vector_type", ["TEXTURE", "POINT"])
def test_a_mapping_with_location_and_scale_matches_cycles(tmp_path, vector_type):
    """Location and Scale act on the direction before Cycles normalises it."""
    def build(engine):
        scene, texture = environment_scene(engine, rotation=(0.4, 0.2, -0.6))
        mapping = texture.inputs["Vector"].links[0].from_node
        mapping.vector_type = vector_type
        mapping.inputs["Location"].default_value = (0.3, -0.2, 0.25)
        mapping.inputs["Scale"].default_value = (1.0, 2.0, 0.7)
        mirror_ball()
        return scene

    lumina, cycles = both_engines(tmp_path, build, "mapping")
    value, bias = relative_difference(lumina, cycles, comparison_mask(lumina, cycles))
    record_parity(f"environment mapping {vector_type.lower()}", "mean relative", value, 0.01)
    assert value < 0.01 and abs(bias) < 0.01


def test_a_mix_with_a_colour_and_strength_match_cycles(tmp_path):
    def build(engine):
        scene, texture = environment_scene(engine)
        nodes, links = scene.world.node_tree.nodes, scene.world.node_tree.links
        mix = nodes.new("ShaderNodeMix")
        mix.data_type, mix.blend_type = "RGBA", "ADD"
        mix.inputs["Factor"].default_value = 0.6
        a, b = (socket for socket in mix.inputs if socket.type == "RGBA")
        links.new(texture.outputs["Color"], a)
        b.default_value = (0.2, 0.05, 0.4, 1.0)
        background = nodes["Background"]
        result = next(socket for socket in mix.outputs if socket.type == "RGBA")
        links.new(result, background.inputs["Color"])
        background.inputs["Strength"].default_value = 1.7
        return scene

    lumina, cycles = both_engines(tmp_path, build, "mix")
    value, bias = relative_difference(lumina, cycles, comparison_mask(lumina, cycles))
    record_parity("environment add + strength", "mean relative", value, 0.01)
    assert value < 0.01 and abs(bias) < 0.01


def test_camera_visibility_off_hides_the_background_as_cycles_does(tmp_path):
    def build(engine):
        scene, _ = environment_scene(engine)
        mirror_ball()
        scene.world.cycles_visibility.camera = False
        return scene

    lumina, cycles = both_engines(tmp_path, build, "hidden")
    sky = cycles[..., :3].max(axis=-1) == 0.0
    assert sky.mean() > 0.5
    np.testing.assert_array_equal(lumina[sky][:, :3], 0.0)
    np.testing.assert_array_equal(lumina[..., 3], cycles[..., 3])
    ball = erode(~sky, 1)  # the mirror still reflects the world
    value, _ = relative_difference(lumina, cycles, ball)
    assert ball.sum() > 100 and value < 0.01


def test_a_diffuse_ball_lit_by_the_environment_alone(tmp_path):
    """Cycles at 0 bounces lights the ball with the exact irradiance (the ball is convex: no
    occlusion); Lumina with the SH9 approximation. The allowed difference is SH9's own error
    at the ball's normals, measured here against the exact cosine convolution, + 1 %."""
    def build(engine):
        scene = fresh_scene(engine, 64, 64)
        set_cycles(scene, samples=256)
        image = scenes.float_image("Environment", smooth_environment_texels(256, 128))
        scenes.set_environment_world(scene, image, rotation=(0.2, 0.0, 0.8))
        scene.view_layers[0].use_pass_normal = True
        scenes.smooth_sphere("Ball", (0.0, 0.0, 0.0), 1.0,
                             scenes.shader_material("White", "ShaderNodeBsdfDiffuse",
                                                    Color=(0.8, 0.8, 0.8, 1.0)), 96, 48)
        scenes.add_camera((0.0, -4.0, 0.0), (0.0, 0.0, 0.0), lens=50.0)
        return scene

    lumina, cycles = both_engines(tmp_path, build, "ball")
    normals = ball_normals(*lumina.shape[:2])
    ball = comparison_mask(lumina, cycles, erosion=3, contrast=1.0)
    ball &= np.abs(normals).sum(axis=-1) > 0  # the ball, not the background
    value, bias = relative_difference(lumina, cycles, ball)
    sh9_error = sh9_error_at(normals[ball].T)
    record_parity("environment diffuse ball", "mean relative", value, sh9_error + 0.01)
    print(f"\nSH9 | ball | SH9 error at its normals {sh9_error:.4f} | Lumina vs Cycles "
          f"{value:.4f} (bias {bias:+.4f})")
    assert ball.sum() > 1000
    assert value < sh9_error + 0.01 and abs(bias) < sh9_error + 0.01


def ball_normals(height, width):
    """Lumina's Normal pass of the scene the test built (rows top to bottom, as the images),
    traced as Lumina exports it; zero where no surface is hit."""
    addon = ensure_lumina()
    data = addon.engine.export.export_scene(bpy.context.evaluated_depsgraph_get())
    film = addon.engine.tracer.bands.render_scene(data).film
    return film.normal_pass().reshape(height, width, 3)[::-1].astype(np.float64)


def sh9_error_at(normals):
    """SH9 against the exact cosine convolution of the current world's environment at
    (3, N) normals."""
    addon = ensure_lumina()
    environment = addon.engine.export.export_scene(bpy.context.evaluated_depsgraph_get()
                                                   ).environment
    grid, weights = sphere_grid(256, 512)
    exact = cosine_irradiance(environment.radiance(grid), grid, weights, normals)
    return float(np.abs(environment.irradiance(normals) - exact).sum() / exact.sum())
