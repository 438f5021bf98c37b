"""Blender depsgraph -> SceneData: the only tracer-side module that reads Blender data.

Meshes are read with bulk `foreach_get` into numpy (never a Python loop over vertices or
faces), once per distinct evaluated mesh, and placed by each instance's world matrix.
It uses only the objects it is handed, so it does not import bpy itself.
"""

import copy
import math
import time

import numpy as np

from .camera import camera_zoom_factor, view_plane, window_camera
from .materials import DEFAULT_MATERIAL, material_parameters, uses_nodes
from .scene import (LIGHT_POINT, LIGHT_SPOT, LIGHT_SUN, Camera, Lights, Materials, SceneData,
                    Settings, Spheres)

class ExportReport:
    """Warnings collected during export, each reported once to the user."""

    def __init__(self):
        self.warnings = []
        self.seconds = 0.0

    def warn(self, message):
        if message not in self.warnings:
            self.warnings.append(message)


def export_scene(depsgraph, report=None, skip=None):
    """Read the evaluated depsgraph into a SceneData (without the objects `skip(obj)`
    names, when given)."""
    report = report or ExportReport()
    start = time.perf_counter()
    scene = depsgraph.scene
    camera = export_camera(scene, depsgraph)
    geometry = MeshCollector(report)
    light_rows = gather_instances(depsgraph, geometry, report, skip=skip)
    data = scene_data(scene, camera, geometry.arrays(), geometry.spheres(),
                      geometry.object_names, geometry.material_rows, light_rows, report)
    report.seconds = time.perf_counter() - start
    return data


def gather_instances(depsgraph, geometry, report, honour_hide_render=True, skip=None):
    """Hand every visible mesh-like instance and sphere to `geometry` (a MeshCollector);
    return the light rows. The viewport shows what its own visibility shows, as Cycles does,
    so it passes honour_hide_render=False."""
    light_rows = []
    for instance in depsgraph.object_instances:
        obj = instance.object
        # Instances render even where their source object is hidden (a geometry-nodes or
        # collection source is usually hidden), as in Cycles: what hides them is their
        # instancer's hide_render.
        owner = instance.parent if instance.is_instance and instance.parent else obj
        hidden = honour_hide_render and owner.original.hide_render
        if hidden or not instance.show_self or (skip is not None and skip(obj)):
            continue
        matrix = np.array(instance.matrix_world, dtype=np.float64)
        if is_analytic_sphere(obj):
            geometry.add_sphere(obj, matrix)
        elif obj.type == "MESH":
            # Curves, surfaces, text and metaballs arrive twice: as their own object (curve
            # data) and as a MESH instance of their evaluated geometry, the one rendered
            # (Cycles too renders only Mesh data: blender/object.cpp, object_is_geometry).
            geometry.add(obj, matrix, instance.is_instance)
        elif obj.type == "LIGHT":
            row = export_light(obj.data, matrix, report)
            if row is not None:
                light_rows.append(row)
    return light_rows


def scene_data(scene, camera, arrays, spheres, object_names, material_rows, light_rows,
               report, world=None):
    """The SceneData of gathered geometry (MeshCollector.arrays()), materials and lights."""
    vertices, faces, face_material, corner_normals, face_object = arrays
    data = SceneData(
        vertices=vertices, faces=faces, face_material=face_material,
        materials=Materials.from_list(material_rows),
        lights=Lights.from_list(light_rows), camera=camera,
        world_color=export_world(scene.world, report) if world is None else world,
        corner_normals=corner_normals, face_object=face_object,
        object_names=list(object_names), settings=export_settings(scene), spheres=spheres)
    warn_if_nothing_to_see(data, report)
    return data


def warn_if_nothing_to_see(data, report):
    """Scenes that render only the world, or only black, say so."""
    if not len(data.faces) and not len(data.spheres):
        report.warn("the scene has no geometry Lumina renders: only the world is visible")
    elif (not len(data.lights) and not data.world_color.any()
          and not data.materials.emission.any()):
        report.warn("the scene has no lights, no emission and a black world: the image is "
                    "black; add a light or give the world a colour")


def export_settings(scene):
    props = getattr(scene, "lumina", None)
    settings = Settings(film_transparent=bool(scene.render.film_transparent))
    if props is not None:
        for name, kind in SETTINGS_FIELDS.items():
            setattr(settings, name, kind(getattr(props, name)))
    return settings


