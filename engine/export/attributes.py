"""Surface attributes a material reads, and their values per triangle corner of a mesh.

`attributes_read_by(material)` walks the node tree back from the active Material Output
(node groups included) and names the keys of SceneData.corner_attributes its nodes read
(engine/tracer/attributes.py has the keys). `read_corner_attributes` reads those of one
evaluated mesh with bulk foreach_get, gathered per loop triangle corner (never a Python loop
over faces), as (T, 3, k) float32 aligned with read_mesh_triangles' faces.
"""

from contextlib import contextmanager

import numpy as np

from ..tracer.attributes import attribute_kind, attribute_width, uv_tangents
from ..tracer.geometry import flat_corner_normals
from .materials import uses_nodes

# Procedural textures whose unlinked Vector input is the Generated coordinate (Cycles'
# TextureNode: texco_generated), and the Image Texture's, which is the UV map.
PROCEDURAL_TEXTURES = {"ShaderNodeTexNoise", "ShaderNodeTexVoronoi", "ShaderNodeTexWave",
                       "ShaderNodeTexMusgrave", "ShaderNodeTexChecker",
                       "ShaderNodeTexGradient", "ShaderNodeTexBrick", "ShaderNodeTexMagic",
                       "ShaderNodeTexGabor"}
TEXTURE_COORDINATE_KEYS = {"UV": "uv:", "Generated": "generated", "Object": "object"}
# Outputs of the Texture Coordinate node in object space that need the object's matrix.
OBJECT_SPACE_OUTPUTS = {"Normal"}
OBJECT_SPACE = "object space"  # a token of the walk: object_matrices are needed

# Mesh attribute data types: (foreach_get field, values per element, numpy dtype).
ATTRIBUTE_TYPES = {"FLOAT": ("value", 1, np.float32), "INT": ("value", 1, np.int32),
                   "INT8": ("value", 1, np.int32), "BOOLEAN": ("value", 1, bool),
                   "FLOAT2": ("vector", 2, np.float32), "INT32_2D": ("value", 2, np.int32),
                   "FLOAT_VECTOR": ("vector", 3, np.float32),
                   "FLOAT_COLOR": ("color", 4, np.float32),
                   # RNA's 'color' of a byte colour is scene linear: the sRGB bytes decoded
                   # (srgb_to_linearrgb), as Cycles' kernel decodes them; alpha is linear.
                   "BYTE_COLOR": ("color", 4, np.float32)}


def attributes_read_by(material):
    """The corner attribute keys the material's node tree reads (an empty set for no
    material, no nodes, or Lumina's Custom source)."""
    return {token for token in graph_reads(material) if token != OBJECT_SPACE}


def reads_object_space(material):
    """Whether the material needs its object's matrix (Normal Map in object space, the
    Texture Coordinate node's Normal, or Object on a sphere), so SceneData.object_matrices."""
    reads = graph_reads(material)
    return OBJECT_SPACE in reads or "object" in reads


def graph_reads(material):
    if material is None:
        return set()
    settings = getattr(material, "lumina", None)
    if settings is not None and getattr(settings, "source", None) == "CUSTOM":
        return set()
    tree = getattr(material, "node_tree", None)
    if tree is None or not uses_nodes(material):
        return set()
    outputs = [n for n in tree.nodes if n.bl_idname == "ShaderNodeOutputMaterial"]
    active = [n for n in outputs if getattr(n, "is_active_output", False)] or outputs
    reads = set()
    walk_inputs([(node, None) for node in active[:1]], reads, set(), ())
    return reads


def walk_inputs(pairs, reads, seen, groups):
    """Add what the nodes of (node, output it is read by) pairs read, and every node
    upstream of their linked inputs. groups: the group nodes whose trees are being walked,
    innermost last (a Group Input continues at the links into the innermost group node, in
    the tree around it)."""
    stack = list(pairs)
    while stack:
        node, output = stack.pop()
        mark = (node.as_pointer(), output, tuple(g.as_pointer() for g in groups))
        if mark in seen:
            continue
        seen.add(mark)
        if node.bl_idname == "NodeGroupInput":
            if groups:
                walk_inputs(upstream(groups[-1]), reads, seen, groups[:-1])
            continue
        if not getattr(node, "mute", False):
            reads.update(node_reads(node, output))
        if node.bl_idname == "ShaderNodeGroup" and node.node_tree is not None:
            inner = [(n, None) for n in node.node_tree.nodes
                     if n.bl_idname == "NodeGroupOutput"]
            walk_inputs(inner, reads, seen, groups + (node,))
            continue
        stack.extend(upstream(node))


