"""Depsgraph -> SceneData in real Blender: meshes after modifiers, instances, normals,
materials, lights, world, degenerate triangles and the errors a user can cause."""

import math

import bpy
import numpy as np
import pytest

from tests.support import scenes
from tests.support.blender import register_addon


@pytest.fixture
def export():
    addon = register_addon()
    scenes.reset_scene()
    scenes.add_camera((0, -10, 0), (0, 0, 0))

    def run():
        report = addon.engine.export.ExportReport()
        data = addon.engine.export.export_scene(bpy.context.evaluated_depsgraph_get(), report)
        return data, report

    return run


def test_modifiers_are_applied_and_triangulated(export):
    bpy.ops.mesh.primitive_cube_add(size=2.0)
    bpy.context.active_object.modifiers.new("Subdivision", "SUBSURF").levels = 2
    data, _ = export()
    assert len(data.faces) == 6 * 16 * 2  # 6 quads, 4^2 each after two levels, 2 triangles


def test_instances_are_placed_by_their_own_matrix(export):
    collection = bpy.data.collections.new("Parts")
    part = scenes.mesh_object("Part", [(0, 0, 0), (1, 0, 0), (0, 1, 0)], [(0, 1, 2)])
    bpy.context.scene.collection.objects.unlink(part)
    collection.objects.link(part)
    for x in (5.0, -5.0):
        holder = bpy.data.objects.new(f"Holder{x}", None)
        holder.instance_type = "COLLECTION"
        holder.instance_collection = collection
        holder.location = (x, 0.0, 2.0)
        bpy.context.scene.collection.objects.link(holder)
    data, _ = export()
    assert len(data.faces) == 2
    corners = data.vertices[data.faces]
    assert sorted(corners[:, 0, 0].tolist()) == [-5.0, 5.0]
    np.testing.assert_allclose(corners[:, :, 2], 2.0)


def test_hidden_objects_are_skipped(export):
    scenes.mesh_object("Seen", [(0, 0, 0), (1, 0, 0), (0, 1, 0)], [(0, 1, 2)])
    hidden = scenes.mesh_object("Hidden", [(0, 0, 0), (1, 0, 0), (0, 1, 0)], [(0, 1, 2)])
    hidden.hide_render = True
    data, _ = export()
    assert len(data.faces) == 1


def test_smooth_normals_follow_the_surface_and_mirroring(export):
    bpy.ops.mesh.primitive_uv_sphere_add(radius=1.0, segments=32, ring_count=16)
    sphere = bpy.context.active_object
    bpy.ops.object.shade_smooth()
    sphere.scale = (-1.0, 1.0, 1.0)  # mirrored: normals must still point outwards
    data, _ = export()
    assert data.corner_normals is not None
    radial = data.vertices[data.faces]
    radial /= np.linalg.norm(radial, axis=2, keepdims=True)
    cos = np.einsum("fck,fck->fc", data.corner_normals, radial)
    assert cos.min() > 0.999


def test_flat_meshes_carry_no_corner_normals(export):
    bpy.ops.mesh.primitive_cube_add()
    data, _ = export()
    assert data.corner_normals is None


def test_materials_map_to_blinn_phong(export):
    red = scenes.diffuse_material("Red", (0.9, 0.1, 0.1), roughness=0.5)
    diffuse = bpy.data.materials.new("Matte")
    scenes.ensure_node_tree(diffuse)
    nodes = diffuse.node_tree.nodes
    nodes.remove(nodes["Principled BSDF"])
    bsdf = nodes.new("ShaderNodeBsdfDiffuse")
    bsdf.inputs["Color"].default_value = (0.2, 0.4, 0.6, 1.0)
    diffuse.node_tree.links.new(bsdf.outputs[0], nodes["Material Output"].inputs["Surface"])
    scenes.mesh_object("A", [(0, 0, 0), (1, 0, 0), (0, 1, 0)], [(0, 1, 2)], red)
    scenes.mesh_object("B", [(0, 0, 1), (1, 0, 1), (0, 1, 1)], [(0, 1, 2)], diffuse)
    scenes.mesh_object("C", [(0, 0, 2), (1, 0, 2), (0, 1, 2)], [(0, 1, 2)])
    data, _ = export()
    by_name = {n: i for i, n in enumerate(data.materials.names)}
    np.testing.assert_allclose(data.materials.diffuse[by_name["Red"]], (0.9, 0.1, 0.1),
                               rtol=1e-6)
    np.testing.assert_allclose(data.materials.specular[by_name["Red"]], 0.04, rtol=1e-5)
    np.testing.assert_allclose(data.materials.diffuse[by_name["Matte"]], (0.2, 0.4, 0.6),
                               rtol=1e-6)
    assert data.materials.specular[by_name["Matte"]].max() == 0.0
    np.testing.assert_allclose(data.materials.diffuse[data.face_material[2]], 0.8)


