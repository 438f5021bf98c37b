"""The export's walk (engine/export/scene.py gather_instances, which reads once per distinct
(object, mesh, instancer) what a scatter's instances share) against a plain reading of the
depsgraph: every shown instance's loop triangles, placed by its own matrix_world, its
instancer's hide_render honoured. A cached plan handed to the wrong instances, a hidden
state kept for the wrong owner or an instance lost would change the triangle set."""

import bpy
import numpy as np
import pytest

from engine.tracer.instances import flatten_instances
from tests.support import scenes
from tests.support.blender import register_addon


def world_triangles(vertices, faces):
    return in_order(np.asarray(vertices, np.float64)[np.asarray(faces)])


def in_order(corners):
    """(T, 6): each triangle's centroid and its corners' sorted distances from it (what
    places a triangle, whatever its corners' order), the triangles in lexicographic order
    of their centroids to the millimetre."""
    centroids = corners.mean(axis=1)
    spread = np.sort(np.linalg.norm(corners - centroids[:, None], axis=2), axis=1)
    return np.c_[centroids, spread][np.lexsort(np.round(centroids, 3).T)]


def plain_walk(depsgraph):
    """(in_order world-space triangles, object names) of every shown mesh instance, read
    one by one."""
    parts, names = [], []
    for instance in depsgraph.object_instances:
        obj = instance.object
        owner = instance.parent if instance.is_instance else obj
        if not instance.show_self or obj.type != "MESH" or owner.original.hide_render:
            continue
        mesh = obj.data
        mesh.calc_loop_triangles()
        if not len(mesh.loop_triangles):  # the scatter's own points
            continue
        co = np.array([v.co[:] for v in mesh.vertices], np.float64).reshape(-1, 3)
        faces = np.array([t.vertices[:] for t in mesh.loop_triangles], np.int64)
        matrix = np.array(instance.matrix_world, np.float64)
        parts.append((co @ matrix[:3, :3].T + matrix[:3, 3])[faces])
        names.append(obj.name)
    return in_order(np.concatenate(parts)), names


@pytest.fixture
def addon():
    addon = register_addon()
    scenes.reset_scene()
    scenes.add_camera((0, -30, 10), (0, 0, 0))
    bpy.ops.mesh.primitive_plane_add(size=40.0)
    bpy.ops.mesh.primitive_ico_sphere_add(subdivisions=2, radius=0.5)
    source = bpy.context.active_object
    source.hide_render = True  # a hidden source: its instances still render
    scenes.instance_scatter("Shown", source, 300, seed=3, extent=15.0)
    hidden = scenes.instance_scatter("Hidden", source, 50, seed=4, extent=15.0)
    hidden.hide_render = True  # a hidden instancer: none of its instances render
    # One collection instanced by three holders, one of them hidden: the same (object,
    # mesh) under different instancers.
    parts = bpy.data.collections.new("Parts")
    parts.objects.link(scenes.mesh_object("Part", [(0, 0, 0), (1, 0, 0), (0, 1, 0)],
                                          [(0, 1, 2)]))
    bpy.context.scene.collection.objects.unlink(parts.objects["Part"])
    for x, hide in ((-6.0, False), (0.0, True), (6.0, False)):
        holder = bpy.data.objects.new(f"Holder{x}", None)
        holder.instance_type, holder.instance_collection = "COLLECTION", parts
        holder.location, holder.hide_render = (x, 4.0, 2.0), hide
        bpy.context.scene.collection.objects.link(holder)
    bpy.ops.mesh.primitive_cube_add(size=1.0, location=(3.0, 2.0, 1.0))
    bpy.context.active_object.scale = (-1.0, 1.0, 2.0)
    scenes.add_light("POINT", "Lamp", (0, 0, 8), 200.0)
    return addon


@pytest.mark.parametrize("instance_min", [0, 1 << 62], ids=["instanced", "flattened"])
def test_export_places_what_a_plain_walk_reads(addon, monkeypatch, instance_min):
    monkeypatch.setattr(addon.engine.export.meshes, "INSTANCE_MIN_TRIANGLES", instance_min)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    data = addon.engine.export.export_scene(depsgraph)
    expected, names = plain_walk(depsgraph)
    assert len(names) == 304  # the plane, the cube, 2 shown holders' parts, 300 scattered
    flat = flatten_instances(data)
    np.testing.assert_allclose(world_triangles(flat.vertices, flat.faces), expected,
                               atol=2e-4)
    assert sorted(data.object_names) == sorted(names)
    assert len(data.lights) == 1
