"""Meshes, their instances and analytic spheres -> the scene's triangles and Spheres.

Meshes are read with bulk `foreach_get` into numpy (never a Python loop over vertices or
faces), once per distinct evaluated mesh, and placed by each instance's world matrix
(tracer/geometry.py).
"""

from operator import itemgetter

import numpy as np

from ..tracer import embree_native
from ..tracer.geometry import merge_corner_attributes, merge_instances, valid_triangles
from ..tracer.scene import (
    VISIBLE_ALL,
    VISIBLE_CAMERA,
    VISIBLE_SHADOW,
    Instances,
    Prototype,
    Spheres,
    determinant3,
)
from .attributes import attributes_read_by, read_corner_attributes, reads_object_space
from .materials import DEFAULT_MATERIAL, read_material


def ray_visibility(instance):
    """VISIBLE_* bits of an object instance: its object's visible_camera / visible_shadow,
    and an instance's also its instancer's, as Cycles combines them (blender/object.cpp:
    visibility &= object_ray_visibility(b_parent))."""
    def bits(obj):
        return ((VISIBLE_CAMERA if getattr(obj, "visible_camera", True) else 0)
                | (VISIBLE_SHADOW if getattr(obj, "visible_shadow", True) else 0))

    visibility = bits(instance.object)
    parent = instance.parent if instance.is_instance else None
    if parent is not None:
        visibility &= bits(parent)
    return visibility


def is_analytic_sphere(obj):
    """A mesh marked object.lumina.primitive = 'SPHERE', or an Empty displayed as a sphere."""
    if obj.type == "EMPTY":
        return obj.empty_display_type == "SPHERE"
    # Read from the original: touching a PointerProperty of an evaluated copy makes Blender
    # allocate ID properties on the copy that are never freed.
    settings = getattr(obj.original, "lumina", None)
    return obj.type == "MESH" and settings is not None and settings.primitive == "SPHERE"


def sphere_matrix(obj, matrix):
    """Object-to-world matrix of the unit sphere an object stands for: the sphere fitted to a
    mesh's local bounding box (its centre, and the largest half extent as the radius), or an
    Empty's display size; then the instance's world matrix (which may make it an ellipsoid)."""
    if obj.type == "EMPTY":
        centre, radius = np.zeros(3), float(obj.empty_display_size)
    else:
        corners = np.array([tuple(c) for c in obj.bound_box], np.float64)
        low, high = corners.min(axis=0), corners.max(axis=0)
        centre, radius = (low + high) / 2.0, float((high - low).max() / 2.0)
    local = np.diag([radius, radius, radius, 1.0])
    local[:3, 3] = centre
    return matrix @ local


# The flatten-or-instance rule (docs/instancing.md, measured by scripts/bench_instancing.py):
# a mesh placed by at least INSTANCE_MIN_COPIES instances whose copies hold at least
# INSTANCE_MIN_TRIANGLES triangles together is traced as one prototype BVH under
# instances; every other mesh is flattened into the world-space triangles, which trace
# faster per ray (one BVH walk, no top level). Measured: a flattened triangle costs about
# 180 bytes and 4.5-10 us of build; with Embree's own instancing (embree_native.py) an
# instanced 1280x720 frame costs about 0.4 s more than its flattened twin, the build of
# about 2^16-2^17 triangles, so 2^17. Lumina's own walk (the fallback where libembree4
# cannot be loaded) costs 1.5-7 s more, which balances at 2^20: WALK_TRIANGLES_FACTOR.
INSTANCE_MIN_COPIES = 2
INSTANCE_MIN_TRIANGLES = 1 << 17
WALK_TRIANGLES_FACTOR = 8


def instances_pay(copies, triangles, native=None):
    """Whether `copies` instances of a mesh of `triangles` (valid) triangles are traced
    as instances rather than flattened (the rule above). native: whether Embree's own
    instancing traces them (default: whether its library loads in this process)."""
    if native is None:
        native = embree_native.native_library() is not None
    least = INSTANCE_MIN_TRIANGLES * (1 if native else WALK_TRIANGLES_FACTOR)
    return copies >= INSTANCE_MIN_COPIES and copies * triangles >= least


