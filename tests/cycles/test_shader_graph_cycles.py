"""Textured materials against Cycles (issue 14's targets): an sRGB and a Non-Color image on
Base Color, a Color Attribute, a tangent-space normal map and an emission texture, each
within 1 %, and the graph Blender's glTF importer builds within 3 % (metallic 0, specular
off). 0 bounces, 0.01 px filter (one ray through each pixel centre in both), the metric of
test_cycles_parity.py (mean relative difference away from edges).
"""

import bpy
import numpy as np
import pytest

from tests.support import shader_graphs as graphs
from tests.support.cycles import (
    assert_finite,
    assert_parity,
    comparison_mask,
    fresh_scene,
    render_linear,
    scenes,
    set_cycles,
)

TEXTURE_TARGET = 0.01
GLTF_TARGET = 0.03


def render_both(build, tmp_path, name, samples=4, transparent_bounces=0):
    images = {}
    for engine in ("LUMINA", "CYCLES"):
        scene = build(engine)
        set_cycles(scene, samples=samples)
        scene.cycles.transparent_max_bounces = transparent_bounces
        images[engine] = render_linear(scene, tmp_path / f"{name}_{engine}.exr", engine)
        assert_finite(images[engine])
    return images["LUMINA"], images["CYCLES"]


def check(name, lumina, cycles, target, min_pixels=4000):
    assert_parity(name, lumina, cycles, target, min_pixels)


def lit_plane(engine, make_material, size=4.0):
    """A UV-mapped plane of the material make_material() under a sun, seen at an angle."""
    scene = fresh_scene(engine, 160, 120)
    material = make_material()
    bpy.ops.mesh.primitive_plane_add(size=size)
    bpy.context.active_object.data.materials.append(material)
    scenes.add_light("SUN", "Sun", (0, 0, 5), 3.0, rotation=(0.3, 0.2, 0.0))
    scenes.add_camera((0.0, -4.0, 5.0), (0.0, 0.0, 0.0))
    return scene


def image_on(socket_name, colour_space, emission=False):
    def material():
        image = graphs.packed_image("Image", graphs.smooth_rgba(64, 48), colour_space)
        inputs = {"Base_Color": (0.0, 0.0, 0.0, 1.0), "Emission_Strength": 1.0} if emission \
            else {}
        material = graphs.principled_material("Textured", **inputs)
        tree = material.node_tree
        texture = graphs.node(tree, "ShaderNodeTexImage", image=image)
        graphs.link(tree, texture.outputs["Color"],
                    tree.nodes["Principled BSDF"].inputs[socket_name])
        return material
    return lambda engine: lit_plane(engine, material)


@pytest.mark.parametrize("case, build", [
    ("sRGB image on Base Color", image_on("Base Color", "sRGB")),
    ("Non-Color image on Base Color", image_on("Base Color", "Non-Color")),
    ("emission texture", image_on("Emission Color", "sRGB", emission=True)),
])
def test_image_textures_match_cycles(tmp_path, case, build):
    lumina, cycles = render_both(build, tmp_path, "image")
    check(case, lumina, cycles, TEXTURE_TARGET)


def test_color_attribute_matches_cycles(tmp_path):
    def material():
        material = graphs.principled_material("Painted")
        tree = material.node_tree
        attribute = graphs.node(tree, "ShaderNodeVertexColor", layer_name="Paint")
        graphs.link(tree, attribute.outputs["Color"],
                    tree.nodes["Principled BSDF"].inputs["Base Color"])
        return material

    def build(engine):
        scene = lit_plane(engine, material)
        mesh = bpy.context.scene.objects["Plane"].data
        bpy.context.view_layer.objects.active = bpy.context.scene.objects["Plane"]
        bpy.ops.object.mode_set(mode="EDIT")
        bpy.ops.mesh.subdivide(number_cuts=6)
        bpy.ops.object.mode_set(mode="OBJECT")
        paint = mesh.color_attributes.new("Paint", "BYTE_COLOR", "CORNER")
        rng = np.random.default_rng(3)
        colours = rng.uniform(0.1, 0.9, (len(paint.data), 4)).astype(np.float32)
        colours[:, 3] = 1.0
        paint.data.foreach_set("color", colours.ravel())
        return scene

    lumina, cycles = render_both(build, tmp_path, "attribute")
    check("Color Attribute on Base Color", lumina, cycles, TEXTURE_TARGET, min_pixels=2000)