# scene.lumina properties copied into Settings, with their types.
SETTINGS_FIELDS = {"max_depth": int, "shadows": bool, "threads": int, "seed": int,
                   "antialiasing": str, "samples": int, "adaptive_threshold": float,
                   "fresnel": str, "min_throughput": float, "output": str,
                   "depth_encoding": str, "depth_auto": bool, "depth_near": float,
                   "depth_far": float, "depth_invert": bool}


def render_resolution(render):
    scale = render.resolution_percentage / 100.0
    return max(1, int(render.resolution_x * scale)), max(1, int(render.resolution_y * scale))


def render_region(render, width, height):
    """The render region (border) in pixels, y from the bottom, or the whole frame."""
    if not render.use_border:
        return (0, 0, width, height)
    x0, x1 = int(round(render.border_min_x * width)), int(round(render.border_max_x * width))
    y0, y1 = int(round(render.border_min_y * height)), int(round(render.border_max_y * height))
    if x1 <= x0 or y1 <= y0:
        return (0, 0, width, height)
    return (x0, y0, x1, y1)


def export_camera(scene, depsgraph):
    if scene.camera is None:
        raise ValueError("the scene has no active camera; add a camera and make it active "
                         "(Scene Properties > Camera)")
    cam_ob = scene.camera.evaluated_get(depsgraph)
    cam = cam_ob.data
    render = scene.render
    width, height = render_resolution(render)
    orthographic = cam.type == "ORTHO"
    plane_min, plane_max = view_plane(
        width, height, cam.sensor_width, cam.sensor_height, cam.sensor_fit,
        lens=cam.lens, ortho_scale=cam.ortho_scale if orthographic else None,
        shift=(cam.shift_x, cam.shift_y),
        pixel_aspect=(render.pixel_aspect_x, render.pixel_aspect_y))
    matrix = np.array(cam_ob.matrix_world, dtype=np.float64)
    # Cycles ignores the camera object's scale (transform_clear_scale in blender/camera.cpp).
    matrix[:3, :3] /= np.linalg.norm(matrix[:3, :3], axis=0, keepdims=True)
    return Camera(cam_to_world=matrix, width=width, height=height, plane_min=plane_min,
                  plane_max=plane_max, orthographic=orthographic, clip_start=cam.clip_start,
                  clip_end=cam.clip_end, region=render_region(render, width, height))


def export_light(light, matrix, report):
    """One light row; Cycles' units: a point of power P has intensity P / (4 pi) W/sr."""
    colour = np.array(light.color, dtype=np.float64) * light.energy
    colour *= 2.0 ** getattr(light, "exposure", 0.0)
    if getattr(light, "use_temperature", False):  # Blender 4.5+: blackbody tint, as Cycles
        colour *= np.array(light.temperature_color[:3], np.float64)
    position = matrix[:3, 3]
    direction = -matrix[:3, 2]
    if light.type in ("POINT", "SPOT"):
        row = {"kind": LIGHT_POINT, "position": position, "direction": direction,
               "intensity": colour / (4.0 * math.pi), "name": light.name}
        if light.type == "SPOT":
            cos_half = math.cos(light.spot_size / 2.0)
            row.update(kind=LIGHT_SPOT, spot_cos_half=cos_half,
                       spot_smooth=(1.0 - cos_half) * light.spot_blend,
                       spot_frame=spot_frame(matrix))
        return row
    if light.type == "SUN":
        return {"kind": LIGHT_SUN, "position": position, "direction": direction,
                "intensity": colour, "name": light.name}
    report.warn(f"{light.type.title()} lights are not supported yet; light '{light.name}' "
                "is not rendered (use a point, spot or sun light)")
    return None


def spot_frame(matrix):
    """Rows u/|u|^2, v/|v|^2, w/|w|^2 of the light's axes u, v (X, Y) and w (-Z), as Cycles
    scales a spot's cone with its object (blender/light.cpp, kernel/light/spot.h)."""
    axes = [matrix[:3, 0], matrix[:3, 1], -matrix[:3, 2]]
    return np.array([a / max(a @ a, 1e-300) for a in axes])


