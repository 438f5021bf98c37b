"""The viewport's export: an ExportCache kept between depsgraph updates that re-reads only
what the updates changed (docs/viewport.md). F12 renders use export_scene directly."""

import copy
import time

import numpy as np

from .attributes import attributes_read_by, reads_object_space
from .materials import read_material
from .meshes import MeshCollector, read_mesh_triangles
from .report import ExportReport
from .scene import gather_instances, scene_data
from .settings import export_settings
from .world import export_world

# ID types whose updates never change what Lumina exports (the view reads cameras itself).
VIEW_ONLY_IDS = {"CAMERA"}


GEOMETRY_IDS = {"MESH", "CURVE", "CURVES", "METABALL", "LATTICE", "POINTCLOUD", "VOLUME",
                "GREASEPENCIL", "GREASEPENCIL_V3", "ARMATURE"}


class SceneChanges:
    """What a list of depsgraph updates (DepsgraphUpdate: id, is_updated_geometry,
    is_updated_transform, is_updated_shading) asks the export to read again.

    walk: the instances are gathered again (a transform, visibility, a light, an object
    added or removed: anything but a material, the world or a camera); only the meshes of
    `objects` / `data` (original datablock addresses) whose geometry changed are read.
    materials: evaluated materials to read again (all of them with all_materials: a node
    group changed). world: the world (its colour or environment image; an image's update
    reads it again too).
    """

    def __init__(self):
        self.walk = False
        self.objects = set()
        self.data = set()
        self.materials = []
        self.all_materials = False
        self.world = False
        self.everything = False

    @classmethod
    def full(cls):
        changes = cls()
        changes.walk = changes.all_materials = changes.world = changes.everything = True
        return changes

    @classmethod
    def from_updates(cls, updates):
        changes = cls()
        for update in updates:
            changes.add(update)
        return changes

    def add(self, update):
        datablock = update.id
        kind = datablock.id_type
        if kind in VIEW_ONLY_IDS:
            return
        if kind == "OBJECT":
            if datablock.type == "CAMERA":
                return
            if update.is_updated_geometry:
                self.objects.add(datablock.original.as_pointer())
            # Shading alone is a material's change, which arrives as its own update.
            if update.is_updated_geometry or update.is_updated_transform or \
                    not update.is_updated_shading:
                self.walk = True
        elif kind == "MATERIAL":
            self.materials.append(datablock)
        elif kind == "NODETREE":
            # A material's or the world's own tree arrives with its owner's update; a node
            # group may be used by any material or the world.
            if not getattr(datablock, "is_embedded_data", False):
                self.all_materials = self.world = True
        elif kind in ("WORLD", "IMAGE"):
            # An image (reloaded, painted, another file) may be the world's environment, or
            # any material's texture (their programs hold its Texture: images.TEXTURES reads
            # it again only if its pixels changed).
            self.world = True
            self.all_materials = self.all_materials or kind == "IMAGE"
        elif kind in GEOMETRY_IDS:
            if update.is_updated_geometry:
                self.data.add(datablock.original.as_pointer())
                self.walk = True
        else:  # scene, collection, light, view layer...: instances, visibility, lights
            self.walk = True

    @property
    def nothing(self):
        return not (self.walk or self.materials or self.all_materials or self.world)

    def geometry_changed(self, obj):
        """True when an object's own geometry or its data's was updated."""
        if self.everything:
            return True
        if obj.original.as_pointer() in self.objects:
            return True
        data = getattr(obj.original, "data", None)
        return data is not None and data.as_pointer() in self.data

    def material_changed(self, key):
        return self.everything or self.all_materials or \
            any(m.original.as_pointer() == key for m in self.materials)


