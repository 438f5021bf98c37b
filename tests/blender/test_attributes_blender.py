"""Surface attributes exported from real Blender (issue 14 item 1): what each node graph
reads (attributes_read_by), UV maps, colour and generic attributes per corner, MikkTSpace
tangents against Blender's calc_tangents, generated / object coordinates against the
texture space, the corner order after degenerate triangles are dropped and under a
mirroring matrix, the analytic sphere's UVs and tangents against Blender's UV sphere, and
the viewport cache. Expected values are read per loop triangle with Python loops over
Blender's own data (small meshes), independently of the export's bulk reads."""

import math

import bpy
import numpy as np
import pytest

from engine.tracer.attributes import uv_sphere_tangent, uv_sphere_uv
from tests.support import blender as blender_support
from tests.support.cycles import ensure_lumina, scenes


def export():
    addon = ensure_lumina()
    report = addon.engine.export.ExportReport()
    data = addon.engine.export.export_scene(bpy.context.evaluated_depsgraph_get(), report)
    return data, report


def reads(material):
    return ensure_lumina().engine.export.attributes.attributes_read_by(material)


def reads_object_space(material):
    return ensure_lumina().engine.export.attributes.reads_object_space(material)


def node_material(name):
    """A Principled material and its tree, nodes, output and BSDF."""
    material = scenes.diffuse_material(name, (0.8, 0.8, 0.8))
    tree = material.node_tree
    return material, tree, tree.nodes["Principled BSDF"]


def feed(tree, node, bsdf, socket, output=0):
    """Link node's output into one of the BSDF's inputs."""
    tree.links.new(node.outputs[output], bsdf.inputs[socket])
    return node


def grid(name, material, size=3):
    """A size x size grid of quads at z = 0 (object-space x, y in [0, size])."""
    vertices = [(x, y, 0.1 * x * y) for y in range(size + 1) for x in range(size + 1)]
    faces = [(y * (size + 1) + x, y * (size + 1) + x + 1, (y + 1) * (size + 1) + x + 1,
              (y + 1) * (size + 1) + x) for y in range(size) for x in range(size)]
    return scenes.mesh_object(name, vertices, faces, material)


def per_corner(mesh, values_of_loop):
    """(T, 3, k) of Blender's loop triangles from a function of a loop index."""
    return np.array([[values_of_loop(loop) for loop in tri.loops]
                     for tri in mesh.loop_triangles], np.float64)