def export_world(world, report):
    """The uniform world colour: the Background node's colour x strength, or world.color."""
    if world is None:
        return np.zeros(3, np.float32)
    tree = getattr(world, "node_tree", None)
    if tree is not None and uses_nodes(world):
        outputs = [n for n in tree.nodes if n.bl_idname == "ShaderNodeOutputWorld"]
        active = [n for n in outputs if getattr(n, "is_active_output", False)] or outputs
        surface = active[0].inputs.get("Surface") if active else None
        if surface is not None and surface.is_linked:
            node = surface.links[0].from_node
            if node.bl_idname == "ShaderNodeBackground":
                colour = node.inputs["Color"]
                if colour.is_linked:
                    report.warn("the world colour is driven by a texture; Lumina uses the "
                                "Background node's own colour")
                strength = float(node.inputs["Strength"].default_value)
                return np.array(colour.default_value[:3], np.float32) * strength
            report.warn(f"world shader '{node.name}' is not a Background node; Lumina uses "
                        "the world's viewport colour")
        elif surface is not None:
            return np.zeros(3, np.float32)
    return np.array(world.color[:3], np.float32)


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


class MeshCollector:
    """Gathers world-space triangles of every mesh instance and the analytic spheres, with
    one global material table."""

    def __init__(self, report):
        self.report = report
        self.material_rows = [dict(DEFAULT_MATERIAL)]
        self._material_index = {}
        self._mesh_cache = {}
        self._parts = []
        self._spheres = []
        self.object_names = []

    def add_sphere(self, obj, matrix):
        m = sphere_matrix(obj, matrix)
        if not np.isfinite(m).all() or abs(np.linalg.det(m[:3, :3])) < 1e-300:
            self.report.warn(f"sphere '{obj.name}' has a zero scale or size and is not "
                             "rendered")
            return
        slots = [slot.material for slot in getattr(obj, "material_slots", [])]
        material = self._material_row(slots[0]) if slots else 0
        self._spheres.append((m, material, len(self.object_names), obj.name))
        self.object_names.append(obj.name)

    def spheres(self):
        if not self._spheres:
            return Spheres.empty()
        matrices, materials, ids, names = zip(*self._spheres)
        return Spheres(np.array(matrices), np.array(materials, np.int32),
                       np.array(ids, np.int32), list(names))

    def add(self, obj, matrix, is_instance):
        mesh, temporary = self._mesh_of(obj)
        if mesh is None:
            return
        try:
            local = self._local_arrays(mesh, temporary)
            # Before a temporary mesh is cleared: a slotless text or curve reads its
            # materials from it (read after to_mesh_clear, it raised ReferenceError).
            slots = self._slot_materials(obj, mesh) if local is not None else None
        finally:
            if temporary:
                obj.to_mesh_clear()
        if local is None:
            return
        self._parts.append((local, matrix, slots, len(self.object_names)))
        self.object_names.append(obj.name)

    def _mesh_of(self, obj):
        if obj.type == "MESH":
            return obj.data, False
        try:
            return obj.to_mesh(), True
        except RuntimeError:
            return None, False

    def _local_arrays(self, mesh, temporary):
        """Object-space triangles of a mesh, read once per distinct mesh datablock."""
        key = None if temporary else mesh.as_pointer()
        if key in self._mesh_cache:
            return self._mesh_cache[key]
        arrays = read_mesh_triangles(mesh)
        if key is not None:
            self._mesh_cache[key] = arrays
        return arrays

    def _slot_materials(self, obj, mesh):
        """Global material rows of the object's slots (slot order = mesh material index)."""
        materials = [slot.material for slot in obj.material_slots] or list(mesh.materials)
        return np.array([self._material_row(m) for m in materials] or [0], np.int32)

    def _material_row(self, material):
        if material is None:
            return 0
        key = material.original.as_pointer()
        if key not in self._material_index:
            params = self._material_params(material)
            self._material_index[key] = len(self.material_rows)
            self.material_rows.append(params)
        return self._material_index[key]

    def _material_params(self, material):
        return read_material(material, self.report)

    def arrays(self):
        """Concatenate all instances into world space, without degenerate triangles."""
        if not self._parts:
            return (np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int32),
                    np.zeros(0, np.int32), None, np.zeros(0, np.int32))
        any_smooth = any(local["normals"] is not None for local, *_ in self._parts)
        verts, faces, mats, normals, objects = [], [], [], [], []
        offset, dropped = 0, 0
        for local, matrix, slots, object_id in self._parts:
            keep = local["valid"]
            if not np.isfinite(matrix).all() or abs(np.linalg.det(matrix[:3, :3])) < 1e-300:
                keep = np.zeros_like(keep)  # a zero scale flattens every triangle
            dropped += int((~keep).sum())
            with np.errstate(invalid="ignore", over="ignore"):
                world = local["positions"] @ matrix[:3, :3].T + matrix[:3, 3]
            # Vertices of dropped triangles may be non-finite; none is left for Embree.
            world[~np.isfinite(world).all(axis=1)] = 0.0
            local_faces = local["faces"][keep]
            mirrored = np.linalg.det(matrix[:3, :3]) < 0.0
            if mirrored:  # keep the winding (so the geometric normal) outward in world space
                local_faces = local_faces[:, ::-1]
            verts.append(world.astype(np.float32))
            faces.append(local_faces + offset)
            offset += len(world)
            mats.append(slots[np.minimum(local["material_index"][keep], len(slots) - 1)])
            objects.append(np.full(len(local_faces), object_id, np.int32))
            if any_smooth:
                normals.append(world_corner_normals(local, keep, local_faces, world, matrix,
                                                    mirrored))
        if dropped:
            self.report.warn(f"{dropped} degenerate triangles (zero area or non-finite "
                             "vertices) were dropped")
        return (np.concatenate(verts), np.concatenate(faces).astype(np.int32),
                np.concatenate(mats), np.concatenate(normals) if any_smooth else None,
                np.concatenate(objects))


