"""Analytic spheres from real Blender (issue 4): meshes marked object.lumina.primitive =
'SPHERE', Empties displayed as spheres, instances, zero scales, and F12."""

import math

import bpy
import numpy as np
import pytest

from tests.support import scenes
from tests.support.blender import latest_render_stats, register_addon


@pytest.fixture
def addon():
    addon = register_addon()
    scenes.reset_scene()
    scenes.add_camera((0, -10, 0), (0, 0, 0))
    return addon


def export(addon):
    report = addon.engine.export.ExportReport()
    data = addon.engine.export.export_scene(bpy.context.evaluated_depsgraph_get(), report)
    return data, report


def world_vertices(obj):
    """The evaluated mesh's vertices in world space (float64)."""
    depsgraph = bpy.context.evaluated_depsgraph_get()
    evaluated = obj.evaluated_get(depsgraph)
    mesh = evaluated.data
    local = np.empty(len(mesh.vertices) * 3)
    mesh.vertices.foreach_get("co", local)
    local = local.reshape(-1, 3)
    m = np.array(evaluated.matrix_world, np.float64)
    return local @ m[:3, :3].T + m[:3, 3]


def on_unit_sphere(matrix, points):
    """|M^-1 p| for world points p: 1 on the surface the matrix maps the unit sphere to."""
    inv = np.linalg.inv(matrix)
    return np.linalg.norm(points @ inv[:3, :3].T + inv[:3, 3], axis=1)


def uv_sphere(name, radius=1.0, location=(0.0, 0.0, 0.0), segments=32, rings=16,
              material=None):
    bpy.ops.mesh.primitive_uv_sphere_add(radius=radius, location=location,
                                         segments=segments, ring_count=rings)
    obj = bpy.context.active_object
    obj.name = name
    if material is not None:
        obj.data.materials.append(material)
    return scenes.analytic(obj)


def test_scaled_rotated_and_sheared_uv_sphere_is_one_exact_ellipsoid(addon):
    """A UV sphere marked 'SPHERE', scaled (2, 1, 0.5) and rotated, under a parent scaled
    (1, 2.5, 1) and rotated too (which shears it): one Spheres row, no triangles, and the
    row's matrix maps the unit sphere onto the ellipsoid through every one of the mesh's
    vertices (they lie on the mesh's own sphere of radius 1.3)."""
    red = scenes.diffuse_material("Red", (0.8, 0.1, 0.1))
    parent = bpy.data.objects.new("Parent", None)
    bpy.context.scene.collection.objects.link(parent)
    parent.scale = (1.0, 2.5, 1.0)
    parent.rotation_euler = (math.radians(10), 0.0, math.radians(-20))
    parent.location = (0.5, 1.0, -0.3)
    ball = uv_sphere("Ball", radius=1.3, location=(0.4, -0.2, 0.8), material=red)
    ball.scale = (2.0, 1.0, 0.5)
    ball.rotation_euler = (math.radians(30), math.radians(20), math.radians(45))
    ball.parent = parent
    bpy.context.view_layer.update()
    world = np.array(ball.matrix_world, np.float64)[:3, :3]
    cosines = world.T @ world / np.outer(np.linalg.norm(world, axis=0),
                                         np.linalg.norm(world, axis=0))
    assert np.abs(cosines - np.eye(3)).max() > 0.1  # the world matrix really is sheared
    data, report = export(addon)
    assert len(data.spheres) == 1 and len(data.faces) == 0
    matrix = data.spheres.object_to_world[0]
    np.testing.assert_allclose(on_unit_sphere(matrix, world_vertices(ball)), 1.0, atol=1e-5)
    # The unit sphere's poles are the mesh's bounding-box extremes, through the world matrix.
    m = np.array(ball.matrix_world, np.float64)
    for axis in range(3):
        for sign in (1.0, -1.0):
            local = np.zeros(3)
            local[axis] = sign
            np.testing.assert_allclose(matrix[:3, :3] @ local + matrix[:3, 3],
                                       m[:3, :3] @ (1.3 * local) + m[:3, 3], atol=1e-5)
    assert data.materials.names[data.spheres.material[0]] == "Red"
    assert data.spheres.names == ["Ball"]
    assert not report.warnings