def test_degenerate_triangles_are_dropped_with_one_warning(export):
    scenes.mesh_object("Good", [(0, 0, 0), (1, 0, 0), (0, 1, 0)], [(0, 1, 2)])
    scenes.mesh_object("Flat", [(0, 0, 0), (1, 0, 0), (2, 0, 0), (0, 0, 1), (0, 0, 1)],
                       [(0, 1, 2), (3, 4, 0)])
    broken = scenes.mesh_object("NaN", [(0, 0, 0), (1, 0, 0), (0, 1, 0)], [(0, 1, 2)])
    broken.data.vertices[0].co = (math.nan, 0.0, 0.0)
    data, report = export()
    assert len(data.faces) == 1
    assert [w for w in report.warnings if "degenerate" in w] == [
        "3 degenerate triangles (zero area or non-finite vertices) were dropped"]


def test_lights_in_cycles_units(export):
    scenes.add_light("POINT", "P", (1, 2, 3), 100.0, (1.0, 0.5, 0.25))
    spot = scenes.add_light("SPOT", "S", (0, 0, 5), 50.0)
    spot.data.spot_size = math.radians(60)
    spot.data.spot_blend = 0.25
    scenes.add_light("SUN", "Sun", (0, 0, 0), 3.0, rotation=(0, 0, 0))
    data, report = export()
    lights = data.lights
    i = lights.names.index("P")
    np.testing.assert_allclose(lights.intensity[i], np.array([1, 0.5, 0.25]) * 100 / (4 * np.pi),
                               rtol=1e-6)
    np.testing.assert_allclose(lights.position[i], (1, 2, 3))
    j = lights.names.index("S")
    assert lights.spot_cos_half[j] == pytest.approx(math.cos(math.radians(30)))
    assert lights.spot_smooth[j] == pytest.approx((1 - math.cos(math.radians(30))) * 0.25)
    np.testing.assert_allclose(lights.direction[j], (0, 0, -1), atol=1e-7)
    k = lights.names.index("Sun")
    np.testing.assert_allclose(lights.intensity[k], 3.0)


def test_world_colour_is_background_colour_times_strength(export):
    scenes.set_world_color(bpy.context.scene, (0.2, 0.3, 0.4), strength=2.0)
    data, _ = export()
    np.testing.assert_allclose(data.world_color, (0.4, 0.6, 0.8), rtol=1e-6)


def test_camera_and_resolution_percentage(export):
    scene = bpy.context.scene
    scene.render.resolution_x, scene.render.resolution_y = 400, 200
    scene.render.resolution_percentage = 50
    scene.camera.data.lens = 50.0
    scene.camera.data.shift_x = 0.1
    data, _ = export()
    cam = data.camera
    assert (cam.width, cam.height) == (200, 100)
    half_width = 36.0 / 50.0 / 2.0
    assert cam.plane_min[0] == pytest.approx(-half_width + 0.1 * 2 * half_width)
    assert cam.plane_max[1] == pytest.approx(half_width * 100 / 200)


def test_missing_camera_is_a_clear_error(export):
    bpy.data.objects.remove(bpy.context.scene.camera)
    with pytest.raises(ValueError, match="no active camera"):
        export()