class CachedMeshCollector(MeshCollector):
    """A MeshCollector that takes object-space arrays and material parameters from an
    ExportCache, reading only those the SceneChanges name."""

    def __init__(self, report, cache, changes):
        super().__init__(report)
        self.cache = cache
        self.changes = changes
        self.used = set()  # cache keys read or reused in this walk
        self.used_attributes = set()  # attribute_arrays keys read or reused in this walk
        # Prototypes of the kept object-space arrays survive the walk: when only instance
        # matrices change, the SceneData's prototypes are the same objects (and so are
        # their BVHs, tracer/accel.py reuse).
        self.prototype_cache = cache.prototypes

    def _key(self, obj, mesh=None):
        if mesh is not None:
            return ("mesh", mesh.as_pointer())  # evaluated meshes are shared by instances
        return ("object", obj.original.as_pointer())  # a temporary to_mesh() result

    def _reusable(self, key, obj, stamp=None):
        entry = self.cache.meshes.get(key)
        if entry is None:
            return False
        if key in self.used:  # read in this walk already (a shared mesh, an instance)
            return True
        return not self.changes.geometry_changed(obj) and (stamp is None or
                                                           entry[0] == stamp)

    def object_space_arrays(self, obj, mesh, temporary):
        key = self._key(obj, None if temporary else mesh)
        # A cheap fingerprint: a change of topology the updates did not name still reads.
        stamp = (len(mesh.vertices), len(mesh.polygons))
        if not self._reusable(key, obj, stamp):
            self.cache.meshes[key] = (stamp, read_mesh_triangles(mesh))
            self.cache.mesh_reads += 1
        self.used.add(key)
        return self.cache.meshes[key][1]

    def material_parameters(self, material):
        return self.cache.material(material, self.report, self.changes)

    def corner_attribute_arrays(self, obj, mesh, local, keys, temporary):
        """Corner attributes kept across exports while the mesh's arrays (`local`) and the
        keys its materials read stay the same."""
        key = (self._key(obj, None if temporary else mesh), keys)
        entry = self.cache.attribute_arrays.get(key)
        if entry is None or entry[0] is not local:
            entry = (local, super().corner_attribute_arrays(obj, mesh, local, keys,
                                                             temporary))
            self.cache.attribute_arrays[key] = entry
        self.used_attributes.add(key)
        return entry[1]


def same_value(a, b):
    """Equality for the fields of MeshCollector parts: arrays by value, object-space
    arrays (dicts) by identity, tuples field by field."""
    if a is b:
        return True
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (isinstance(a, np.ndarray) and isinstance(b, np.ndarray)
                and a.shape == b.shape and a.dtype == b.dtype and np.array_equal(a, b))
    if isinstance(a, dict) or isinstance(b, dict):
        return False
    if isinstance(a, (tuple, list)) and isinstance(b, (tuple, list)):
        return len(a) == len(b) and all(same_value(x, y) for x, y in zip(a, b))
    return type(a) is type(b) and a == b