class MeshCollector:
    """Gathers every mesh instance (its object-space arrays, read once per distinct mesh,
    and its matrix) and the analytic spheres, with one global material table; then
    flattens the meshes that are cheaper flattened (arrays()) and instances the others
    (instanced()). instancing=False flattens everything (motion blur's time slices)."""

    def __init__(self, report, instancing=True, frame=None):
        self.report = report
        self.frame = frame  # the scene frame image sequences are read at
        self.instancing = instancing
        self.material_rows = [dict(DEFAULT_MATERIAL)]
        self.material_index = {}
        self._mesh_cache = {}
        self._entries = []  # mesh_entry results, one per (object, mesh, instancer)
        self._placed = []  # per mesh instance (placement): its entry's index
        self._object_of = []  # per placement: its object id
        self._matrices = []  # per placement: 4x4 float64, or matrix_world's bytes
        self._array_matrices = 0  # how many of them are arrays (add), not bytes
        self._parts = None
        self._split = None
        # id(object-space arrays) -> (those arrays, their Prototype): a viewport's cache
        # keeps them across exports, so an unchanged mesh keeps its prototype (and BVH).
        self.prototype_cache = {}
        self.sphere_parts = []
        self.object_names = []
        self.object_visibility = []  # VISIBLE_* bits, one per object name
        # What names each object's instance across evaluations (export/motion.py
        # instance_key), one per object name; None where the caller gave none.
        self.object_keys = []
        # Surface attributes: what each material reads, the arrays read per mesh and key
        # set, whether some material needs object space, the object matrices of spheres
        # (meshes' are their placements' matrices).
        self.attribute_reads = {}
        self._attribute_cache = {}
        self.object_space = False
        self._sphere_matrices = {}

    def visibility(self):
        """(O,) uint8 visibility bits per object, or None when every object is visible."""
        bits = np.array(self.object_visibility, np.uint8)
        return None if (bits == VISIBLE_ALL).all() else bits

    def add_sphere(self, obj, matrix, visibility=VISIBLE_ALL, key=None):
        m = sphere_matrix(obj, matrix)
        if not np.isfinite(m).all() or abs(np.linalg.det(m[:3, :3])) < 1e-300:
            self.report.warn(f"sphere '{obj.name}' has a zero scale or size and is not "
                             "rendered; give it a non-zero scale")
            return
        slots = [slot.material for slot in getattr(obj, "material_slots", [])]
        material = self._material_row(slots[0]) if slots else 0
        self.sphere_parts.append((m, material, len(self.object_names), obj.name))
        self.warn_sphere_attributes(obj, slots[:1])
        self._sphere_matrices[len(self.object_names)] = np.asarray(matrix, np.float64)
        self.object_names.append(obj.name)
        self.object_visibility.append(visibility)
        self.object_keys.append(key)

    def spheres(self):
        if not self.sphere_parts:
            return Spheres.empty()
        matrices, materials, ids, names = zip(*self.sphere_parts)
        return Spheres(np.array(matrices), np.array(materials, np.int32),
                       np.array(ids, np.int32), list(names))

    def add(self, obj, matrix, is_instance=False, visibility=VISIBLE_ALL, key=None):
        """One instance of a mesh-like object at a 4x4 world matrix."""
        entry = self.mesh_entry(obj, visibility)
        if entry is not None:
            self._array_matrices += 1
            self.place(entry, np.asarray(matrix, np.float64), key)

    def mesh_entry(self, obj, visibility=VISIBLE_ALL):
        """What every instance of this object shares: (object-space arrays, slot material
        rows, name, visibility bits, entry index), or None when it has no triangles. The
        walk asks once per distinct (object, mesh, instancer), not once per instance."""
        mesh, temporary = self._mesh_of(obj)
        if mesh is None:
            return None
        try:
            local = self.object_space_arrays(obj, mesh, temporary)
            # Before a temporary mesh is cleared: a slotless text or curve reads its
            # materials from it (read after to_mesh_clear, it raised ReferenceError).
            slots = self._slot_materials(obj, mesh) if local is not None else None
            if local is not None:
                local = self.with_corner_attributes(obj, mesh, local, temporary)
        finally:
            if temporary:
                obj.to_mesh_clear()
        if local is None:
            return None
        self._entries.append((local, slots, obj.name, visibility, len(self._entries)))
        return self._entries[-1]

    def place(self, entry, matrix, key=None):
        """An instance of a mesh_entry at `matrix`: a 4x4 array, or the bytes of a float32
        matrix_world (scene.matrix_bytes(instance.matrix_world), row-major: the cheapest
        read of a matrix, converted for all instances at once). Kept to a few appends:
        a scatter calls it 100 000 times."""
        self.place_all([entry], [matrix], [key])

    def place_all(self, entries, matrices, keys=None):
        """place() of many instances, in order: a few list operations per run of instances
        instead of six appends each (the walk hands its runs of mesh instances here)."""
        base = len(self.object_names)
        # map(itemgetter) takes a field of 100 000 entries in C (a list comprehension
        # runs Python bytecode per entry).
        self._placed.extend(map(itemgetter(4), entries))
        self._object_of.extend(range(base, base + len(entries)))
        self._matrices.extend(matrices)
        self.object_names.extend(map(itemgetter(2), entries))
        self.object_visibility.extend(map(itemgetter(3), entries))
        self.object_keys.extend(keys if keys is not None else [None] * len(entries))

    def matrices(self, rows=None):
        """(P, 4, 4) float64 matrices of the placements (or of placements `rows`)."""
        if not self._matrices or (rows is not None and len(rows) == 0):
            return np.zeros((0, 4, 4))
        if not self._array_matrices:  # all bytes: one conversion
            joined = np.frombuffer(b"".join(self._matrices), np.float32).reshape(-1, 4, 4)
            return (joined if rows is None else joined[rows]).astype(np.float64)
        picked = self._matrices if rows is None else [self._matrices[i] for i in rows]
        return np.array([np.frombuffer(m, np.float32).reshape(4, 4) if isinstance(m, bytes)
                         else m for m in picked], np.float64).reshape(-1, 4, 4)

    def parts_of(self, rows):
        """(object-space arrays, matrix, slot rows, object id) of placements `rows`, as
        geometry.merge_instances takes them."""
        m = self.matrices(rows)
        entries, placed, object_of = self._entries, self._placed, self._object_of
        return [(entries[placed[i]][0], m[k], entries[placed[i]][1], object_of[i])
                for k, i in enumerate(rows)]

    @property
    def parts(self):
        """Every mesh instance as parts_of gives them (motion blur, the viewport's cache)."""
        if self._parts is None or len(self._parts) != len(self._placed):
            self._parts = self.parts_of(range(len(self._placed)))
        return self._parts

    def _mesh_of(self, obj):
        if obj.type == "MESH":
            return obj.data, False
        try:
            return obj.to_mesh(), True
        except RuntimeError:
            return None, False

    def object_space_arrays(self, obj, mesh, temporary):
        """Object-space triangles of `obj`'s evaluated mesh, read once per distinct mesh
        datablock (a viewport's cache keeps them across exports instead)."""
        key = None if temporary else mesh.as_pointer()
        if key in self._mesh_cache:
            return self._mesh_cache[key]
        arrays = read_mesh_triangles(mesh)
        if key is not None:
            self._mesh_cache[key] = arrays
        return arrays

    def _slot_materials(self, obj, mesh):
        """Global material rows of the object's slots (slot order = mesh material index)."""
        materials = slot_materials(obj, mesh)
        return np.array([self._material_row(m) for m in materials] or [0], np.int32)

    # --- surface attributes (export/attributes.py) --------------------------------------

    def warn_sphere_attributes(self, obj, materials):
        """Analytic spheres have UVs, tangents and texture-space coordinates (the UV
        sphere's) but no colour or mesh attributes."""
        keys = self.attribute_keys(materials)
        mesh_only = sorted(k for k in keys if k.startswith(("color:", "attribute:")))
        if mesh_only:
            self.report.warn(f"sphere '{obj.name}' is an analytic sphere, whose material "
                             f"reads {', '.join(mesh_only)}: spheres have no colour or mesh "
                             "attributes, zeros are used")

    def attribute_keys(self, materials):
        """The corner attribute keys some of these materials read (read once per material
        and export), and whether one needs object space (SceneData.object_matrices)."""
        keys = set()
        for material in materials:
            if material is None:
                continue
            pointer = material.original.as_pointer()
            if pointer not in self.attribute_reads:
                self.attribute_reads[pointer] = (attributes_read_by(material),
                                                 reads_object_space(material))
            read, object_space = self.attribute_reads[pointer]
            keys |= read
            self.object_space |= object_space
        return frozenset(keys)

    def with_corner_attributes(self, obj, mesh, local, temporary):
        """The object-space arrays with local["attributes"]: the corner attributes its
        materials read (the same arrays when they read none)."""
        keys = self.attribute_keys(slot_materials(obj, mesh))
        if not keys:
            return local
        return self.corner_attribute_arrays(obj, mesh, local, keys, temporary)

    def corner_attribute_arrays(self, obj, mesh, local, keys, temporary):
        """local with its "attributes", read once per mesh and key set in an export (a
        viewport's cache keeps them across exports instead)."""
        key = (id(local), keys)
        if key not in self._attribute_cache:
            attributes = read_corner_attributes(mesh, local, keys, self.report, obj.name,
                                                owner=obj, disposable=temporary)
            self._attribute_cache[key] = dict(local, attributes=attributes)
        return self._attribute_cache[key]

    def object_matrices(self):
        """(O, 4, 4) object-to-world matrices per object id (placements' and spheres'), or
        None when no material reads object space."""
        if not self.object_space or not self.object_names:
            return None
        out = np.tile(np.eye(4), (len(self.object_names), 1, 1))
        if self._placed:
            out[np.array(self._object_of, np.int64)] = self.matrices()
        for object_id, matrix in self._sphere_matrices.items():
            out[object_id] = matrix
        return out

    def corner_attributes(self):
        """SceneData.corner_attributes of the flattened placements (tracer/geometry.py's
        merge_corner_attributes, in arrays()' face order)."""
        return merge_corner_attributes(self.parts_of(self.split()[0]))

    def _material_row(self, material):
        if material is None:
            return 0
        key = material.original.as_pointer()
        if key not in self.material_index:
            params = self.material_parameters(material)
            self.material_index[key] = len(self.material_rows)
            self.material_rows.append(params)
        return self.material_index[key]

    def material_parameters(self, material):
        """A material's parameters (a viewport's cache keeps them across exports instead)."""
        return read_material(material, self.report, self.frame)

    def split(self):
        """(flattened placements, instanced placements, each placement's mesh group, each
        group's object-space arrays and name): placements grouped by their object-space
        arrays (one group per distinct evaluated mesh), each group flattened or instanced
        by instances_pay."""
        if self._split is None or self._split[1] != len(self._placed):
            group_of, locals_, names, entry_group = {}, [], [], []
            for local, _, name, _, _ in self._entries:
                g = group_of.get(id(local))
                if g is None:
                    g = group_of[id(local)] = len(locals_)
                    locals_.append(local)
                    names.append(name)
                entry_group.append(g)
            group = np.array(entry_group, np.int64)[np.array(self._placed, np.int64)] \
                if self._placed else np.zeros(0, np.int64)
            copies = np.bincount(group, minlength=len(locals_))
            native = embree_native.native_library() is not None
            pays = np.array([self.instancing and instances_pay(
                int(c), int(np.count_nonzero(local["valid"])), native)
                for c, local in zip(copies, locals_)], bool).reshape(-1)
            instanced = pays[group] if len(group) else np.zeros(0, bool)
            self._split = ((np.flatnonzero(~instanced), np.flatnonzero(instanced), group,
                            locals_, names), len(self._placed))
        return self._split[0]

    def arrays(self):
        """The flattened mesh instances in world space, without degenerate triangles
        (tracer/geometry.py's merge_instances)."""
        flat = self.split()[0]
        *arrays, dropped = merge_instances(self.parts_of(flat))
        if dropped:
            self.report.warn(f"{dropped} degenerate triangles (zero area or non-finite "
                             "vertices) were dropped")
        return tuple(arrays)

    def instanced(self):
        """(prototypes, Instances) of the instanced meshes (tracer/scene.py)."""
        _, rows, group, locals_, names = self.split()
        if not len(rows):
            return [], Instances.empty()
        groups, kinds = np.unique(group[rows], return_inverse=True)
        prototypes = [self.prototype(locals_[g], names[g]) for g in groups]
        m = self.matrices(rows)
        with np.errstate(invalid="ignore", over="ignore"):
            usable = np.isfinite(m).all(axis=(1, 2)) & (np.abs(determinant3(m)) > 1e-300)
        if not usable.all():
            lost = int(sum(len(prototypes[k].faces) for k in kinds[~usable]))
            self.report.warn(f"{lost} degenerate triangles (zero area or non-finite "
                             "vertices) were dropped: instances with a zero scale")
        rows, kinds, m = rows[usable], kinds[usable], m[usable]
        why = embree_native.native_unavailable()
        if why is not None and len(rows):
            self.report.warn(f"Embree's own instancing is not available ({why}): {len(rows)} "
                             "instances are traced by Lumina's two-level walk instead, which "
                             "is slower; reinstalling the extension restores its embreex")
        slot_rows = slot_table([e[1] for e in self._entries])
        placed = np.array(self._placed, np.int64)[rows]
        object_id = np.array(self._object_of, np.int32)[rows]
        return prototypes, Instances(m, kinds.astype(np.int32), object_id,
                                     placed.astype(np.int32), slot_rows)

    def prototype(self, local, name):
        """The Prototype of object-space arrays, made once per arrays (prototype_cache)."""
        cached = self.prototype_cache.get(id(local))
        if cached is None or cached[0] is not local:
            cached = (local, prototype_of(local, name))
            self.prototype_cache[id(local)] = cached
        return cached[1]


