"""Blender depsgraph -> SceneData: the walk over the evaluated object instances, handing each
to the exporter of its datablock (meshes, spheres, lights), and the SceneData they make.

The export modules read Blender data only through the objects they are handed (the depsgraph
and its datablocks), so none of them imports bpy.
"""

import struct
import time

import numpy as np

from ..tracer.scene import Instances, Lights, Materials, SceneData
from .camera import export_camera
from .lights import export_light
from .meshes import MeshCollector, is_analytic_sphere, ray_visibility
from .motion import export_motion, instance_key
from .report import ExportReport
from .settings import export_settings
from .world import export_world


def export_scene(depsgraph, report=None, skip=None, set_time=None):
    """Read the evaluated depsgraph into a SceneData (without the objects `skip(obj)`
    names, when given). set_time(frame, subframe): how to evaluate the depsgraph at
    another time (RenderEngine.frame_set); with it and Render Properties > Motion Blur on,
    the SceneData carries the shutter's Motion (export/motion.py)."""
    report = report or ExportReport()
    start = time.perf_counter()
    scene = depsgraph.scene
    camera = export_camera(scene, depsgraph, report)
    # Instance keys only when the shutter's ends will be matched to them (no cost off);
    # time slices place meshes by object, so motion blur flattens every instance.
    keys = set_time is not None and scene.render.use_motion_blur
    geometry = MeshCollector(report, instancing=not keys, frame=scene.frame_current)
    light_rows = gather_instances(depsgraph, geometry, report, skip=skip, keys=keys)
    data = scene_data(scene, camera, geometry.arrays(), geometry.spheres(),
                      geometry.object_names, geometry.material_rows, light_rows, report,
                      visibility=geometry.visibility(), view_layer=depsgraph.view_layer,
                      surface=(geometry.corner_attributes(), geometry.object_matrices()),
                      instanced=geometry.instanced())
    data.motion = export_motion(depsgraph, geometry, report, set_time)
    if data.motion is not None and data.settings.output == "DEPTH":
        report.warn("motion blur does not apply to the depth map output (one centre ray a "
                    "pixel would only dither it): the depth map shows the frame")
    report.seconds = time.perf_counter() - start
    return data


def gather_instances(depsgraph, geometry, report, honour_hide_render=True, skip=None,
                     keys=False):
    """Hand every visible mesh-like instance and sphere to `geometry` (a MeshCollector);
    return the light rows. The viewport shows what its own visibility shows, as Cycles does,
    so it passes honour_hide_render=False. keys: give each its instance_key (motion blur).

    depsgraph.object_instances is a Python iterator, so what an instance costs is paid
    100 000 times in a scatter: each instance reads its object, data, instancer and matrix
    (as bytes) only; everything else is read once per distinct (object, data, instancer)
    (instance_plan) and the matrices are converted all at once (docs/instancing.md)."""
    light_rows, plans = [], {}
    # Runs of mesh instances, placed together (MeshCollector.place_all) before a sphere
    # takes the next object id and at the end, so the ids stay in walk order.
    entries, matrices, instance_keys = [], [], ([] if keys else None)
    for instance in depsgraph.object_instances:
        if not instance.show_self:
            continue
        obj = instance.object
        parent = instance.parent if instance.is_instance else None
        # One dict lookup an instance: whether it is hidden or skipped is a property of
        # its (object, instancer), so it is part of the plan. (bpy structs hash and
        # compare by address.)
        plan_key = (obj, obj.data, parent)
        plan = plans.get(plan_key)
        if plan is None:
            plan = plans[plan_key] = (
                instance_plan(instance, obj, geometry)
                if shown(obj, parent, honour_hide_render, skip) else (None, None))
        kind, entry = plan
        if kind == "mesh":
            entries.append(entry)
            matrices.append(matrix_bytes(instance.matrix_world))
            if keys:
                instance_keys.append(instance_key(instance))
        elif kind == "sphere":
            place_run(geometry, entries, matrices, instance_keys)
            geometry.add_sphere(obj, np.array(instance.matrix_world, np.float64), entry,
                                instance_key(instance) if keys else None)
        elif kind == "light":
            row = export_light(obj.data, np.array(instance.matrix_world, np.float64), report)
            if row is not None:
                light_rows.append(row)
    place_run(geometry, entries, matrices, instance_keys)
    return light_rows


# 16 float32 in row-major order: the layout of a 4x4 mathutils.Matrix's buffer.
MATRIX_ROWS = struct.Struct("16f")


def matrix_bytes(matrix):
    """A mathutils.Matrix as float32 row-major bytes: its buffer where Matrix has one
    (Blender 5.0; the cheapest read of a matrix), else its rows packed (Blender 4.2, whose
    Matrix has no buffer protocol: memoryview raises TypeError; struct is 5x faster than
    np.array of a Matrix there). Same bytes either way."""
    try:
        return memoryview(matrix).tobytes()
    except TypeError:
        return MATRIX_ROWS.pack(*matrix[0], *matrix[1], *matrix[2], *matrix[3])