def srgb_to_linear(c):
    """IEC 61966-2-1, the decode Blender and Cycles apply to byte colours."""
    c = np.asarray(c, np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def camera_and_light():
    scenes.add_camera((0.0, -8.0, 6.0), (0.0, 0.0, 0.0))
    scenes.add_light("POINT", "Light", (2.0, -2.0, 4.0), 500.0)


# --- what a material reads ---------------------------------------------------------------

def test_attributes_read_by_walks_linked_nodes_groups_and_defaults():
    scenes.reset_scene()
    material, tree, bsdf = node_material("Plain")
    assert reads(material) == set()
    image = feed(tree, tree.nodes.new("ShaderNodeTexImage"), bsdf, "Base Color")
    assert reads(material) == {"uv:"}
    uv_map = tree.nodes.new("ShaderNodeUVMap")
    uv_map.uv_map = "Second"
    tree.links.new(uv_map.outputs[0], image.inputs["Vector"])
    assert reads(material) == {"uv:Second"}
    feed(tree, tree.nodes.new("ShaderNodeTexNoise"), bsdf, "Roughness")
    tree.nodes.new("ShaderNodeVertexColor")  # not linked to the output: read by nothing
    assert reads(material) == {"uv:Second", "generated"}
    coords = tree.nodes.new("ShaderNodeTexCoord")
    feed(tree, coords, bsdf, "Emission Color", "Object")
    assert "object" in reads(material) and reads_object_space(material)

    # A Color Attribute two groups deep, through the groups' inputs and outputs.
    inner = bpy.data.node_groups.new("Inner", "ShaderNodeTree")
    inner.interface.new_socket("Colour", in_out="OUTPUT", socket_type="NodeSocketColor")
    colour = inner.nodes.new("ShaderNodeVertexColor")
    colour.layer_name = "Paint"
    inner.links.new(colour.outputs[0], inner.nodes.new("NodeGroupOutput").inputs[0])
    outer = bpy.data.node_groups.new("Outer", "ShaderNodeTree")
    outer.interface.new_socket("Colour", in_out="OUTPUT", socket_type="NodeSocketColor")
    outer.interface.new_socket("Tint", in_out="INPUT", socket_type="NodeSocketColor")
    inner_node = outer.nodes.new("ShaderNodeGroup")
    inner_node.node_tree = inner
    mix = outer.nodes.new("ShaderNodeMix")
    mix.data_type = "RGBA"
    outer.links.new(inner_node.outputs[0], mix.inputs["A"])
    outer.links.new(outer.nodes.new("NodeGroupInput").outputs[0], mix.inputs["B"])
    outer.links.new(mix.outputs["Result"], outer.nodes.new("NodeGroupOutput").inputs[0])
    material2, tree2, bsdf2 = node_material("Grouped")
    group = tree2.nodes.new("ShaderNodeGroup")
    group.node_tree = outer
    feed(tree2, group, bsdf2, "Base Color")
    attribute = tree2.nodes.new("ShaderNodeAttribute")
    attribute.attribute_name = "wear"
    tree2.links.new(attribute.outputs["Color"], group.inputs[0])
    assert reads(material2) == {"color:Paint", "attribute:wear"}

    normal_map = feed(tree2, tree2.nodes.new("ShaderNodeNormalMap"), bsdf2, "Normal")
    assert "tangent:" in reads(material2) and not reads_object_space(material2)
    normal_map.space = "OBJECT"
    assert "tangent:" not in reads(material2) and reads_object_space(material2)
    material2.lumina.source = "CUSTOM"  # Lumina's own parameters: no graph is read
    assert reads(material2) == set()


def test_nothing_is_exported_when_no_material_reads_an_attribute():
    scenes.reset_scene()
    material, tree, bsdf = node_material("Plain")
    tree.nodes.new("ShaderNodeTexImage")  # in the tree, not linked
    obj = grid("Grid", material)
    obj.data.color_attributes.new("Col", "BYTE_COLOR", "POINT")
    camera_and_light()
    data, report = export()
    assert data.corner_attributes == {} and data.object_matrices is None
    assert not [w for w in report.warnings if "UV" in w or "attribute" in w]


# --- meshes ------------------------------------------------------------------------------

def test_two_uv_maps_per_corner_and_the_active_render_map():
    scenes.reset_scene()
    material, tree, bsdf = node_material("TwoMaps")
    feed(tree, tree.nodes.new("ShaderNodeTexImage"), bsdf, "Base Color")
    second = feed(tree, tree.nodes.new("ShaderNodeTexImage"), bsdf, "Roughness")
    uv_map = tree.nodes.new("ShaderNodeUVMap")
    uv_map.uv_map = "Second"
    tree.links.new(uv_map.outputs[0], second.inputs["Vector"])
    mesh = grid("Grid", material).data
    rng = np.random.default_rng(1)
    for name in ("UVMap", "Second"):
        layer = mesh.uv_layers.new(name=name)
        layer.uv.foreach_set("vector", rng.uniform(-1, 2, len(mesh.loops) * 2))
    mesh.update()
    camera_and_light()
    data, report = export()
    first = per_corner(mesh, lambda i: mesh.uv_layers["UVMap"].uv[i].vector)
    np.testing.assert_allclose(data.corner_attributes["uv:"], first, atol=1e-6)
    np.testing.assert_allclose(data.corner_attributes["uv:Second"],
                               per_corner(mesh, lambda i: mesh.uv_layers["Second"].uv[i].vector),
                               atol=1e-6)
    mesh.uv_layers["Second"].active_render = True
    data, _ = export()
    np.testing.assert_allclose(data.corner_attributes["uv:"],
                               data.corner_attributes["uv:Second"])


def test_colour_attributes_point_and_corner_byte_and_float_in_linear():
    scenes.reset_scene()
    material, tree, bsdf = node_material("Painted")
    names = {"bytes_point": "Base Color", "floats_corner": "Emission Color",
             "bytes_corner": "Specular Tint", "floats_point": "Coat Tint", "": "Sheen Tint"}
    for name, socket in names.items():
        node = feed(tree, tree.nodes.new("ShaderNodeVertexColor"), bsdf, socket)
        node.layer_name = name
    mesh = grid("Grid", material).data
    rng = np.random.default_rng(2)
    for name in names:
        if not name:
            continue
        kind = "BYTE_COLOR" if name.startswith("bytes") else "FLOAT_COLOR"
        attribute = mesh.color_attributes.new(name, kind, name.split("_")[1].upper())
        field = "color_srgb" if kind == "BYTE_COLOR" else "color"
        attribute.data.foreach_set(field, rng.uniform(0, 1, len(attribute.data) * 4))
    mesh.color_attributes.render_color_index = mesh.color_attributes.find("floats_corner")
    camera_and_light()
    data, report = export()
    corner_vertex = [loop.vertex_index for loop in mesh.loops]
    for name in names:
        if not name:
            continue
        attribute = mesh.color_attributes[name]
        if name.startswith("bytes"):
            # The bytes as stored, decoded here: sRGB -> linear for RGB, alpha as is.
            def value(element, data=attribute.data):
                code = np.array(data[element].color_srgb)
                return np.append(srgb_to_linear(code[:3]), code[3])
        else:
            def value(element, data=attribute.data):
                return tuple(data[element].color)
        if attribute.domain == "POINT":
            expected = per_corner(mesh, lambda i: value(corner_vertex[i]))
        else:
            expected = per_corner(mesh, value)
        np.testing.assert_allclose(data.corner_attributes[f"color:{name}"], expected,
                                   atol=2e-6, err_msg=name)
    np.testing.assert_array_equal(data.corner_attributes["color:"],
                                  data.corner_attributes["color:floats_corner"])
    assert not report.warnings or all("colour attribute" not in w for w in report.warnings)


def test_generic_attributes_of_each_domain_as_the_attribute_node_reads_them():
    scenes.reset_scene()
    material, tree, bsdf = node_material("Attributes")
    for name, socket in {"height": "Roughness", "offset": "Base Color", "count": "Metallic",
                         "missing": "Alpha", "crease": "Coat Weight",
                         "broken": "Sheen Weight"}.items():
        node = feed(tree, tree.nodes.new("ShaderNodeAttribute"), bsdf, socket, "Fac")
        node.attribute_name = name
    mesh = grid("Grid", material).data
    height = mesh.attributes.new("height", "FLOAT", "FACE")
    height.data.foreach_set("value", np.arange(len(mesh.polygons), dtype=np.float32) * 0.5)
    offset = mesh.attributes.new("offset", "FLOAT_VECTOR", "POINT")
    offset.data.foreach_set("vector", np.arange(len(mesh.vertices) * 3, dtype=np.float32))
    count = mesh.attributes.new("count", "INT", "CORNER")
    count.data.foreach_set("value", np.arange(len(mesh.loops), dtype=np.int32) * 3)
    crease = mesh.attributes.new("crease", "FLOAT", "EDGE")
    crease.data.foreach_set("value", np.arange(len(mesh.edges), dtype=np.float32))
    broken = mesh.attributes.new("broken", "FLOAT", "POINT")
    broken.data.foreach_set("value", np.where(np.arange(len(mesh.vertices)) == 2, np.nan,
                                              1.0).astype(np.float32))
    camera_and_light()
    data, report = export()
    polygon_of = {}
    for tri in mesh.loop_triangles:
        for loop in tri.loops:
            polygon_of[loop] = tri.polygon_index
    corner_vertex = [loop.vertex_index for loop in mesh.loops]
    h = per_corner(mesh, lambda i: [0.5 * polygon_of[i]] * 3 + [1.0])
    np.testing.assert_allclose(data.corner_attributes["attribute:height"], h)
    offset = mesh.attributes["offset"]  # adding attributes invalidates earlier references
    v = per_corner(mesh, lambda i: list(offset.data[corner_vertex[i]].vector) + [1.0])
    np.testing.assert_allclose(data.corner_attributes["attribute:offset"], v)
    c = per_corner(mesh, lambda i: [3.0 * i] * 3 + [1.0])
    np.testing.assert_allclose(data.corner_attributes["attribute:count"], c)
    assert not data.corner_attributes["attribute:missing"].any()
    assert any("no attribute 'missing'" in w for w in report.warnings)
    # An edge attribute reaches the corners through its vertices: the mean of their edges.
    edge_mean = {v.index: np.mean([e.index for e in mesh.edges if v.index in e.vertices])
                 for v in mesh.vertices}
    e = per_corner(mesh, lambda i: [edge_mean[corner_vertex[i]]] * 3 + [1.0])
    np.testing.assert_allclose(data.corner_attributes["attribute:crease"], e, rtol=1e-6)
    # NaN becomes 0, with a warning (the scene renders, no NaN pixel).
    b = per_corner(mesh, lambda i: [0.0 if corner_vertex[i] == 2 else 1.0] * 3 + [1.0])
    np.testing.assert_array_equal(data.corner_attributes["attribute:broken"], b)
    assert any("non-finite" in w and "attribute:broken" in w for w in report.warnings)


def normal_mapped(name):
    material, tree, bsdf = node_material(name)
    feed(tree, tree.nodes.new("ShaderNodeNormalMap"), bsdf, "Normal")
    return material


def test_tangents_are_blender_s_mikktspace_per_corner_in_world_space():
    scenes.reset_scene()
    sphere = scenes.smooth_sphere("Ball", (1.0, 2.0, 0.5), 1.0, normal_mapped("Bumpy"),
                                  segments=12, rings=6)
    sphere.rotation_euler = (0.3, -0.5, 1.1)
    sphere.scale = (1.0, 2.0, 0.5)
    camera_and_light()
    bpy.context.view_layer.update()
    data, report = export()
    mesh = sphere.evaluated_get(bpy.context.evaluated_depsgraph_get()).data
    mesh.calc_tangents(uvmap="UVMap")
    tangents = per_corner(mesh, lambda i: tuple(mesh.loops[i].tangent)
                          + (mesh.loops[i].bitangent_sign,))
    linear = np.array(sphere.matrix_world)[:3, :3]
    world = tangents[..., :3] @ linear.T
    world /= np.linalg.norm(world, axis=-1, keepdims=True)
    exported = data.corner_attributes["tangent:"]
    # Blender 4.2 encodes the scratch mesh's custom normals in 16 bits (5.0 keeps floats),
    # which moves its tangents by up to 1.4e-5 (measured with bpy 4.2.0).
    atol = 1e-5 if blender_support.custom_normals_are_floats() else 3e-5
    np.testing.assert_allclose(exported[..., :3], world, atol=atol)
    np.testing.assert_array_equal(exported[..., 3], tangents[..., 3])
    assert report.warnings == []


def two_normal_maps(name):
    """A material whose Normal Map nodes read the tangents of UV maps "UVMap" and "Second"
    (the two added, so both reach the BSDF's normal)."""
    material, tree, bsdf = node_material(name)
    maps = []
    for uv_map in ("UVMap", "Second"):
        node = tree.nodes.new("ShaderNodeNormalMap")
        node.uv_map = uv_map
        maps.append(node)
    add = tree.nodes.new("ShaderNodeVectorMath")
    tree.links.new(maps[0].outputs[0], add.inputs[0])
    tree.links.new(maps[1].outputs[0], add.inputs[1])
    feed(tree, add, bsdf, "Normal")
    return material


def two_uv_grid():
    """A triangulated, bent grid with two different UV maps (the second rotated and
    warped), so each map's MikkTSpace tangents differ."""
    grid_object = grid("Grid", two_normal_maps("TwoTangents"), size=4)
    mesh = grid_object.data
    bpy.context.view_layer.objects.active = grid_object
    grid_object.select_set(True)
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.mesh.select_all(action="SELECT")
    bpy.ops.mesh.quads_convert_to_tris()
    bpy.ops.object.mode_set(mode="OBJECT")
    positions = np.array([mesh.vertices[loop.vertex_index].co[:2] for loop in mesh.loops])
    uvs = {"UVMap": positions / 4.0,
           "Second": np.stack([positions[:, 1] * 0.3 + 0.05 * positions[:, 0] ** 2,
                               -positions[:, 0] * 0.2], axis=1)}
    for name, uv in uvs.items():
        mesh.uv_layers.new(name=name).uv.foreach_set("vector", uv.ravel())
    mesh.update()
    return grid_object


def blender_tangents(mesh, uv_map):
    mesh.calc_tangents(uvmap=uv_map)
    tangents = per_corner(mesh, lambda i: tuple(mesh.loops[i].tangent)
                          + (mesh.loops[i].bitangent_sign,))
    mesh.free_tangents()
    return tangents


def test_two_tangent_maps_each_match_blender_s_on_their_own_uv_map():
    """Two Normal Map nodes on different UV maps: each exported tangent is Blender's
    calc_tangents(uvmap=...) of that map, for a mesh object (a to_mesh() scratch copy) and
    for a disposable to_mesh() mesh rebuilt in place (a curve's or text's), where the
    second map used to be read after the first rebuild had dropped the UV layers."""
    scenes.reset_scene()
    grid_object = two_uv_grid()
    camera_and_light()
    bpy.context.view_layer.update()
    expected = {name: blender_tangents(grid_object.data, name) for name in ("UVMap", "Second")}
    assert not np.allclose(expected["UVMap"], expected["Second"], atol=0.1)
    data, report = export()
    assert report.warnings == []
    for name, tangents in expected.items():
        np.testing.assert_allclose(data.corner_attributes["tangent:" + name], tangents,
                                   atol=1e-5, err_msg=name)
    addon = ensure_lumina()
    evaluated = grid_object.evaluated_get(bpy.context.evaluated_depsgraph_get())
    disposable = evaluated.to_mesh()
    try:
        local = addon.engine.export.meshes.read_mesh_triangles(disposable)
        report = addon.engine.export.ExportReport()
        read = addon.engine.export.attributes.read_corner_attributes(
            disposable, local, {"uv:Second", "tangent:UVMap", "tangent:Second"}, report,
            "Grid", disposable=True)
    finally:
        evaluated.to_mesh_clear()
    assert report.warnings == []
    for name, tangents in expected.items():
        np.testing.assert_allclose(read["tangent:" + name], tangents, atol=1e-5, err_msg=name)
    mesh = grid_object.data
    np.testing.assert_allclose(read["uv:Second"], per_corner(
        mesh, lambda i: mesh.uv_layers["Second"].uv[i].vector), atol=1e-6)


def test_a_uv_map_read_for_uvs_and_tangents_is_read_once(monkeypatch):
    """A material reading `uv:X` and `tangent:X` (an Image Texture and a Normal Map on one
    map) gathers that map's corners once; the values are the same as read alone."""
    scenes.reset_scene()
    grid_object = two_uv_grid()
    camera_and_light()
    bpy.context.view_layer.update()
    addon = ensure_lumina()
    attributes = addon.engine.export.attributes
    gathered, gather = [], attributes.corner_gather
    monkeypatch.setattr(attributes, "corner_gather",
                        lambda values, *rest: gathered.append(values.shape[-1])
                        or gather(values, *rest))
    evaluated = grid_object.evaluated_get(bpy.context.evaluated_depsgraph_get())
    mesh = evaluated.data
    local = addon.engine.export.meshes.read_mesh_triangles(mesh)
    report = addon.engine.export.ExportReport()
    read = attributes.read_corner_attributes(
        mesh, local, {"uv:Second", "tangent:Second", "tangent:UVMap"}, report, "Grid",
        owner=evaluated)
    assert report.warnings == []
    assert gathered.count(2) == 2  # Second and UVMap, each once
    np.testing.assert_allclose(read["uv:Second"], per_corner(
        mesh, lambda i: mesh.uv_layers["Second"].uv[i].vector), atol=1e-6)


def test_n_gons_get_mikktspace_tangents_over_their_triangles():
    """Cycles runs MikkTSpace on its triangles, n-gons' included; so does the export (a
    scratch mesh of the triangles), with no warning."""
    scenes.reset_scene()
    bpy.ops.mesh.primitive_circle_add(vertices=8, fill_type="NGON")
    disk = bpy.context.active_object
    disk.data.materials.append(normal_mapped("Bumpy"))
    camera_and_light()
    data, report = export()
    tangents = data.corner_attributes["tangent:"]
    # The circle's UVs map x to u: the tangent is +x, the bitangent sign +1.
    np.testing.assert_allclose(tangents[..., :3], np.tile([1.0, 0, 0], tangents.shape[:2]
                                                          + (1,)), atol=1e-5)
    np.testing.assert_array_equal(tangents[..., 3], 1.0)
    assert report.warnings == []


def test_a_curve_s_tangents_are_those_of_the_same_mesh_object():
    """A curve's mesh is a to_mesh() copy, rebuilt as triangles in place for its tangents;
    a mesh object's triangles go to a copy of its own: both give the same tangents, and
    the curve's UVs (read before the rebuild) are intact."""
    scenes.reset_scene()
    bpy.ops.curve.primitive_bezier_circle_add()
    curve = bpy.context.active_object
    curve.data.bevel_depth = 0.2
    curve.data.materials.append(normal_mapped("Bumpy"))
    feed_uv = curve.data.materials[0].node_tree
    feed_uv.links.new(feed_uv.nodes.new("ShaderNodeTexCoord").outputs["UV"],
                      feed_uv.nodes["Principled BSDF"].inputs["Base Color"])
    camera_and_light()
    from_curve, report = export()
    assert report.warnings == []
    bpy.ops.object.convert(target="MESH")
    from_mesh, _ = export()
    for key in ("tangent:", "uv:"):
        np.testing.assert_allclose(from_curve.corner_attributes[key],
                                   from_mesh.corner_attributes[key], atol=1e-6)
    t = from_mesh.corner_attributes["tangent:"]
    np.testing.assert_allclose(np.linalg.norm(t[..., :3], axis=-1), 1.0, atol=1e-5)


def test_generated_and_object_coordinates_follow_the_texture_space():
    scenes.reset_scene()
    material, tree, bsdf = node_material("Mapped")
    coords = tree.nodes.new("ShaderNodeTexCoord")
    feed(tree, coords, bsdf, "Base Color", "Generated")
    feed(tree, coords, bsdf, "Emission Color", "Object")
    obj = grid("Grid", material)
    obj.location = (5.0, -1.0, 2.0)
    obj.scale = (2.0, 2.0, 2.0)
    camera_and_light()
    data, _ = export()
    mesh = obj.data
    co = per_corner(mesh, lambda i: tuple(mesh.vertices[mesh.loops[i].vertex_index].co))
    np.testing.assert_allclose(data.corner_attributes["object"], co, atol=1e-6)
    # Auto texture space: the bounding box maps to [0, 1] on each axis.
    low, high = co.reshape(-1, 3).min(axis=0), co.reshape(-1, 3).max(axis=0)
    np.testing.assert_allclose(data.corner_attributes["generated"], (co - low) / (high - low),
                               atol=1e-5)
    # A texture space set by hand: the box location +- size maps to [0, 1].
    mesh.use_auto_texspace = False
    mesh.texspace_location = (1.0, 2.0, -1.0)
    mesh.texspace_size = (2.0, 0.5, 4.0)
    data, _ = export()
    box_low = np.array([-1.0, 1.5, -5.0])
    np.testing.assert_allclose(data.corner_attributes["generated"],
                               (co - box_low) / np.array([4.0, 1.0, 8.0]), atol=1e-5)


def test_corner_order_matches_the_faces_after_degenerate_triangles_and_a_mirror():
    scenes.reset_scene()
    material, tree, bsdf = node_material("Mapped")
    feed(tree, tree.nodes.new("ShaderNodeTexCoord"), bsdf, "Base Color", "Object")
    feed(tree, tree.nodes.new("ShaderNodeTexImage"), bsdf, "Roughness")
    vertices = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (2, 0, 0), (2, 0, 0), (3, 1, 0)]
    faces = [(0, 1, 2), (0, 2, 3), (1, 4, 5), (1, 4, 6), (4, 6, 2)]  # the third: zero area
    obj = scenes.mesh_object("Strip", vertices, faces, material)
    obj.scale = (-1.0, 1.0, 1.0)
    obj.location = (0.5, 0.2, 0.0)
    layer = obj.data.uv_layers.new(name="UVMap")
    layer.uv.foreach_set("vector", [c for loop in obj.data.loops
                                    for c in vertices[loop.vertex_index][:2]])
    camera_and_light()
    bpy.context.view_layer.update()
    data, report = export()
    assert len(data.faces) == 4 and any("degenerate" in w for w in report.warnings)
    world = data.vertices[data.faces].astype(np.float64)  # (F, 3, 3) corners as traced
    inverse = np.linalg.inv(np.array(obj.matrix_world))
    local = world @ inverse[:3, :3].T + inverse[:3, 3]
    np.testing.assert_allclose(data.corner_attributes["object"], local, atol=1e-6)
    np.testing.assert_allclose(data.corner_attributes["uv:"], local[..., :2], atol=1e-6)