def upstream(node):
    """(node, output name) of every valid, unmuted link into the node's inputs.
    (socket.links scans the whole tree's links: only linked sockets ask for them.)"""
    return [(link.from_node, link.from_socket.name) for socket in node.inputs
            if socket.is_linked for link in socket.links
            if getattr(link, "is_valid", True) and not getattr(link, "is_muted", False)]


def node_reads(node, output):
    """The keys (and OBJECT_SPACE) one node reads, given the output it was reached by."""
    kind = node.bl_idname
    if kind == "ShaderNodeUVMap":
        return {"uv:" + node.uv_map}
    if kind == "ShaderNodeTexCoord":
        if output in OBJECT_SPACE_OUTPUTS:
            return {OBJECT_SPACE}
        key = TEXTURE_COORDINATE_KEYS.get(output)
        # Object of another object (node.object) is the world point in its space: no
        # attribute of this mesh.
        if key is None or (output == "Object" and getattr(node, "object", None) is not None):
            return set()
        return {key}
    if kind == "ShaderNodeTexImage" or kind in PROCEDURAL_TEXTURES:
        vector = node.inputs.get("Vector")
        if vector is None or vector.is_linked:
            return set()
        return {"uv:"} if kind == "ShaderNodeTexImage" else {"generated"}
    if kind == "ShaderNodeVertexColor":
        return {"color:" + node.layer_name}
    if kind == "ShaderNodeAttribute":
        return {"attribute:" + node.attribute_name} \
            if node.attribute_type == "GEOMETRY" and node.attribute_name else set()
    if kind == "ShaderNodeNormalMap":
        if node.space == "TANGENT":
            return {"tangent:" + node.uv_map}
        return {OBJECT_SPACE} if node.space in ("OBJECT", "BLENDER_OBJECT") else set()
    if kind == "ShaderNodeNewGeometry" and output == "Tangent":
        return {"generated"}  # Cycles' default tangent: radial around generated Z
    if kind == "ShaderNodeTangent":
        if node.direction_type == "UV_MAP":
            return {"tangent:" + node.uv_map}
        return {"generated"}  # radial tangents are built around the generated coordinate
    return set()


# --- reading a mesh ----------------------------------------------------------------------

def active_render_uv(mesh):
    """The name of the mesh's active render UV map, or None without UV maps."""
    layers = list(mesh.uv_layers)
    active = [layer for layer in layers if layer.active_render] or layers
    return active[0].name if active else None


def active_render_colour(mesh):
    """The name of the mesh's active render colour attribute, or None without any."""
    colours = mesh.color_attributes
    index = getattr(colours, "render_color_index", -1)
    if 0 <= index < len(colours):
        return colours[index].name
    return colours[0].name if len(colours) else None


def corner_gather(values, local, domain):
    """(T, 3, w) per loop-triangle corner of per-element values (E, w) of a domain."""
    if domain == "POINT":
        index = local["faces"]
    elif domain == "CORNER":
        index = local["corners"]
    else:  # FACE
        index = np.repeat(local["polygon"][:, None], 3, axis=1)
    return np.take(values, index.reshape(-1), axis=0).reshape(index.shape + values.shape[1:])


def read_attribute_values(mesh, attribute):
    """(E, w) float32 values of a mesh attribute over its domain, or None for a data type
    or domain Lumina does not read."""
    spec = ATTRIBUTE_TYPES.get(attribute.data_type)
    if spec is None or attribute.domain not in ("POINT", "EDGE", "CORNER", "FACE"):
        return None
    field, width, dtype = spec
    values = np.empty(len(attribute.data) * width, dtype)
    attribute.data.foreach_get(field, values)
    values = values.reshape(-1, width).astype(np.float32, copy=False)
    if attribute.domain == "EDGE":
        return edge_to_point(mesh, values, attribute.data_type == "BOOLEAN")
    return values