def test_tangent_space_normal_map_matches_cycles(tmp_path):
    def build(engine):
        scene = fresh_scene(engine, 160, 120)
        image = graphs.packed_image("Normals", graphs.normal_map_rgba(128, 64), "Non-Color")
        material = graphs.principled_material("Bumpy", Base_Color=(0.7, 0.7, 0.7, 1.0))
        tree = material.node_tree
        texture = graphs.node(tree, "ShaderNodeTexImage", image=image)
        normal_map = graphs.node(tree, "ShaderNodeNormalMap")
        graphs.link(tree, texture.outputs["Color"], normal_map.inputs["Color"])
        graphs.link(tree, normal_map.outputs["Normal"],
                    tree.nodes["Principled BSDF"].inputs["Normal"])
        bpy.ops.mesh.primitive_uv_sphere_add(segments=64, ring_count=32, radius=1.0)
        bpy.ops.object.shade_smooth()
        bpy.context.active_object.data.materials.append(material)
        scenes.add_light("SUN", "Sun", (0, 0, 5), 3.0, rotation=(0.6, 0.3, 0.0))
        scenes.add_camera((0.0, -4.0, 1.0), (0.0, 0.0, 0.0), lens=50.0)
        return scene

    lumina, cycles = render_both(build, tmp_path, "normal_map")
    # Cycles 4.2 shades this normal map differently from Cycles 5.0: its image differs from
    # 5.0's by 3.3 % (sum |C42 - C50| / sum C50, growing towards the silhouette), while
    # Lumina's images on bpy 4.2.0 and 5.0.1 agree to 2e-8 and its tangents match Cycles
    # 4.2's at the hits (test_attributes_cycles). Lumina follows 5.0; on 4.2 the measured
    # 2.8 % is held below 4 % (docs/compatibility.md).
    target = TEXTURE_TARGET if bpy.app.version >= (5, 0, 0) else 0.04
    check("tangent-space normal map", lumina, cycles, target, min_pixels=3000)


@pytest.mark.parametrize("alpha_mode", ["OPAQUE", "MASK", "BLEND"])
def test_gltf_importer_graph_matches_cycles(tmp_path, alpha_mode):
    """The importer's graph, opaque and with its two alpha modes: the base image's alpha
    (a smooth gradient from 0.1 to 0.9 across the plane) clipped at 0.5 (MASK) or blended
    (BLEND) over a floor below. Cycles passes transparent surfaces only with transparent
    bounces (set_cycles sets none): 8, Cycles' default and Lumina's MAX_ALPHA_LAYERS; and
    it samples a partly transparent surface's closures stochastically, so BLEND compares
    at 256 samples."""
    def material():
        rgba = graphs.smooth_rgba(64, 64, seed=1)
        if alpha_mode != "OPAQUE":
            rgba[..., 3] = np.linspace(0.1, 0.9, 64, dtype=np.float32)[None, :]
        base = graphs.packed_image("base", rgba, "sRGB")
        mr = graphs.smooth_rgba(32, 32, seed=2)
        mr[..., 2] = 0.0  # metallic 0 (the comparable model), roughness varies in G
        emission = graphs.smooth_rgba(32, 32, seed=3) * np.float32(0.3)
        emission[..., 3] = 1.0
        return graphs.gltf_material(
            "glTF", base, graphs.packed_image("mr", mr, "Non-Color"),
            graphs.packed_image("normal", graphs.normal_map_rgba(64, 64), "Non-Color"),
            graphs.packed_image("emission", emission, "sRGB"),
            graphs.packed_image("occlusion", graphs.smooth_rgba(16, 16), "Non-Color"),
            alpha_mode=alpha_mode)

    def build(engine):
        scene = lit_plane(engine, material)
        if alpha_mode != "OPAQUE":  # what shows through: a grey floor below
            bpy.ops.mesh.primitive_plane_add(size=12.0, location=(0.0, 0.0, -0.5))
            floor = graphs.principled_material("Floor", Base_Color=(0.4, 0.4, 0.4, 1.0))
            bpy.context.active_object.data.materials.append(floor)
        return scene

    lumina, cycles = render_both(build, tmp_path, f"gltf_{alpha_mode}",
                                 samples=256 if alpha_mode == "BLEND" else 4,
                                 transparent_bounces=8)
    # The cut-out's edge across the plane leaves fewer pixels away from edges.
    check(f"glTF importer graph, alpha {alpha_mode}", lumina, cycles, GLTF_TARGET,
          min_pixels=4000 if alpha_mode == "OPAQUE" else 2000)


def test_bump_matches_cycles(tmp_path):
    """Bump of a smooth procedural height, h = sin(16 x) of the Generated coordinate's
    x: Cycles differentiates it over the ray footprint, Lumina over a fixed offset of 1e-3
    of the ray distance (surface.BUMP_OFFSET); both are the height's gradient."""
    def material():
        material = graphs.principled_material("Bumped", Base_Color=(0.7, 0.7, 0.7, 1.0))
        tree = material.node_tree
        coords = graphs.node(tree, "ShaderNodeTexCoord")
        split = graphs.node(tree, "ShaderNodeSeparateXYZ")
        graphs.link(tree, coords.outputs["Generated"], split.inputs["Vector"])
        scaled = graphs.node(tree, "ShaderNodeMath", operation="MULTIPLY")
        graphs.link(tree, split.outputs["X"], scaled.inputs[0])
        scaled.inputs[1].default_value = 16.0
        wave = graphs.node(tree, "ShaderNodeMath", operation="SINE")
        graphs.link(tree, scaled.outputs[0], wave.inputs[0])
        bump = graphs.set_inputs(graphs.node(tree, "ShaderNodeBump"), Strength=1.0,
                                 Distance=0.2)
        graphs.link(tree, wave.outputs[0], bump.inputs["Height"])
        graphs.link(tree, bump.outputs["Normal"], tree.nodes["Principled BSDF"].inputs["Normal"])
        return material

    lumina, cycles = render_both(lambda engine: lit_plane(engine, material), tmp_path, "bump")
    check("Bump of a procedural height", lumina, cycles, TEXTURE_TARGET, min_pixels=2500)
    # The bumps show: a flat plane under a sun would be one colour.
    shading = cycles[..., 1][comparison_mask(lumina, cycles)]
    assert shading.std() > 0.1 * shading.mean()