# --- analytic spheres --------------------------------------------------------------------

def test_analytic_sphere_uvs_and_tangents_are_blender_s_uv_sphere():
    scenes.reset_scene()
    bpy.ops.mesh.primitive_uv_sphere_add(segments=32, ring_count=16)
    bpy.ops.object.shade_smooth()
    mesh = bpy.context.active_object.data
    uv = mesh.uv_layers.active.uv
    co = np.array([tuple(mesh.vertices[loop.vertex_index].co) for loop in mesh.loops])
    mesh_uv = np.array([tuple(uv[i].vector) for i in range(len(mesh.loops))])
    p = (co / np.linalg.norm(co, axis=1, keepdims=True)).T
    analytic = uv_sphere_uv(p).T
    # At the vertices: the same numbers, but where Blender's UVs take a face's side of the
    # seam (u = 1 for u = 0) or its pole corner's u (the mid-point of the face's others).
    pole = np.abs(p[2]) > 1 - 1e-6
    seam = np.abs(analytic[:, 0] - mesh_uv[:, 0]) > 0.5
    np.testing.assert_allclose(analytic[~pole & ~seam], mesh_uv[~pole & ~seam], atol=1e-5)
    np.testing.assert_allclose(analytic[~pole, 1], mesh_uv[~pole, 1], atol=1e-5)
    np.testing.assert_allclose(np.abs(analytic[seam & ~pole, 0] - mesh_uv[seam & ~pole, 0]),
                               1.0, atol=1e-5)
    # Inside faces: the analytic sphere at the direction of each quad's centre, against
    # the mean of its corners' UVs.
    centre_uv, centre = [], []
    for face in mesh.polygons:
        loops = list(face.loop_indices)
        if len(loops) != 4 or np.ptp(mesh_uv[loops, 0]) > 0.5:
            continue
        centre_uv.append(mesh_uv[loops].mean(axis=0))
        centre.append(co[loops].mean(axis=0))
    centre = np.array(centre).T
    interior = uv_sphere_uv(centre / np.linalg.norm(centre, axis=0)).T
    difference = np.abs(interior - np.array(centre_uv))
    # u exactly (by symmetry); v within the faceting's error (the ring's latitude is linear
    # across a face, asin(z) of its centre is not).
    assert difference[:, 0].max() < 1e-5 and difference[:, 1].max() < 2e-3, difference.max(0)
    # Tangents: Blender's MikkTSpace on the smooth UV sphere, at the vertices: within 0.1
    # degree away from the poles (where MikkTSpace averages faces of every longitude) and
    # the seam (whose split vertices see one side's faces: within 5 degrees).
    mesh.calc_tangents()
    tangents = np.array([tuple(loop.tangent) for loop in mesh.loops])
    signs = np.array([loop.bitangent_sign for loop in mesh.loops])
    away = np.abs(p[2]) < 0.9
    on_seam = (np.abs(mesh_uv[:, 0]) < 1e-6) | (np.abs(mesh_uv[:, 0] - 1.0) < 1e-6)
    cosine = (uv_sphere_tangent(p).T * tangents).sum(axis=1)
    assert cosine[away & ~on_seam].min() > math.cos(math.radians(0.1))
    assert cosine[away & on_seam].min() > math.cos(math.radians(5.0))
    np.testing.assert_array_equal(signs, 1.0)


