"""The world as export/world.py reads it from real Blender: colour spaces of the image, the
projections and interpolations, Mapping nodes as vector steps, the warnings for what is not
evaluated, Sun from Environment, the World panel, and the viewport cache keeping the image."""

import bpy
import numpy as np
import pytest

from tests.support import scenes
from tests.support.blender import draw_panel
from tests.support.cycles import ensure_lumina, fresh_scene


def export(report=None):
    addon = ensure_lumina()
    report = report or addon.engine.export.ExportReport()
    data = addon.engine.export.export_scene(bpy.context.evaluated_depsgraph_get(), report)
    return data, report.warnings


def world_scene(texels=None, **environment):
    scene = fresh_scene("LUMINA", 16, 12)
    scenes.add_camera((0.0, -4.0, 0.0), (0.0, 0.0, 0.0))
    plane_like = scenes.diffuse_material("Ball", (0.8, 0.8, 0.8))
    scenes.smooth_sphere("Ball", (0.0, 0.0, 0.0), 1.0, plane_like, 16, 8)
    if texels is not None:
        image = scenes.float_image("Environment", texels)
        return scene, scenes.set_environment_world(scene, image, **environment)
    return scene, None


def byte_image(name, colorspace):
    image = bpy.data.images.new(name, 8, 4, alpha=True, float_buffer=False)
    image.colorspace_settings.name = colorspace
    image.pixels.foreach_set(np.full(8 * 4 * 4, 0.5, np.float32))
    return image


def test_float_and_byte_images_and_their_colour_spaces():
    _, texture = world_scene(np.full((4, 8, 3), 0.25, np.float32))
    data, warnings = export()
    assert data.environment is not None and not data.environment.srgb
    np.testing.assert_allclose(data.environment.image, 0.25)
    np.testing.assert_allclose(data.world_color, 0.25, rtol=1e-4)
    assert warnings == []
    texture.image = byte_image("sRGB bytes", "sRGB")
    data, _ = export()
    assert data.environment.srgb  # linearised after the lookup, as Cycles
    np.testing.assert_allclose(data.environment.radiance(np.array([[1.0], [0.0], [0.0]])),
                               ((0.5 + 0.055) / 1.055) ** 2.4, rtol=1e-2)
    texture.image = byte_image("data bytes", "Non-Color")
    data, warnings = export()
    assert not data.environment.srgb and warnings == []


@pytest.mark.parametrize("projection, interpolation, expected", [
    ("EQUIRECTANGULAR", "Linear", "Linear"), ("MIRROR_BALL", "Closest", "Closest"),
    ("EQUIRECTANGULAR", "Cubic", "Cubic"), ("EQUIRECTANGULAR", "Smart", "Cubic")])
def test_projection_and_interpolation(projection, interpolation, expected):
    world_scene(np.ones((4, 8, 3)), projection=projection, interpolation=interpolation)
    environment = export()[0].environment
    assert (environment.projection, environment.interpolation) == (projection, expected)


@pytest.mark.parametrize("vector_type", ["POINT", "TEXTURE", "VECTOR", "NORMAL"])
def test_mapping_nodes_become_the_steps_cycles_applies(vector_type):
    _, texture = world_scene(np.ones((4, 8, 3)), rotation=(0.3, -0.2, 0.9))
    mapping = texture.inputs["Vector"].links[0].from_node
    mapping.vector_type = vector_type
    if "Location" in mapping.inputs:
        mapping.inputs["Location"].default_value = (0.1, 0.2, -0.3)
    mapping.inputs["Scale"].default_value = (1.5, 0.5, 2.0)
    (step,) = export()[0].environment.vector_steps
    v = np.array([0.3, -0.6, 0.74])
    mapped = step.matrix @ v + step.offset
    # Blender's own Mapping node evaluated on the CPU is not reachable from Python; its
    # formulas (Cycles svm_mapping) with mathutils' Euler matrix instead.
    from mathutils import Euler

    rotate = np.array(Euler((0.3, -0.2, 0.9), "XYZ").to_matrix())
    location, scale = np.array([0.1, 0.2, -0.3]), np.array([1.5, 0.5, 2.0])
    expected = {"POINT": rotate @ (v * scale) + location,
                "TEXTURE": (rotate.T @ (v - location)) / scale,
                "VECTOR": rotate @ (v * scale),
                "NORMAL": rotate @ (v / scale)}[vector_type]
    np.testing.assert_allclose(mapped, expected, atol=1e-6)
    assert step.normalize == (vector_type == "NORMAL")