def prototype_of(local, name):
    """A Prototype of read_mesh_triangles' arrays: its valid triangles, material slots and
    object-space corner normals (vertex normals gathered to corners)."""
    keep = local["valid"]
    faces = local["faces"][keep]
    normals, corners = local["normals"], None
    if normals is not None:
        kind, values = normals
        corners = np.take(values, faces, axis=0) if kind == "vertex" else values[keep]
    positions = np.where(np.isfinite(local["positions"]), local["positions"], 0.0)
    attributes = {key: values[keep] for key, values in local.get("attributes", {}).items()}
    return Prototype(positions, faces, face_slot=local["material_index"][keep],
                     corner_normals=corners, name=name, corner_attributes=attributes)


def slot_table(slot_rows):
    """(K, S) int32 slot-material rows (one per mesh entry), each padded with its last
    material so a slot past a row's end clamps as flattening does."""
    width = max(len(t) for t in slot_rows)
    return np.array([np.concatenate([t, np.full(width - len(t), t[-1])]) for t in slot_rows],
                    np.int32).reshape(-1, width)


def slot_materials(obj, mesh):
    """The materials of an object's slots (slot order = mesh material index), or its
    mesh's without slots."""
    return [slot.material for slot in obj.material_slots] or list(mesh.materials)


def read_mesh_triangles(mesh):
    """Object-space positions, triangles, material indices, validity and shading normals of
    an evaluated mesh, by bulk foreach_get.

    The slow per-triangle foreach_get calls are avoided where an attribute holds the same
    data (measured on a 1M-triangle mesh: loop_triangles 'vertices' 0.18 s, 'material_index'
    0.11 s, 'use_smooth' 0.08 s; the face attributes through loop_triangle_polygons: 1 ms).
    """
    nt = len(mesh.loop_triangles)
    if nt == 0:
        return None
    positions = read_attribute(mesh, "position", "vector", len(mesh.vertices), 3)
    loops = np.empty(nt * 3, np.int32)
    mesh.loop_triangles.foreach_get("loops", loops)
    corner_vert = read_attribute(mesh, ".corner_vert", "value", len(mesh.loops), 1, np.int32)
    if corner_vert is None:
        corner_vert = np.empty(len(mesh.loops), np.int32)
        mesh.loops.foreach_get("vertex_index", corner_vert)
    faces = corner_vert[loops].reshape(nt, 3)
    polygon = np.empty(nt, np.int32)
    mesh.loop_triangle_polygons.foreach_get("value", polygon)
    material_index = read_attribute(mesh, "material_index", "value", len(mesh.polygons), 1,
                                    np.int32)
    material_index = (material_index[polygon] if material_index is not None
                      else np.zeros(nt, np.int32))
    positions = positions.astype(np.float64)
    return {"positions": positions, "faces": faces, "material_index": material_index,
            "valid": valid_triangles(positions, faces),
            "normals": read_shading_normals(mesh, loops, nt),
            # corners (loop indices) and polygon: what corner attributes are gathered by
            # (export/attributes.py).
            "corners": loops.reshape(nt, 3), "polygon": polygon}


def read_attribute(mesh, name, field, count, width, dtype=np.float32):
    """A mesh attribute as a numpy array, or None where the mesh has no such attribute."""
    attribute = mesh.attributes.get(name)
    if attribute is None:
        return None
    values = np.empty(count * width, dtype)
    attribute.data.foreach_get(field, values)
    return values.reshape(count, width) if width > 1 else values


def read_shading_normals(mesh, loops, nt):
    """None for a flat mesh; ('vertex', (V, 3)) when smooth normals are per vertex; otherwise
    ('corner', (T, 3, 3)) from the corner normals (sharp edges, custom normals, mixed)."""
    domain = getattr(mesh, "normals_domain", "CORNER")
    if domain == "FACE":
        return None
    if domain == "POINT":
        normals = np.empty(len(mesh.vertices) * 3, np.float32)
        mesh.vertex_normals.foreach_get("vector", normals)
        return ("vertex", normals.reshape(-1, 3))
    per_loop = np.empty(len(mesh.loops) * 3, np.float32)
    mesh.corner_normals.foreach_get("vector", per_loop)
    return ("corner", per_loop.reshape(-1, 3)[loops].reshape(nt, 3, 3))
