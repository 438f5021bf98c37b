"""Blender depsgraph -> SceneData: the only tracer-side module that reads Blender data.

Meshes are read with bulk `foreach_get` into numpy (never a Python loop over vertices or
faces), once per distinct evaluated mesh, and placed by each instance's world matrix.
It uses only the objects it is handed, so it does not import bpy itself.
"""

import math
import time

import numpy as np

from .camera import view_plane
from .materials import DEFAULT_MATERIAL, material_parameters, uses_nodes
from .sampling import frame_seed
from .scene import (LIGHT_AREA, LIGHT_POINT, LIGHT_SPOT, LIGHT_SUN, VISIBLE_ALL,
                    VISIBLE_CAMERA, VISIBLE_SHADOW, Camera, Lights, Materials, SceneData,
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
                      geometry.object_names, geometry.material_rows, light_rows, report,
                      visibility=geometry.visibility(), view_layer=depsgraph.view_layer)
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
            geometry.add_sphere(obj, matrix, ray_visibility(instance))
        elif obj.type == "MESH":
            # Curves, surfaces, text and metaballs arrive twice: as their own object (curve
            # data) and as a MESH instance of their evaluated geometry, the one rendered
            # (Cycles too renders only Mesh data: blender/object.cpp, object_is_geometry).
            geometry.add(obj, matrix, instance.is_instance, ray_visibility(instance))
        elif obj.type == "LIGHT":
            row = export_light(obj.data, matrix, report)
            if row is not None:
                light_rows.append(row)
    return light_rows


def scene_data(scene, camera, arrays, spheres, object_names, material_rows, light_rows,
               report, world=None, visibility=None, view_layer=None):
    """The SceneData of gathered geometry (MeshCollector.arrays()), materials and lights;
    visibility: MeshCollector.visibility(); view_layer: the passes it asks for."""
    vertices, faces, face_material, corner_normals, face_object = arrays
    data = SceneData(
        vertices=vertices, faces=faces, face_material=face_material,
        materials=Materials.from_list(material_rows),
        lights=Lights.from_list(light_rows), camera=camera,
        world_color=export_world(scene.world, report) if world is None else world,
        corner_normals=corner_normals, face_object=face_object,
        object_names=list(object_names), settings=export_settings(scene, view_layer),
        spheres=spheres, object_visibility=visibility)
    warn_if_nothing_to_see(data, report)
    return data


def warn_if_nothing_to_see(data, report):
    """Scenes that render only the world, or only black, say so."""
    if not len(data.faces) and not len(data.spheres):
        report.warn("the scene has no geometry Lumina renders: only the world is visible; "
                    "add a mesh, or turn on Object Properties > Visibility > Renders")
    elif (not len(data.lights) and not data.world_color.any()
          and not data.materials.emission.any()):
        report.warn("the scene has no lights, no emission and a black world: the image is "
                    "black; add a light or give the world a colour")


def export_settings(scene, view_layer=None):
    props = getattr(scene, "lumina", None)
    settings = Settings(film_transparent=bool(scene.render.film_transparent),
                        passes=requested_passes(view_layer))
    if props is not None:
        for name, kind in SETTINGS_FIELDS.items():
            setattr(settings, name, kind(getattr(props, name)))
    # Each frame of an animation gets its own jitter (Cycles' use_animated_seed, always on).
    settings.seed = frame_seed(settings.seed, scene.frame_current)
    return settings


def requested_passes(view_layer):
    """The optional passes the view layer asks for, in Settings.passes' names."""
    if view_layer is None:
        return frozenset()
    return frozenset({"NORMAL"} if view_layer.use_pass_normal else ())


# scene.lumina properties copied into Settings, with their types.
SETTINGS_FIELDS = {"max_depth": int, "shadows": bool, "threads": int, "seed": int,
                   "antialiasing": str, "samples": int, "light_samples": int,
                   "adaptive_threshold": float,
                   "fresnel": str, "min_throughput": float, "output": str,
                   "depth_encoding": str, "depth_auto": bool, "depth_near": float,
                   "depth_far": float, "depth_invert": bool}


