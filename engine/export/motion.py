"""Render Properties > Motion Blur -> the tracer's Motion: the matrices of mesh instances,
analytic spheres and the camera at the shutter's opening and closing.

The depsgraph is evaluated at those two times through `set_time(frame, subframe)` (the
RenderEngine's frame_set during a render, as Cycles' sync_motion does; scene.frame_set in
tests), then set back to the frame. The still frame's export is untouched: its arrays are
read before, and what moves is placed again per time slice by the tracer (motion.py).

Not modelled, each said once per render: deformation (vertices that move relative to their
object: armatures, shape keys, deforming modifiers) keeps the frame's shape; lights stay
where they are at the frame; a shaped shutter curve is read as a box (Blender's default).
"""

import math

import numpy as np

from ..tracer.motion import Motion, MovingMesh
from .meshes import is_analytic_sphere, read_attribute, sphere_matrix


def shutter_interval(frame, shutter, position):
    """(opening, closing) in frames of a shutter `shutter` frames long at `position`
    ('START', 'CENTER' or 'END' of the frame), as Cycles places it (blender/sync.cpp:
    motion_blur_position; the shutter is centred on the frame by default)."""
    if position == "START":
        return frame, frame + shutter
    if position == "END":
        return frame - shutter, frame
    return frame - shutter / 2.0, frame + shutter / 2.0


def instance_key(instance):
    """What names an object instance across evaluations at different times: its original
    object, and for an instance its instancer and persistent id (Cycles' ObjectKey)."""
    obj = instance.object.original.as_pointer()
    if instance.is_instance and instance.parent is not None:
        return (instance.parent.original.as_pointer(), obj, tuple(instance.persistent_id))
    return (obj,)


def camera_matrix(scene, depsgraph):
    """The scene camera's cam_to_world without scale (Cycles ignores it)."""
    matrix = np.array(scene.camera.evaluated_get(depsgraph).matrix_world, np.float64)
    matrix[:3, :3] /= np.linalg.norm(matrix[:3, :3], axis=0, keepdims=True)
    return matrix


def snapshot(depsgraph, deforming):
    """At the depsgraph's current time: {key: matrix} of mesh instances and spheres (a
    sphere's own unit-sphere matrix), {light name: matrix}, the camera matrix, and the
    vertex positions of the objects named in `deforming` (their keys)."""
    scene = depsgraph.scene
    matrices, lights, positions = {}, {}, {}
    for instance in depsgraph.object_instances:
        obj = instance.object
        key = instance_key(instance)
        matrix = np.array(instance.matrix_world, np.float64)
        if is_analytic_sphere(obj):
            matrices[key] = sphere_matrix(obj, matrix)
        elif obj.type == "MESH":
            matrices[key] = matrix
            if key in deforming:
                mesh = obj.data
                positions[key] = read_attribute(mesh, "position", "vector",
                                                len(mesh.vertices), 3)
        elif obj.type == "LIGHT":
            lights[obj.name] = matrix
    return matrices, lights, camera_matrix(scene, depsgraph), positions


def may_deform(depsgraph):
    """Keys of the mesh instances whose evaluated vertices may change over time: what
    Object.is_deform_modified reports (deforming modifiers, shape keys)."""
    scene = depsgraph.scene
    keys = {}
    for instance in depsgraph.object_instances:
        obj = instance.object
        if obj.type != "MESH" or is_analytic_sphere(obj):
            continue
        original = obj.original
        if original.is_deform_modified(scene, "RENDER"):
            keys[instance_key(instance)] = obj.name
    return keys


def export_motion(depsgraph, geometry, report, set_time):
    """The Motion of the shutter around the depsgraph's frame, or None when motion blur is
    off or nothing moves. geometry: the MeshCollector of the still frame (its parts and
    object_keys)."""
    scene = depsgraph.scene
    render = scene.render
    if not render.use_motion_blur or set_time is None:
        return None
    shutter = float(render.motion_blur_shutter)
    if not shutter > 0.0:
        return None
    frame, subframe = scene.frame_current, float(scene.frame_subframe)
    opening, closing = shutter_interval(frame + subframe, shutter,
                                        getattr(render, "motion_blur_position", "CENTER"))
    warn_if_shutter_curve(render, report)
    deforming = may_deform(depsgraph)
    ends = []
    try:
        for time in (opening, closing):
            whole = math.floor(time)
            set_time(int(whole), float(time - whole))
            ends.append(snapshot(depsgraph, deforming))
    finally:
        set_time(frame, subframe)
    (start, lights0, camera0, shape0), (end, lights1, camera1, shape1) = ends
    warn_not_modelled(report, deforming, shape0, shape1, lights0, lights1)
    return motion_of(geometry, start, end, camera0, camera1)


def motion_of(geometry, start, end, camera0, camera1):
    """The Motion of the collector's parts and spheres from {key: matrix} at the shutter's
    ends; an instance missing at either end (it appears or vanishes) stands still."""
    keys = geometry.object_keys
    meshes = []
    for local, matrix, slots, object_id in geometry.parts:
        key = keys[object_id]
        a, b = start.get(key, matrix), end.get(key, matrix)
        if key not in start or key not in end or np.array_equal(a, b):
            continue
        meshes.append(MovingMesh(local, a, b, slots, object_id))
    sphere_start = sphere_end = None
    if geometry.sphere_parts:
        pairs = [(start.get(keys[i], m), end.get(keys[i], m))
                 if keys[i] in start and keys[i] in end else (m, m)
                 for m, _, i, _ in geometry.sphere_parts]
        sphere_start = np.array([a for a, _ in pairs])
        sphere_end = np.array([b for _, b in pairs])
    motion = Motion(meshes=meshes, sphere_start=sphere_start, sphere_end=sphere_end,
                    camera_start=camera0, camera_end=camera1)
    return motion if motion.moves() else None


def warn_if_shutter_curve(render, report):
    """The shutter's curve (how open it is over time) is a box in Lumina: say so when the
    scene's curve is not flat."""
    curve = getattr(render, "motion_blur_shutter_curve", None)
    if curve is None or not len(curve.curves):
        return
    levels = {round(float(point.location[1]), 6) for point in curve.curves[0].points}
    if len(levels) > 1:
        report.warn("motion blur: the shutter curve is not modelled; Lumina's shutter is "
                    "fully open for its whole length (a flat curve)")


def warn_not_modelled(report, deforming, shape0, shape1, lights0, lights1):
    """One warning each for deforming meshes and moving lights, naming them."""
    deformed = sorted({deforming[key] for key in shape0
                       if key in shape1 and (shape0[key] is None or shape1[key] is None
                                             or shape0[key].shape != shape1[key].shape
                                             or not np.array_equal(shape0[key],
                                                                   shape1[key]))})
    if deformed:
        names = ", ".join(f"'{name}'" for name in deformed)
        report.warn(f"motion blur: {names} deform during the shutter (armature, shape key "
                    "or modifier); deformation blur is not modelled: they keep their shape "
                    "at the frame and blur only with their object's motion")
    moved = sorted(name for name in lights0 if name in lights1
                   and not np.array_equal(lights0[name], lights1[name]))
    if moved:
        names = ", ".join(f"'{name}'" for name in moved)
        report.warn(f"motion blur: lights {names} move during the shutter; light motion is "
                    "not modelled: they light the scene from where they are at the frame")