def test_an_analytic_sphere_exports_no_corner_attributes_and_warns_for_colours():
    scenes.reset_scene()
    material, tree, bsdf = node_material("Painted")
    feed(tree, tree.nodes.new("ShaderNodeVertexColor"), bsdf, "Base Color")
    coords = tree.nodes.new("ShaderNodeTexCoord")
    feed(tree, coords, bsdf, "Emission Color", "Object")
    ball = scenes.analytic(scenes.smooth_sphere("Ball", (0, 0, 1), 1.0, material))
    ball.location = (0.0, 0.0, 1.0)
    camera_and_light()
    data, report = export()
    assert len(data.spheres) == 1 and data.corner_attributes == {}
    assert data.object_matrices is not None
    np.testing.assert_allclose(data.object_matrices[data.spheres.object_id[0]],
                               np.array(ball.matrix_world))
    assert any("analytic sphere" in w and "color:" in w for w in report.warnings)


# --- the viewport ------------------------------------------------------------------------

@pytest.fixture
def viewport():
    from tests.blender.test_viewport_blender import ViewportUpdates
    made = []

    def make():
        camera = ensure_lumina().engine.export.camera.export_camera(
            bpy.context.scene, bpy.context.evaluated_depsgraph_get())
        made.append(ViewportUpdates(camera))
        return made[-1]

    yield make
    for v in made:
        v.close()


def test_the_viewport_exports_attributes_when_a_material_starts_reading_them(viewport):
    scenes.reset_scene()
    material, tree, bsdf = node_material("Changing")
    obj = grid("Grid", material)
    obj.data.uv_layers.new(name="UVMap")
    camera_and_light()
    updates = viewport()
    assert updates.data.corner_attributes == {}

    def link_texture():
        feed(tree, tree.nodes.new("ShaderNodeTexImage"), bsdf, "Base Color")

    data = updates.step(link_texture)
    assert set(data.corner_attributes) == {"uv:"}
    fresh, _ = export()
    np.testing.assert_array_equal(data.corner_attributes["uv:"], fresh.corner_attributes["uv:"])
    moved = updates.step(lambda: setattr(obj, "location", (1.0, 0.0, 0.0)))
    assert moved.corner_attributes["uv:"] is data.corner_attributes["uv:"] or \
        np.array_equal(moved.corner_attributes["uv:"], data.corner_attributes["uv:"])

    def unlink():
        tree.links.remove(bsdf.inputs["Base Color"].links[0])

    assert updates.step(unlink).corner_attributes == {}