def render_resolution(render):
    """The frame in pixels after the resolution percentage, in Blender's integer arithmetic
    (BKE_render_resolution: size * percentage / 100; a float scale gives 28 for 29 % of
    100, because 100 * 0.29 = 28.999...)."""
    percentage = render.resolution_percentage
    return (max(1, render.resolution_x * percentage // 100),
            max(1, render.resolution_y * percentage // 100))


def render_region(render, width, height):
    """The render region (border) in pixels, y from the bottom, or the whole frame. Pixel
    edges are Blender's own (render_init_from_main: float border x int size, truncated to
    int), so the region fills exactly the render result Blender hands the engine."""
    if not render.use_border:
        return (0, 0, width, height)

    def edge(fraction, size):
        return int(np.float32(fraction) * np.float32(size))

    x0, x1 = edge(render.border_min_x, width), edge(render.border_max_x, width)
    y0, y1 = edge(render.border_min_y, height), edge(render.border_max_y, height)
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
    """One light row in Cycles' units (docs/lights.md): a point or spot of power P has
    intensity P / (4 pi) W/sr, a sun of strength S irradiance S W/m^2, an area light of
    power P radiance P / (pi A) (intern/cycles/scene/light.cpp, kernel/light/*.h). Point and
    spot lights with a radius, suns with an angle and area lights are soft (sampled with
    scene.lumina.light_samples^2 shadow rays); Normalize off gives the radiance Cycles gives
    it (power / pi, not divided by the light's area)."""
    colour = np.array(light.color, dtype=np.float64) * light.energy
    colour *= 2.0 ** getattr(light, "exposure", 0.0)
    if getattr(light, "use_temperature", False):  # Blender 4.5+: blackbody tint, as Cycles
        colour *= np.array(light.temperature_color[:3], np.float64)
    normalize = bool(getattr(light, "normalize", True))  # Blender 4.2+
    if getattr(light, "use_nodes", False) and getattr(light, "node_tree", None) is not None:
        report.warn(f"light '{light.name}' uses shader nodes; Lumina renders its Color and "
                    "Power only (turn Use Nodes off to see the same light in Cycles)")
    position = matrix[:3, 3]
    direction = -matrix[:3, 2]
    row = {"position": position, "direction": direction, "name": light.name,
           "cast_shadow": bool(getattr(light, "use_shadow", True))}
    if light.type in ("POINT", "SPOT"):
        radius = max(float(light.shadow_soft_size), 0.0)
        # Cycles: radiance = P / pi / (4 pi r^2) normalised (4 for r = 0), P / pi not;
        # Lumina keeps I = radiance * pi r^2 (or the point's intensity for r = 0).
        unnormalised = colour * (radius * radius if radius > 0.0 else 1.0 / math.pi)
        row.update(kind=LIGHT_POINT, radius=radius,
                   sphere=not getattr(light, "use_soft_falloff", True),
                   intensity=colour / (4.0 * math.pi) if normalize else unnormalised)
        if light.type == "SPOT":
            cos_half = math.cos(light.spot_size / 2.0)
            row.update(kind=LIGHT_SPOT, spot_cos_half=cos_half,
                       spot_smooth=(1.0 - cos_half) * light.spot_blend,
                       spot_frame=spot_frame(matrix))
        return row
    if light.type == "SUN":
        half_angle = min(max(float(light.angle), 0.0), math.pi) / 2.0
        # Cycles: radiance S / (pi sin^2 h) normalised, S not; Lumina keeps the irradiance.
        cone = math.pi * math.sin(half_angle) ** 2 if half_angle > 0.0 else 1.0
        row.update(kind=LIGHT_SUN, half_angle=half_angle,
                   intensity=colour if normalize else colour * cone)
        return row
    if light.type == "AREA":
        return export_area_light(light, matrix, colour, normalize, row, report)
    report.warn(f"{light.type.title()} lights are not supported; light '{light.name}' is "
                "not rendered (use a point, spot, sun or area light)")
    return None


def export_area_light(light, matrix, colour, normalize, row, report):
    """Square, rectangle, disk and ellipse in the light object's scaled X and Y axes,
    emitting along its -Z (Cycles blender/light.cpp, scene/light.cpp)."""
    if getattr(getattr(light, "cycles", None), "is_portal", False):
        return None  # a portal guides Cycles' world sampling and emits nothing
    size_u = float(light.size)
    size_v = float(light.size_y) if light.shape in ("RECTANGLE", "ELLIPSE") else size_u
    ellipse = light.shape in ("DISK", "ELLIPSE")
    extent_u, extent_v = matrix[:3, 0] * size_u, matrix[:3, 1] * size_v
    area = float(np.linalg.norm(extent_u) * np.linalg.norm(extent_v))
    area *= math.pi / 4.0 if ellipse else 1.0
    if not (area > 0.0 and math.isfinite(area)):
        report.warn(f"area light '{light.name}' has zero size or scale and gives no light; "
                    "give it a size and a scale above 0")
        return None
    spread = float(getattr(light, "spread", math.pi))
    if spread < math.pi - 1e-6:
        report.warn(f"area light '{light.name}' has a spread of {math.degrees(spread):.0f} "
                    "degrees; Lumina renders area lights with a spread of 180 degrees (set "
                    "Spread to 180 for the same light in Cycles)")
    # Cycles: radiance P / (pi A) normalised, P / pi not; Lumina keeps I = radiance * A.
    intensity = colour / math.pi * (1.0 if normalize else area)
    row.update(kind=LIGHT_AREA, extent_u=extent_u, extent_v=extent_v, ellipse=ellipse,
               intensity=intensity)
    return row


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
                    report.warn(f"the world colour comes from node "
                                f"'{colour.links[0].from_node.name}', which Lumina does not "
                                "evaluate: it renders the Background node's own Color; "
                                "unlink that input to see and set it")
                strength = float(node.inputs["Strength"].default_value)
                return np.array(colour.default_value[:3], np.float32) * strength
            report.warn(f"world shader '{node.name}' is not a Background node, so Lumina "
                        "renders the world's viewport colour; connect a Background node to "
                        "the World Output, or set World Properties > Viewport Display > "
                        "Color")
        elif surface is not None:
            return np.zeros(3, np.float32)
    return np.array(world.color[:3], np.float32)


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
        self.object_visibility = []  # VISIBLE_* bits, one per object name

    def visibility(self):
        """(O,) uint8 visibility bits per object, or None when every object is visible."""
        bits = np.array(self.object_visibility, np.uint8)
        return None if (bits == VISIBLE_ALL).all() else bits

    def add_sphere(self, obj, matrix, visibility=VISIBLE_ALL):
        m = sphere_matrix(obj, matrix)
        if not np.isfinite(m).all() or abs(np.linalg.det(m[:3, :3])) < 1e-300:
            self.report.warn(f"sphere '{obj.name}' has a zero scale or size and is not "
                             "rendered; give it a non-zero scale")
            return
        slots = [slot.material for slot in getattr(obj, "material_slots", [])]
        material = self._material_row(slots[0]) if slots else 0
        self._spheres.append((m, material, len(self.object_names), obj.name))
        self.object_names.append(obj.name)
        self.object_visibility.append(visibility)

    def spheres(self):
        if not self._spheres:
            return Spheres.empty()
        matrices, materials, ids, names = zip(*self._spheres)
        return Spheres(np.array(matrices), np.array(materials, np.int32),
                       np.array(ids, np.int32), list(names))

    def add(self, obj, matrix, is_instance, visibility=VISIBLE_ALL):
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
        self.object_visibility.append(visibility)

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
            # Every triangle kept (the usual case): no boolean-mask copies of 1M rows.
            everything = bool(keep.all())
            local_faces = local["faces"] if everything else local["faces"][keep]
            mirrored = np.linalg.det(matrix[:3, :3]) < 0.0
            if mirrored:  # keep the winding (so the geometric normal) outward in world space
                local_faces = local_faces[:, ::-1]
            verts.append(world.astype(np.float32))
            faces.append(local_faces + offset)
            offset += len(world)
            material_index = local["material_index"] if everything else local["material_index"][keep]
            mats.append(slots[np.minimum(material_index, len(slots) - 1)])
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
        # np.take: twice as fast as fancy indexing for a (T, 3) index in numpy 1.26.
        return np.take(transform_normals(values, matrix), local_faces, axis=0)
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
    """Each corner gets its face's normal: flat faces in a scene that also has smooth ones.
    Coordinates are gathered as 1-D rows (np.take), not as (F, 3, 3) fancy-indexed
    corners: the same numbers in half the time (1M triangles: 0.24 -> 0.13 s), which a
    viewport pays on every move of a flat object."""
    p = np.ascontiguousarray(np.asarray(world_positions).T)
    a, b, c = faces[:, 0], faces[:, 1], faces[:, 2]
    pa = [np.take(p[k], a) for k in range(3)]
    e1 = [np.take(p[k], b) - pa[k] for k in range(3)]
    e2 = [np.take(p[k], c) - pa[k] for k in range(3)]
    n = (e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2],
         e1[0] * e2[1] - e1[1] * e2[0])
    inv = 1.0 / np.maximum(np.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]), 1e-300)
    corners = np.empty((len(faces), 3, 3), np.float32)
    for k in range(3):
        corners[:, :, k] = (n[k] * inv)[:, None]
    return corners


def valid_triangles(positions, faces):
    """False for triangles of zero area or with a non-finite vertex (float64 positions)."""
    finite = np.isfinite(positions).all(axis=1)
    # Contiguous (3, V) coordinate rows and (3, F) corner rows: 1-D np.take from a
    # contiguous row is several times faster than fancy indexing a strided column.
    p = np.ascontiguousarray(np.where(finite[:, None], positions, 0.0).T)
    a, b, c = np.ascontiguousarray(faces.T)
    pa = [np.take(p[k], a) for k in range(3)]
    e1 = [np.take(p[k], b) - pa[k] for k in range(3)]
    e2 = [np.take(p[k], c) - pa[k] for k in range(3)]
    nx = e1[1] * e2[2] - e1[2] * e2[1]
    ny = e1[2] * e2[0] - e1[0] * e2[2]
    nz = e1[0] * e2[1] - e1[1] * e2[0]
    area2 = nx * nx + ny * ny + nz * nz
    if finite.all():
        return area2 > 0.0
    return np.take(finite, a) & np.take(finite, b) & np.take(finite, c) & (area2 > 0.0)


# --- previews -----------------------------------------------------------------------------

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