def test_what_is_not_evaluated_is_warned_about_once_each():
    scene, texture = world_scene(np.ones((4, 8, 3)))
    nodes, links = scene.world.node_tree.nodes, scene.world.node_tree.links
    background = nodes["Background"]
    value = nodes.new("ShaderNodeValue")
    links.new(value.outputs[0], background.inputs["Strength"])
    data, warnings = export()
    assert len(warnings) == 1 and "Strength input is linked" in warnings[0]
    sky = nodes.new("ShaderNodeTexSky")
    links.new(sky.outputs["Color"], background.inputs["Color"])
    data, warnings = export()
    assert data.environment is None
    assert any("Sky Texture, which Lumina does not evaluate" in w and "instead" in w
               for w in warnings)
    links.new(texture.outputs["Color"], background.inputs["Color"])
    texture.image = None
    data, warnings = export()
    np.testing.assert_allclose(data.environment.image[0, 0], (1.0, 0.0, 1.0))
    assert any("has no image" in w and "magenta" in w for w in warnings)


def test_camera_visibility_is_read():
    scene, _ = world_scene(np.ones((4, 8, 3)))
    assert export()[0].world_camera
    scene.world.cycles_visibility.camera = False
    assert not export()[0].world_camera


def test_sun_from_environment_warns_when_there_is_none():
    scene, _ = world_scene(np.ones((4, 8, 3)))
    scene.lumina.environment_sun = True
    data, warnings = export()
    assert data.settings.environment_sun
    assert any("no compact bright region" in w for w in warnings)
    sunny = np.full((64, 128, 3), 0.1, np.float32)
    sunny[48:50, 30:32] = 5000.0
    scene, _ = world_scene(sunny)
    scene.lumina.environment_sun = True
    data, warnings = export()
    assert warnings == [] and data.environment.sun() is not None
    fresh_scene("LUMINA", 16, 12)
    scenes.add_camera((0.0, -4.0, 0.0), (0.0, 0.0, 0.0))
    bpy.context.scene.lumina.environment_sun = True
    assert any("no environment image" in w for w in export()[1])


def test_world_panel_shows_the_sun_option_and_the_image():
    panels = ensure_lumina().ui.world_panels
    scene, _ = world_scene(np.ones((4, 8, 3)))
    _, log = draw_panel(panels.LUMINA_PT_world, scene=scene, world=scene.world)
    assert [e[1] for e in log if e[0] == "prop"] == ["environment_sun"]
    assert any(e[0] == "label" and "Environment" in e[1] for e in log)
    assert panels.LUMINA_PT_world.is_registered


def test_the_viewport_cache_keeps_the_environment_while_the_world_is_unchanged():
    world_scene(np.ones((4, 8, 3)))
    addon = ensure_lumina()
    cache = addon.engine.export.ExportCache()
    depsgraph = bpy.context.evaluated_depsgraph_get()
    camera = addon.engine.export.export_camera(bpy.context.scene, depsgraph)
    first = cache.sync(depsgraph, camera)
    second = cache.sync(depsgraph, camera, updates=[])
    assert second.environment is first.environment is not None


def test_an_image_update_reads_the_world_again_and_nothing_else():
    from types import SimpleNamespace

    changes = ensure_lumina().engine.export.viewport_cache.SceneChanges.from_updates(
        [SimpleNamespace(id=SimpleNamespace(id_type="IMAGE"), is_updated_geometry=False,
                         is_updated_transform=False, is_updated_shading=True)])
    assert changes.world and not changes.walk and not changes.materials
