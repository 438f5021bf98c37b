"""Two-level instancing from real Blender (issue 16): collection instances (mirrored and
nested), Alt+D duplicates (one sheared by its parent) and a Geometry Nodes scatter of one
mesh, exported instanced and flattened and rendered both ways; the render's statistics;
the viewport's cache keeping prototypes when only instance matrices move."""

import bpy
import numpy as np
import pytest

from engine.tracer.bands import render_scene
from engine.tracer.instances import flatten_instances
from tests.support import scenes
from tests.support.blender import latest_render_stats, register_addon

PEBBLES = 17  # 2 collection instances, 1 nested, 2 Alt+D duplicates, 12 scattered
PEBBLE_TRIANGLES = 1280  # an icosphere of 4 subdivisions


@pytest.fixture
def addon():
    addon = register_addon()
    scenes.build_instancing_scene()
    return addon


def export(addon, monkeypatch, instanced):
    """The scene exported with the flatten-or-instance rule forced one way."""
    meshes = addon.engine.export.meshes
    with monkeypatch.context() as patch:
        patch.setattr(meshes, "INSTANCE_MIN_TRIANGLES", 0 if instanced else 1 << 62)
        return addon.engine.export.export_scene(bpy.context.evaluated_depsgraph_get())


def test_every_kind_of_instance_renders_as_flattened(addon, monkeypatch):
    instanced = export(addon, monkeypatch, instanced=True)
    flat = export(addon, monkeypatch, instanced=False)
    # The pebble's evaluated mesh, and the scatter's (Object Info gives Geometry Nodes a
    # mesh of its own); the ground, one copy, stays flat.
    assert [len(p.faces) for p in instanced.prototypes] == [PEBBLE_TRIANGLES] * 2
    assert np.bincount(instanced.instances.prototype).tolist() == [5, 12]
    assert instanced.instances.mirrored.sum() == 1  # the negative scale
    assert len(instanced.faces) == 2 and len(flat.instances) == 0
    assert len(flat.faces) == PEBBLES * PEBBLE_TRIANGLES + 2
    assert instanced.object_names == flat.object_names
    # The tracer's own flattening of the instanced export is the flattened export.
    again = flatten_instances(instanced)
    order = np.lexsort(np.round(flat.vertices[flat.faces].reshape(-1, 9), 4).T)
    order_again = np.lexsort(np.round(again.vertices[again.faces].reshape(-1, 9), 4).T)
    np.testing.assert_allclose(again.vertices[again.faces[order_again]],
                               flat.vertices[flat.faces[order]], atol=1e-5)
    image_a = render_scene(instanced).film.rgba()
    image_b = render_scene(flat).film.rgba()
    assert image_b[..., :3].mean() > 0.05
    difference = np.abs(image_a - image_b)
    assert difference.max() <= 2e-4 and (difference <= 1e-5).mean() >= 0.99


def test_render_stats_count_prototypes_instances_and_triangles(addon, monkeypatch):
    monkeypatch.setattr(addon.engine.export.meshes, "INSTANCE_MIN_TRIANGLES", 0)
    bpy.context.scene.lumina.antialiasing = "NONE"
    bpy.ops.render.render()
    stats = latest_render_stats()
    assert stats["prototypes"] == 2 and stats["instances"] == PEBBLES
    assert stats["unique_triangles"] == 2 * PEBBLE_TRIANGLES + 2
    assert stats["flat_triangles"] == 2
    assert stats["instanced_triangles"] == PEBBLES * PEBBLE_TRIANGLES
    assert "instances" in stats["stages"]
    # Traced by Embree's own instancing (the libembree4 of the bundled embreex wheel).
    assert stats["instancing"] == "Embree instances"
    assert stats["rays"]["instance (Embree)"] > 0 and "instance proxy" not in stats["rays"]


def test_instances_traced_by_the_walk_because_embree_s_cannot_load_are_warned_of(
        addon, monkeypatch):
    native = addon.engine.tracer.embree_native
    monkeypatch.setattr(native, "_LOADED", {})
    monkeypatch.setattr(native, "library_path", lambda: None)
    assert native.native_library() is None
    report = addon.engine.export.ExportReport()
    with monkeypatch.context() as patch:
        patch.setattr(addon.engine.export.meshes, "INSTANCE_MIN_TRIANGLES", 0)
        data = addon.engine.export.export_scene(bpy.context.evaluated_depsgraph_get(),
                                                report)
    assert len(data.instances) == PEBBLES
    walk = [w for w in report.warnings if "two-level walk" in w]
    assert len(walk) == 1 and "no libembree4 next to the embreex package" in walk[0]
    # Chosen on purpose (LUMINA_INSTANCING=walk): no warning.
    monkeypatch.setenv(native.INSTANCING_VARIABLE, "walk")
    report = addon.engine.export.ExportReport()
    with monkeypatch.context() as patch:
        patch.setattr(addon.engine.export.meshes, "INSTANCE_MIN_TRIANGLES", 0)
        addon.engine.export.export_scene(bpy.context.evaluated_depsgraph_get(), report)
    assert not [w for w in report.warnings if "two-level walk" in w]


def test_default_rule_flattens_a_few_small_copies(addon):
    """17 copies of 1280 triangles are below the rule's threshold: flattened."""
    data = addon.engine.export.export_scene(bpy.context.evaluated_depsgraph_get())
    assert len(data.instances) == 0 and len(data.faces) == PEBBLES * PEBBLE_TRIANGLES + 2


def test_viewport_cache_keeps_prototypes_when_only_instances_move(addon, monkeypatch):
    monkeypatch.setattr(addon.engine.export.meshes, "INSTANCE_MIN_TRIANGLES", 0)
    export = addon.engine.export
    cache = export.ExportCache()
    depsgraph = bpy.context.evaluated_depsgraph_get()
    camera = export.camera.export_camera(bpy.context.scene, depsgraph)
    first = cache.sync(depsgraph, camera)
    seen = []

    def handler(scene, graph):
        seen.append(cache.sync(graph, camera, graph.updates))

    bpy.app.handlers.depsgraph_update_post.append(handler)
    try:
        reads = cache.mesh_reads
        bpy.data.objects["Pair"].location.x += 1.0
        depsgraph.update()
    finally:
        bpy.app.handlers.depsgraph_update_post.remove(handler)
    moved = seen[-1]
    assert cache.mesh_reads == reads  # no mesh read again
    assert len(moved.prototypes) == len(first.prototypes)
    assert all(a is b for a, b in zip(moved.prototypes, first.prototypes))
    shift = moved.instances.object_to_world[:, 0, 3] - first.instances.object_to_world[:, 0, 3]
    assert np.isclose(shift, 1.0).sum() == 1  # the nested pebble moved, nothing else
    # The tracer keeps the prototypes' BVHs too.
    from engine.tracer.accel import Accelerator
    before = Accelerator(first)
    after = Accelerator(moved, reuse=before.instances)
    assert after.instances.scenes is before.instances.scenes