def test_sphere_fitted_to_an_offset_mesh(addon):
    """The sphere is fitted to the mesh's local bounding box: centre of the box, radius
    the largest half extent (an edit-mode offset of the vertices moves it)."""
    ball = uv_sphere("Offset", radius=0.75)
    mesh = ball.data
    for v in mesh.vertices:
        v.co = (v.co[0] + 0.5, v.co[1] - 0.25, v.co[2] + 1.0)
    ball.location = (1.0, 2.0, 3.0)
    data, _ = export(addon)
    np.testing.assert_allclose(data.spheres.object_to_world[0][:3, 3], (1.5, 1.75, 4.0),
                               atol=1e-6)
    np.testing.assert_allclose(data.spheres.object_to_world[0][:3, :3], 0.75 * np.eye(3),
                               atol=1e-6)


def test_empty_displayed_as_a_sphere_has_its_display_size(addon):
    """An Empty with display type Sphere and display size s is a sphere of radius s (times
    its own transform); Empties of other display types are nothing."""
    empty = bpy.data.objects.new("Bubble", None)
    empty.empty_display_type = "SPHERE"
    empty.empty_display_size = 0.7
    empty.location = (1.0, 2.0, 3.0)
    empty.rotation_euler = (0.3, -0.4, 1.1)
    bpy.context.scene.collection.objects.link(empty)
    axes = bpy.data.objects.new("Axes", None)
    axes.empty_display_type = "PLAIN_AXES"
    bpy.context.scene.collection.objects.link(axes)
    bpy.context.view_layer.update()
    data, report = export(addon)
    assert len(data.spheres) == 1 and data.spheres.names == ["Bubble"]
    matrix = data.spheres.object_to_world[0]
    rotation = np.array(empty.matrix_world, np.float64)[:3, :3]
    np.testing.assert_allclose(matrix[:3, :3], 0.7 * rotation, atol=1e-6)
    np.testing.assert_allclose(matrix[:3, 3], (1.0, 2.0, 3.0), atol=1e-6)
    np.testing.assert_allclose(np.linalg.svd(matrix[:3, :3])[1], 0.7, rtol=1e-6)
    assert data.spheres.material[0] == 0  # the default material
    assert not report.warnings


def instancer(name, collection, location, rotation=(0, 0, 0), scale=(1, 1, 1)):
    holder = bpy.data.objects.new(name, None)
    holder.instance_type = "COLLECTION"
    holder.instance_collection = collection
    holder.location, holder.rotation_euler, holder.scale = location, rotation, scale
    bpy.context.scene.collection.objects.link(holder)
    return holder


def test_collection_instances_are_one_sphere_each(addon):
    """A collection holding a sphere-marked mesh, instanced three times with different
    transforms (one mirrored): three spheres, each with the instance's own matrix."""
    parts = bpy.data.collections.new("Parts")
    ball = uv_sphere("Part", radius=0.5, location=(0.2, 0.0, 0.3))
    ball.scale = (1.0, 2.0, 1.0)
    bpy.context.scene.collection.objects.unlink(ball)
    parts.objects.link(ball)
    holders = [instancer("A", parts, (5.0, 0.0, 0.0)),
               instancer("B", parts, (-5.0, 1.0, 2.0), rotation=(0.0, 0.0, 1.0)),
               instancer("C", parts, (0.0, 3.0, -1.0), scale=(-1.0, 0.5, 1.5))]
    bpy.context.view_layer.update()
    data, _ = export(addon)
    assert len(data.spheres) == 3 and len(data.faces) == 0
    local = np.diag([0.5, 0.5, 0.5, 1.0])  # the fitted sphere in the mesh's own space
    part = np.array(ball.matrix_world, np.float64)
    expected = [np.array(h.matrix_world, np.float64) @ part @ local for h in holders]
    got = list(data.spheres.object_to_world)
    for matrix in expected:
        distances = [np.abs(g - matrix).max() for g in got]
        assert min(distances) < 1e-5, "an instance's sphere has the wrong matrix"
        got.pop(int(np.argmin(distances)))
    dets = np.linalg.det(data.spheres.object_to_world[:, :3, :3])
    assert (dets < 0).sum() == 1