def edge_to_point(mesh, values, boolean):
    """(V, w) per-vertex values of (E, w) edge values as Blender's attribute API adapts the
    domain for Cycles (blender/mesh.cpp: an Edge attribute is read on Point): the mean of
    the vertex's edges, or for booleans whether any of them is true."""
    ends = np.empty(len(mesh.edges) * 2, np.int32)
    mesh.edges.foreach_get("vertices", ends)
    ends = ends.reshape(-1, 2)
    count = np.bincount(ends.ravel(), minlength=len(mesh.vertices)).astype(np.float32)
    out = np.zeros((len(mesh.vertices), values.shape[1]), np.float32)
    for side in range(2):
        if boolean:
            np.maximum.at(out, ends[:, side], values)
        else:
            np.add.at(out, ends[:, side], values)
    return out if boolean else out / np.maximum(count, 1.0)[:, None]


def as_rgba(values):
    """(..., 4) xyz + alpha as the Attribute node reads a w-wide value: a float as (f, f, f),
    a 2D vector as (x, y, 0); alpha 1 unless the attribute is a colour."""
    width = values.shape[-1]
    if width == 4:
        return values
    out = np.ones(values.shape[:-1] + (4,), np.float32)
    out[..., :3] = values if width == 3 else 0.0
    if width == 1:
        out[..., :3] = values
    elif width == 2:
        out[..., :2] = values
    return out