def read_material(material, report):
    """A material's parameters, or the default material's with a warning when they cannot
    be read."""
    try:
        return material_parameters(material)
    except ValueError as error:
        report.warn(str(error))
        return dict(DEFAULT_MATERIAL, name=material.name)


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
            "normals": read_shading_normals(mesh, loops, nt)}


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


def world_corner_normals(local, keep, local_faces, world, matrix, mirrored):
    """(T, 3, 3) world-space corner normals of an instance's kept triangles, in the corner
    order of local_faces (reversed for mirrored instances)."""
    normals = local["normals"]
    if normals is None:
        return flat_corner_normals(world, local_faces)
    kind, values = normals
    if kind == "vertex":
        return transform_normals(values, matrix)[local_faces]
    corners = transform_normals(values[keep].reshape(-1, 3), matrix).reshape(-1, 3, 3)
    return corners[:, ::-1] if mirrored else corners


def transform_normals(normals, matrix):
    """Normals by the inverse transpose of the matrix (pinv: a zero scale must not raise; its
    triangles are degenerate and dropped anyway)."""
    normal_matrix = np.linalg.pinv(matrix[:3, :3]).T
    n = normals @ normal_matrix.T.astype(np.float32)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), np.float32(1e-30))
    return n


def flat_corner_normals(world_positions, faces):
    """Each corner gets its face's normal: flat faces in a scene that also has smooth ones."""
    tri = world_positions[faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    return np.repeat(n[:, None, :], 3, axis=1).astype(np.float32)


def valid_triangles(positions, faces):
    """False for triangles of zero area or with a non-finite vertex (float64 positions)."""
    finite = np.isfinite(positions).all(axis=1)
    p = np.where(finite[:, None], positions, 0.0).T
    a, b, c = faces[:, 0], faces[:, 1], faces[:, 2]
    e1 = [p[k][b] - p[k][a] for k in range(3)]
    e2 = [p[k][c] - p[k][a] for k in range(3)]
    nx = e1[1] * e2[2] - e1[2] * e2[1]
    ny = e1[2] * e2[0] - e1[0] * e2[2]
    nz = e1[0] * e2[1] - e1[1] * e2[0]
    area2 = nx * nx + ny * ny + nz * nz
    return finite[a] & finite[b] & finite[c] & (area2 > 0.0)


# --- previews, the viewport's camera, and an export kept between depsgraph updates -------

def hidden_from_camera_by_shader(obj):
    """True for an object all of whose materials drive their BSDF's Alpha from a Light
    Path node: the trick that hides Blender's preview floor from camera rays in Cycles
    and EEVEE. Lumina has no alpha, so previews leave such objects out."""
    materials = [slot.material for slot in getattr(obj, "material_slots", [])]
    return bool(materials) and all(alpha_from_light_path(m) for m in materials)


def alpha_from_light_path(material):
    tree = getattr(material, "node_tree", None) if material is not None else None
    if tree is None:
        return False
    has_light_path = any(n.bl_idname == "ShaderNodeLightPath" for n in tree.nodes)
    return has_light_path and any(
        n.bl_idname == "ShaderNodeBsdfPrincipled" and n.inputs.get("Alpha") is not None
        and n.inputs["Alpha"].is_linked for n in tree.nodes)


def export_view_camera(depsgraph, space, region_data, width, height):
    """The Camera of a 3D viewport region of width x height pixels: in camera view the scene
    camera (or the view's local camera) framed with the view's zoom and offset, as Cycles'
    blender_camera_from_view does; otherwise the free view's view and window matrices, with
    the View3D's clip distances (an orthographic view clips from -end / 2 to end / 2,
    BKE_camera_params_from_view3d)."""
    if region_data.view_perspective == "CAMERA":
        local = getattr(space, "use_local_camera", False) and space.camera is not None
        obj = space.camera if local else depsgraph.scene.camera
        if obj is not None and obj.type == "CAMERA":
            return camera_view(depsgraph, obj, region_data, width, height)
    if region_data.is_perspective:
        clip = (space.clip_start, space.clip_end)
    else:
        clip = (-space.clip_end / 2.0, space.clip_end / 2.0)
    return window_camera(np.array(region_data.view_matrix, np.float64),
                         np.array(region_data.window_matrix, np.float64), width, height,
                         clip=clip)


def camera_view(depsgraph, obj, region_data, width, height):
    """A camera object seen through a viewport's camera view: its own projection over the
    whole region, scaled by the view's zoom and moved by its offset (engine/camera.py)."""
    cam_ob = obj.evaluated_get(depsgraph)
    cam = cam_ob.data
    orthographic = cam.type == "ORTHO"
    plane_min, plane_max = view_plane(
        width, height, cam.sensor_width, cam.sensor_height, cam.sensor_fit, lens=cam.lens,
        ortho_scale=cam.ortho_scale if orthographic else None,
        shift=(cam.shift_x, cam.shift_y),
        zoom=camera_zoom_factor(region_data.view_camera_zoom),
        offset=tuple(region_data.view_camera_offset))
    return Camera(cam_to_world=np.array(cam_ob.matrix_world, np.float64), width=int(width),
                  height=int(height), plane_min=plane_min, plane_max=plane_max,
                  orthographic=orthographic, clip_start=cam.clip_start,
                  clip_end=cam.clip_end)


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
    group changed). world: the world colour.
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
        elif kind == "WORLD":
            self.world = True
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
        self._object = None

    def add(self, obj, matrix, is_instance):
        self._object = obj
        super().add(obj, matrix, is_instance)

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

    def _local_arrays(self, mesh, temporary):
        obj = self._object
        key = self._key(obj, None if temporary else mesh)
        # A cheap fingerprint: a change of topology the updates did not name still reads.
        stamp = (len(mesh.vertices), len(mesh.polygons))
        if not self._reusable(key, obj, stamp):
            self.cache.meshes[key] = (stamp, read_mesh_triangles(mesh))
            self.cache.mesh_reads += 1
        self.used.add(key)
        return self.cache.meshes[key][1]

    def _material_params(self, material):
        return self.cache.material(material, self.report, self.changes)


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
        self.materials = {}  # original material address -> parameters
        self.mesh_reads = 0
        self.material_reads = 0
        self.geometry_builds = 0
        self.data = None
        self.last_changes = None
        self._parts = None
        self._spheres = None
        self._names = None
        self._geometry = None  # (arrays(), spheres()) of the parts above
        self._material_index = {}
        self._material_rows = []
        self._light_rows = []
        self._world = None

    def material(self, material, report, changes):
        """A material's parameters, read again only when `changes` names it."""
        key = material.original.as_pointer()
        if key not in self.materials or changes.material_changed(key):
            self.materials[key] = read_material(material, report)
            self.material_reads += 1
        return self.materials[key]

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
            vertices_etc, spheres = self._geometry
            self.data = scene_data(scene, camera, vertices_etc, spheres, self._names,
                                   self._material_rows, self._light_rows, report,
                                   world=self._world)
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
        unchanged = (self._geometry is not None
                     and same_value(collector._parts, self._parts)
                     and same_value(collector._spheres, self._spheres)
                     and collector.object_names == self._names)
        if not unchanged:
            self._geometry = (collector.arrays(), collector.spheres())
            self._parts, self._spheres = collector._parts, collector._spheres
            self._names = list(collector.object_names)
            self.geometry_builds += 1
        self._material_index = collector._material_index
        self._material_rows = collector.material_rows
        self.materials = {key: self.materials[key] for key in self._material_index}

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