def scatter(obj, count=4):
    """A carrier object whose geometry nodes put `count` instances of obj (Object Info,
    As Instance) on the points of a line along x, one unit apart, from the origin."""
    carrier = scenes.mesh_object("Carrier", [(0, 0, 0)], [])
    group = bpy.data.node_groups.new("Scatter", "GeometryNodeTree")
    group.interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    nodes, links = group.nodes, group.links
    output = nodes.new("NodeGroupOutput")
    line = nodes.new("GeometryNodeMeshLine")
    line.inputs["Count"].default_value = count
    line.inputs["Offset"].default_value = (1.0, 0.0, 0.0)
    info = nodes.new("GeometryNodeObjectInfo")
    info.inputs["Object"].default_value = obj
    info.inputs["As Instance"].default_value = True
    on_points = nodes.new("GeometryNodeInstanceOnPoints")
    links.new(line.outputs["Mesh"], on_points.inputs["Points"])
    links.new(info.outputs["Geometry"], on_points.inputs["Instance"])
    links.new(on_points.outputs["Instances"], output.inputs["Geometry"])
    carrier.modifiers.new("Scatter", "NODES").node_group = group
    bpy.context.view_layer.update()
    return carrier


def test_geometry_nodes_instances_are_spheres(addon):
    """Instance on Points of a sphere-marked object (geometry nodes): one sphere per point,
    at the point, besides the object itself."""
    ball = uv_sphere("Seed", radius=0.25, location=(0.0, 0.0, 5.0))
    scatter(ball)
    data, report = export(addon)
    assert len(data.faces) == 0 and len(data.spheres) == 5, report.warnings
    centres = data.spheres.object_to_world[:, :3, 3]
    instances = centres[centres[:, 2] < 1.0]
    np.testing.assert_allclose(np.sort(instances[:, 0]), [0.0, 1.0, 2.0, 3.0], atol=1e-6)
    np.testing.assert_allclose(instances[:, 1:], 0.0, atol=1e-6)
    np.testing.assert_allclose(np.abs(np.linalg.det(data.spheres.object_to_world[:, :3, :3])),
                               0.25 ** 3, rtol=1e-5)


def test_geometry_nodes_instances_of_a_hidden_source_are_rendered(addon):
    """The usual scatter set-up: the source object hidden from renders, its instances
    rendered (as in Cycles: measured 124 covered pixels for four balls in Cycles)."""
    ball = uv_sphere("Seed", radius=0.25, location=(0.0, 0.0, 5.0))
    ball.hide_render = True
    scatter(ball)
    data, _ = export(addon)
    assert len(data.spheres) == 4


def test_zero_scale_and_zero_size_are_reported_not_a_crash(addon):
    """A sphere-marked mesh scaled to zero along one axis and an Empty sphere scaled to
    zero (Blender keeps empty_display_size >= 1e-4): export warns about each and leaves
    them out; the render completes."""
    flat = uv_sphere("Flat")
    flat.scale = (1.0, 0.0, 1.0)
    empty = bpy.data.objects.new("Nothing", None)
    empty.empty_display_type = "SPHERE"
    empty.scale = (0.0, 0.0, 0.0)
    bpy.context.scene.collection.objects.link(empty)
    uv_sphere("Fine", location=(3.0, 0.0, 0.0))
    bpy.context.view_layer.update()
    data, report = export(addon)
    assert data.spheres.names == ["Fine"]
    for name in ("Flat", "Nothing"):
        assert any(name in w and "zero" in w for w in report.warnings), report.warnings
    scene = bpy.context.scene
    scene.render.engine = "LUMINA"
    scene.render.resolution_x, scene.render.resolution_y = 32, 24
    bpy.ops.render.render()