class CornerAttributeReader:
    """Reads the corner attributes of one evaluated mesh (read_mesh_triangles' arrays in
    `local`), warning once per render for what the mesh does not have."""

    def __init__(self, mesh, local, report, name, scratch=None):
        self.mesh, self.local, self.report, self.name = mesh, local, report, name
        self.scratch = scratch  # triangle_mesh_scratch: where tangents are computed
        self.count = len(local["faces"])
        self.uv_corners = {}  # UV map -> its corners: `uv:X` and `tangent:X` read it once

    def read(self, keys):
        tangent_keys = sorted(k for k in keys if attribute_kind(k) == "tangent")
        values = {key: self.read_key(key) for key in sorted(set(keys) - set(tangent_keys))}
        # Tangents last, all at once: a disposable mesh is rebuilt as triangles for them.
        values.update(self.tangents(tangent_keys))
        return {key: self.checked(key, values[key]) for key in sorted(keys)}

    def checked(self, key, values):
        """(T, 3, k) float32 values of `key`: zeros where the mesh has none, 0 for
        non-finite ones (with a warning)."""
        if values is None:
            values = np.zeros((self.count, 3, attribute_width(key)), np.float32)
        values = np.ascontiguousarray(values, np.float32)
        if not np.isfinite(values).all():
            self.report.warn(f"mesh '{self.name}' has non-finite values (NaN or inf) in "
                             f"'{key}': 0 is used there")
            values = np.nan_to_num(values, nan=0.0, posinf=0.0, neginf=0.0)
        return values

    def missing(self, what, used_instead="zeros are used"):
        self.report.warn(f"mesh '{self.name}' has no {what}, which its material reads: "
                         f"{used_instead}")

    def read_key(self, key):
        kind, name = attribute_kind(key), key.partition(":")[2]
        if kind == "uv":
            return self.uv(name)
        if kind == "color":
            return self.colour(name)
        if kind == "attribute":
            return self.attribute(name)
        positions = self.local["positions"]
        if kind == "generated":
            positions = generated_coordinates(positions, self.mesh.texspace_location,
                                              self.mesh.texspace_size)
        return np.take(positions.astype(np.float32), self.local["faces"], axis=0)

    def uv_name(self, name):
        if name:
            return name if self.mesh.uv_layers.get(name) is not None else None
        return active_render_uv(self.mesh)

    def uv(self, name):
        layer_name = self.uv_name(name)
        if layer_name is None:
            self.missing(f"UV map '{name}'" if name else "UV map")
            return None
        if layer_name not in self.uv_corners:
            values = np.empty(len(self.mesh.loops) * 2, np.float32)
            self.mesh.uv_layers[layer_name].uv.foreach_get("vector", values)
            self.uv_corners[layer_name] = corner_gather(values.reshape(-1, 2), self.local,
                                                        "CORNER")
        return self.uv_corners[layer_name]

    def colour(self, name):
        name = name or active_render_colour(self.mesh)
        attribute = self.mesh.color_attributes.get(name) if name else None
        values = read_attribute_values(self.mesh, attribute) if attribute else None
        if values is None:
            self.missing(f"colour attribute '{name}'" if name else "colour attribute",
                         "black with alpha 0 is used, as in Cycles")
            return None
        return corner_gather(values, self.local, attribute.domain)

    def attribute(self, name):
        attribute = self.mesh.attributes.get(name)
        values = read_attribute_values(self.mesh, attribute) if attribute else None
        if values is None:
            if attribute is not None:
                self.report.warn(f"attribute '{name}' of mesh '{self.name}' is a "
                                 f"{attribute.data_type} on the {attribute.domain} domain, "
                                 "which the Attribute node does not read in Lumina: zeros "
                                 "are used")
            else:
                self.missing(f"attribute '{name}'")
            return None
        domain = "POINT" if attribute.domain == "EDGE" else attribute.domain
        return corner_gather(as_rgba(values), self.local, domain)

    def tangents(self, keys):
        """{tangent key: (T, 3, 4) or None}: MikkTSpace over the mesh's triangles as Cycles
        computes it (triangle_tangents, in one scratch mesh for every UV map, whose UVs are
        read first: the scratch may be this mesh itself); without one, mesh.calc_tangents
        over the faces (quads differ from Cycles), and where Blender refuses that
        (n-gons), per-triangle UV gradients."""
        layers = {}  # key -> its UV map
        for key in keys:
            name = key.partition(":")[2]
            layers[key] = self.uv_name(name)
            if layers[key] is None:
                self.missing(f"UV map '{name}'" if name else "UV map",
                             "the normal map has no tangents and zeros are used")
        maps = sorted({layer for layer in layers.values() if layer is not None})
        per_map = None
        if maps and self.scratch is not None:
            uvs = {layer: self.uv(layer) for layer in maps}
            with self.scratch() as scratch:
                if scratch is not None:
                    per_map = triangle_tangents(scratch, self.local, uvs)
        if per_map is None:
            per_map = {layer: self.face_tangents(layer) for layer in maps}
        return {key: per_map.get(layer) for key, layer in layers.items()}

    def face_tangents(self, layer_name):
        """MikkTSpace over the mesh's own faces, or UV gradients where it has n-gons."""
        mesh = self.mesh
        try:
            mesh.calc_tangents(uvmap=layer_name)
        except RuntimeError:
            self.report.warn(f"mesh '{self.name}' has faces of more than four corners, "
                             "where Blender computes no MikkTSpace tangents: tangents from "
                             "each triangle's UVs are used; add a Triangulate modifier for "
                             "Cycles' exact tangents")
            return self.uv_gradient_tangents(layer_name)
        loops = len(mesh.loops)
        tangent = np.empty(loops * 3, np.float32)
        sign = np.empty(loops, np.float32)
        mesh.loops.foreach_get("tangent", tangent)
        mesh.loops.foreach_get("bitangent_sign", sign)
        mesh.free_tangents()
        per_loop = np.concatenate([tangent.reshape(-1, 3), sign[:, None]], axis=1)
        return corner_gather(per_loop, self.local, "CORNER")

    def uv_gradient_tangents(self, layer_name):
        local = self.local
        corners = np.take(local["positions"], local["faces"], axis=0)
        normals = corner_normals_of(local)
        return uv_tangents(corners, self.uv(layer_name), normals)


def corner_normals_of(local):
    """(T, 3, 3) object-space corner normals of read_mesh_triangles' arrays (the face
    normal where the mesh is flat)."""
    normals = local["normals"]
    if normals is None:
        return flat_corner_normals(local["positions"], local["faces"])
    if normals[0] == "vertex":
        return np.take(normals[1], local["faces"], axis=0)
    return normals[1]


def generated_coordinates(positions, texspace_location, texspace_size):
    """Blender's generated coordinates: the object-space position mapped by the texture
    space, (p - location) / (2 size) + 1/2 (Cycles' blender/mesh.cpp mesh_texture_space;
    a zero size maps that axis to 1/2)."""
    location = np.asarray(tuple(texspace_location), np.float64)
    size = np.asarray(tuple(texspace_size), np.float64)
    scale = np.where(size != 0.0, 0.5 / np.where(size != 0.0, size, 1.0), 0.0)
    return (positions - location) * scale + 0.5