class ExportCache:
    """The viewport's export, kept between depsgraph updates.

    `sync(depsgraph, updates, camera)` gives the SceneData of the scene seen through
    `camera`, re-reading only what the updates changed: the meshes whose geometry changed
    (a moved object re-places its kept object-space arrays), the materials that changed,
    the world; a camera's update reads nothing. When no mesh moved or changed, the
    geometry arrays are the previous ones (the same objects), so the viewport keeps its
    BVH. mesh_reads / material_reads count the reads, for the tests.
    """

    def __init__(self):
        self.meshes = {}  # key -> ((vertices, polygons), object-space arrays)
        # (mesh key, attribute keys) -> (object-space arrays, the same with attributes)
        self.attribute_arrays = {}
        self._surface = ({}, None)  # (corner_attributes, object_matrices) of the parts
        self._attribute_reads = {}  # what each material read at the last walk
        self.prototypes = {}  # id(object-space arrays) -> (arrays, Prototype)
        self.materials = {}  # original material address -> parameters
        self.mesh_reads = 0
        self.material_reads = 0
        self.frame = None  # the scene frame of the latest sync (image sequences)
        # original material address -> the frame it was read at, for the materials whose
        # Image Texture nodes sample an image sequence (read again at another frame)
        self.sequence_frames = {}
        self.geometry_builds = 0
        self.data = None
        self.last_changes = None
        self._parts = None
        self._spheres = None
        self._names = None
        self._visibility = None  # MeshCollector.visibility() of the parts
        self._geometry = None  # (arrays(), spheres(), instanced()) of the parts above
        self._material_index = {}
        self._material_rows = []
        self._light_rows = []
        self._world = None

    def material(self, material, report, changes):
        """A material's parameters, read again only when `changes` names it (sync adds
        those that sample an image sequence read at another frame: sequences_to_read)."""
        key = material.original.as_pointer()
        if key not in self.materials or changes.material_changed(key):
            images = []
            self.materials[key] = read_material(material, report, self.frame, images)
            self.material_reads += 1
            if any(image is not None and image.source == "SEQUENCE" for image in images):
                self.sequence_frames[key] = self.frame
            else:
                self.sequence_frames.pop(key, None)
        return self.materials[key]

    def sequences_to_read(self, depsgraph, changes):
        """The evaluated materials sampling an image sequence that were read at another
        frame than this sync's: a frame change need not report them (Blender's depsgraph
        does only for image users with Auto Refresh)."""
        stale = {key for key, frame in self.sequence_frames.items() if frame != self.frame}
        stale -= {m.original.as_pointer() for m in changes.materials}  # reported already
        if not stale:
            return []
        return [d for d in depsgraph.ids
                if d.id_type == "MATERIAL" and d.original.as_pointer() in stale]

    def sync(self, depsgraph, camera, updates=None, report=None):
        """The SceneData after these updates (None: read everything)."""
        report = report or ExportReport()
        start = time.perf_counter()
        if updates is None or self.data is None:
            changes = SceneChanges.full()
        else:
            changes = SceneChanges.from_updates(updates)
        self.last_changes = changes
        scene = depsgraph.scene
        self.frame = scene.frame_current  # image sequences' frame
        if not changes.all_materials:
            changes.materials.extend(self.sequences_to_read(depsgraph, changes))
        if not changes.walk and self.attribute_reads_changed(depsgraph, changes):
            changes.walk = True  # its meshes export other corner attributes now
        if changes.walk:
            self._walk(depsgraph, changes, report)
        elif changes.materials or changes.all_materials:
            self._read_materials(depsgraph, changes, report)
        if changes.world or self._world is None:
            self._world = export_world(scene.world, report)
        if changes.nothing and self.data is not None:
            self.update_settings(scene)
            self.data = self._with(camera=camera)
        else:
            vertices_etc, spheres, instanced = self._geometry
            self.data = scene_data(scene, camera, vertices_etc, spheres, self._names,
                                   self._material_rows, self._light_rows, report,
                                   world=self._world, visibility=self._visibility,
                                   surface=self._surface, instanced=instanced)
        report.seconds = time.perf_counter() - start
        return self.data

    def update_settings(self, scene):
        """The SceneData with the scene's current settings (edits of scene.lumina reach no
        depsgraph update; the viewport compares them at each draw)."""
        settings = export_settings(scene)
        if self.data is not None and settings != self.data.settings:
            self.data = self._with(settings=settings)
        return self.data

    def _with(self, **fields):
        data = copy.copy(self.data)
        for name, value in fields.items():
            setattr(data, name, value)
        return data

    def _walk(self, depsgraph, changes, report):
        collector = CachedMeshCollector(report, self, changes)
        self._light_rows = gather_instances(depsgraph, collector, report,
                                            honour_hide_render=False)
        self.meshes = {key: self.meshes[key] for key in collector.used}
        self.attribute_arrays = {key: self.attribute_arrays[key]
                                 for key in collector.used_attributes}
        self._attribute_reads = collector.attribute_reads
        # A prototype is made of the arrays with attributes where a material reads some.
        kept = ({id(entry[1]) for entry in self.meshes.values()}
                | {id(entry[1]) for entry in self.attribute_arrays.values()})
        for stale in [k for k in self.prototypes if k not in kept]:
            del self.prototypes[stale]  # in place: the collector holds this dict
        unchanged = (self._geometry is not None
                     and same_value(collector.parts, self._parts)
                     and collector.object_space == (self._surface[1] is not None)
                     and same_value(collector.sphere_parts, self._spheres)
                     and collector.object_names == self._names
                     and same_value(collector.visibility(), self._visibility))
        if not unchanged:
            self._geometry = (collector.arrays(), collector.spheres(), collector.instanced())
            self._surface = (collector.corner_attributes(), collector.object_matrices())
            self._parts, self._spheres = collector.parts, collector.sphere_parts
            self._names = list(collector.object_names)
            self._visibility = collector.visibility()
            self.geometry_builds += 1
        self._material_index = collector.material_index
        self._material_rows = collector.material_rows
        self.materials = {key: self.materials[key] for key in self._material_index}
        self.sequence_frames = {key: frame for key, frame in self.sequence_frames.items()
                                if key in self.materials}

    def attribute_reads_changed(self, depsgraph, changes):
        """Whether a changed material reads other corner attributes (or object space) than
        at the last walk (export/attributes.py)."""
        if changes.all_materials:
            materials = [d for d in depsgraph.ids if d.id_type == "MATERIAL"]
        else:
            materials = changes.materials
        for material in materials:
            before = self._attribute_reads.get(material.original.as_pointer())
            if before is not None and before != (attributes_read_by(material),
                                                 reads_object_space(material)):
                return True
        return False

    def _read_materials(self, depsgraph, changes, report):
        """Materials changed and nothing else: their rows are read again in place (the
        geometry's material indices stay valid)."""
        if changes.all_materials:
            materials = [d for d in depsgraph.ids if d.id_type == "MATERIAL"]
        else:
            materials = changes.materials
        rows = list(self._material_rows)
        for material in materials:
            row = self._material_index.get(material.original.as_pointer())
            if row is not None:
                rows[row] = self.material(material, report, changes)
        self._material_rows = rows