def shown(obj, parent, honour_hide_render, skip):
    """Whether the instances of obj (placed by parent, None for the object itself) render.
    Instances render even where their source object is hidden (a geometry-nodes or
    collection source is usually hidden), as in Cycles: what hides them is their
    instancer's hide_render."""
    owner = parent if parent is not None else obj
    if honour_hide_render and owner.original.hide_render:
        return False
    return skip is None or not skip(obj)


def place_run(geometry, entries, matrices, keys):
    """Hand a run of mesh instances to geometry.place_all, and empty the run's lists."""
    if entries:
        geometry.place_all(entries, matrices, keys)
    for run in (entries, matrices, keys or []):
        run.clear()


def instance_plan(instance, obj, geometry):
    """What to do with the instances of one (object, data, instancer): ("mesh", its
    MeshCollector.mesh_entry), ("sphere", visibility bits), ("light", None) or (None,
    None) for what Lumina does not render."""
    if is_analytic_sphere(obj):
        return "sphere", ray_visibility(instance)
    if obj.type == "MESH":
        # Curves, surfaces, text and metaballs arrive twice: as their own object (curve
        # data) and as a MESH instance of their evaluated geometry, the one rendered
        # (Cycles too renders only Mesh data: blender/object.cpp, object_is_geometry).
        entry = geometry.mesh_entry(obj, ray_visibility(instance))
        return ("mesh", entry) if entry is not None else (None, None)
    if obj.type == "LIGHT":
        return "light", None
    return None, None


def scene_data(scene, camera, arrays, spheres, object_names, material_rows, light_rows,
               report, world=None, visibility=None, view_layer=None, surface=None,
               instanced=None):
    """The SceneData of gathered geometry (MeshCollector.arrays(), and instanced():
    prototypes and instances), materials and lights; world: export_world's World (None:
    read it); visibility: MeshCollector.visibility(); view_layer: the passes it asks for;
    surface: (corner_attributes, object_matrices) of the MeshCollector (None: none)."""
    corner_attributes, object_matrices = surface or ({}, None)
    vertices, faces, face_material, corner_normals, face_object = arrays
    prototypes, instances = instanced if instanced is not None else ([], Instances.empty())
    world = export_world(scene.world, report) if world is None else world
    data = SceneData(
        vertices=vertices, faces=faces, face_material=face_material,
        materials=Materials.from_list(material_rows),
        lights=Lights.from_list(light_rows), camera=camera,
        world_color=world.color, environment=world.environment, world_camera=world.camera,
        corner_normals=corner_normals, face_object=face_object,
        object_names=list(object_names), settings=export_settings(scene, view_layer),
        spheres=spheres, object_visibility=visibility, prototypes=prototypes,
        instances=instances, corner_attributes=corner_attributes,
        object_matrices=object_matrices)
    warn_if_nothing_to_see(data, report)
    warn_if_no_environment_sun(data, report)
    warn_if_depth_of_field_unsampled(data, report)
    return data


def warn_if_depth_of_field_unsampled(data, report):
    """Depth of field needs several samples in a pixel; one renders the pinhole image."""
    settings = data.settings
    if (data.camera.depth_of_field and settings.output != "DEPTH"
            and int(settings.samples) <= 1):
        report.warn("the camera's depth of field needs more than one sample per pixel, but "
                    "Sampling > Samples is 1: the image is the pinhole camera's; raise "
                    "Samples to blur what is out of focus")


def warn_if_no_environment_sun(data, report):
    """Sun from Environment asks for a sun that the world may not have."""
    if not data.settings.environment_sun:
        return
    if data.environment is None:
        report.warn("Sun from Environment is on, but the world has no environment image: "
                    "no sun is added; connect an Environment Texture to the Background")
    elif data.environment.sun() is None:
        report.warn(f"Sun from Environment is on, but environment '{data.environment.name}' "
                    "has no compact bright region (its brightest texels are less than 50 "
                    "times its median, or a Mapping offset hides where they are): no sun is "
                    "added; its light stays ambient")


def warn_if_nothing_to_see(data, report):
    """Scenes that render only the world, or only black, say so."""
    if not len(data.faces) and not len(data.spheres) and not len(data.instances):
        report.warn("the scene has no geometry Lumina renders: only the world is visible; "
                    "add a mesh, or turn on Object Properties > Visibility > Renders")
    elif (not len(data.lights) and not data.world_color.any()
          and not data.materials.emission.any()):
        report.warn("the scene has no lights, no emission and a black world: the image is "
                    "black; add a light or give the world a colour")