def read_corner_attributes(mesh, local, keys, report, name, owner=None, disposable=False):
    """{key: (T, 3, k) float32} of an evaluated mesh for the keys its materials read.
    Tangents are Cycles' (MikkTSpace over the triangles) when there is a mesh to build the
    triangles in: `mesh` itself when `disposable` (a to_mesh() copy nothing reads after),
    else a to_mesh() copy of the evaluated object `owner`."""
    scratch = triangle_mesh_scratch(mesh, owner, disposable)
    return CornerAttributeReader(mesh, local, report, name, scratch).read(keys)


def triangle_mesh_scratch(mesh, owner, disposable):
    """A context manager giving a Mesh that may be rebuilt (never one of bpy.data, which a
    render thread must not change), None inside it where to_mesh() refuses; or None when
    there can be none."""
    @contextmanager
    def scratch():
        if disposable:
            yield mesh
            return
        try:
            copy = owner.to_mesh()
        except RuntimeError:  # no mesh of this object: the faces are used, as without one
            yield None
            return
        try:
            yield copy
        finally:
            owner.to_mesh_clear()
    return scratch if disposable or owner is not None else None


SCRATCH_UV = "Lumina tangents"


def set_custom_normals(scratch, normals):
    """The flat (3C,) float32 corner normals as the scratch mesh's free custom normals.
    Blender 5.0 stores them as a float "custom_normal" corner attribute (has_custom_normals
    turns true); Blender 4.2 keeps that as a plain attribute and encodes custom normals
    per corner fan instead (normals_split_custom_set), which needs the mesh's edges."""
    attribute = scratch.attributes.new("custom_normal", "FLOAT_VECTOR", "CORNER")
    attribute.data.foreach_set("vector", normals)
    if not scratch.has_custom_normals:
        scratch.attributes.remove(attribute)
        scratch.update(calc_edges=True)
        scratch.normals_split_custom_set(normals.reshape(-1, 3))


def triangle_tangents(scratch, local, uvs):
    """{UV map: (T, 3, 4) MikkTSpace tangents and bitangent signs} of read_mesh_triangles'
    triangles as Cycles computes them (intern/cycles/scene/mesh.cpp mikk_compute_tangents:
    three corners a face, the triangles' own UVs, and the normals Cycles shades with,
    corner or vertex normals where smooth, the triangle's where flat), for each map's
    (T, 3, 2) corner UVs in `uvs`: `scratch` is rebuilt once as those triangles, the
    normals set as free custom normals, and Blender's calc_tangents runs on it once per
    map (on faces of four or more corners it would run MikkTSpace on the faces)."""
    positions, faces = local["positions"], local["faces"]
    nt = len(faces)
    scratch.clear_geometry()
    scratch.vertices.add(len(positions))
    scratch.loops.add(3 * nt)
    scratch.polygons.add(nt)
    scratch.vertices.foreach_set("co", positions.astype(np.float32).ravel())
    scratch.loops.foreach_set("vertex_index", faces.astype(np.int32).ravel())
    scratch.polygons.foreach_set("loop_start", np.arange(0, 3 * nt, 3, dtype=np.int32))
    # No edges: MikkTSpace reads corners only (measured on 1M triangles, update(calc_edges)
    # would add 1.8 s; only Blender 4.2 needs them, set_custom_normals). The attribute
    # added last keeps its RNA pointer valid.
    set_custom_normals(scratch, corner_normals_of(local).astype(np.float32).ravel())
    scratch.uv_layers.new(name=SCRATCH_UV)
    out = {}
    for name, uv in uvs.items():
        scratch.uv_layers[SCRATCH_UV].uv.foreach_set(
            "vector", np.ascontiguousarray(uv, np.float32).ravel())
        scratch.calc_tangents(uvmap=SCRATCH_UV)
        tangent = np.empty(9 * nt, np.float32)
        sign = np.empty(3 * nt, np.float32)
        scratch.loops.foreach_get("tangent", tangent)
        scratch.loops.foreach_get("bitangent_sign", sign)
        scratch.free_tangents()
        out[name] = np.concatenate([tangent.reshape(nt, 3, 3), sign.reshape(nt, 3, 1)],
                                   axis=2)
    return out