def test_f12_renders_spheres_as_the_tracer_does(addon, tmp_path):
    """F12 (bpy.ops.render.render) of a ground, an ellipsoid, an Empty sphere and a mirror
    ball under a point light and a sun: the image Blender writes (linear EXR) is the pure
    tracer's render of the exported scene, and the spheres are there (the pixel at each
    sphere's centre sees it, at its depth)."""
    from tests.support.cycles import linear_colour_management, render_linear

    scene = bpy.context.scene
    scene.render.engine = "LUMINA"
    width, height = 96, 64
    scene.render.resolution_x, scene.render.resolution_y = width, height
    scene.render.resolution_percentage = 100
    linear_colour_management(scene)
    if hasattr(scene.lumina, "antialiasing"):
        scene.lumina.antialiasing = "NONE"  # one ray through each pixel centre
    scenes.set_world_color(scene, (0.05, 0.05, 0.08))
    scenes.mesh_object("Ground", [(-8, -8, 0), (8, -8, 0), (8, 8, 0), (-8, 8, 0)],
                       [(0, 1, 2, 3)], scenes.diffuse_material("Ground", (0.6, 0.6, 0.6)))
    egg = uv_sphere("Egg", radius=1.0, location=(-1.6, 0.0, 1.0),
                    material=scenes.diffuse_material("Egg", (0.8, 0.3, 0.1)))
    egg.scale = (0.7, 0.7, 1.0)
    empty = bpy.data.objects.new("Bubble", None)
    empty.empty_display_type = "SPHERE"
    empty.empty_display_size = 0.6
    empty.location = (0.3, 0.0, 0.6)
    scene.collection.objects.link(empty)
    uv_sphere("Chrome", radius=0.8, location=(2.0, 0.5, 0.8),
              material=scenes.metal_material("Chrome", (0.9, 0.9, 0.9)))
    scenes.add_light("POINT", "Lamp", (2.0, -4.0, 5.0), 800.0)
    scenes.add_light("SUN", "Sun", (0, 0, 10), 1.0, rotation=(0.5, 0.2, 0.0))
    camera = scenes.add_camera((0.0, -9.0, 3.0), (0.0, 0.0, 0.8), lens=40.0)
    image = render_linear(scene, tmp_path / "spheres.exr", "LUMINA")[::-1]  # bottom up
    stats = latest_render_stats()
    assert stats["rays"].get("sphere proxy", 0) > 0 and not stats["cancelled"]
    data, _ = export(addon)
    assert len(data.spheres) == 3
    renderer = addon.engine.tracer.bands.render_scene(data)
    expected = renderer.film.rgba().reshape(height, width, 4)
    np.testing.assert_allclose(image, expected, atol=1e-5)
    # The pixel each sphere's centre projects to sees that sphere's front, at its depth.
    cam = np.array(camera.matrix_world, np.float64)
    eye, axis = cam[:3, 3], -cam[:3, 2]
    depth = renderer.film.depth.reshape(height, width)
    plane_min, plane_max = data.camera.plane_min, data.camera.plane_max
    for name in ("Egg", "Bubble", "Chrome"):
        matrix = data.spheres.object_to_world[data.spheres.names.index(name)]
        local = np.linalg.inv(cam) @ np.append(matrix[:3, 3], 1.0)
        x, y = local[0] / -local[2], local[1] / -local[2]
        px = int((x - plane_min[0]) / (plane_max[0] - plane_min[0]) * width)
        py = int((y - plane_min[1]) / (plane_max[1] - plane_min[1]) * height)
        # The ray through that pixel's centre against the ellipsoid, in its object space.
        sx = plane_min[0] + (px + 0.5) / width * (plane_max[0] - plane_min[0])
        sy = plane_min[1] + (py + 0.5) / height * (plane_max[1] - plane_min[1])
        direction = cam[:3, :3] @ np.array([sx, sy, -1.0])
        direction /= np.linalg.norm(direction)
        inv = np.linalg.inv(matrix)
        o, d = inv[:3, :3] @ eye + inv[:3, 3], inv[:3, :3] @ direction
        a, b, c = d @ d, o @ d, o @ o - 1.0
        t = (-b - math.sqrt(b * b - a * c)) / a
        assert depth[py, px] == pytest.approx(t * (direction @ axis), rel=1e-5), name
