"""Cameras -> Camera: the scene camera of a final render (resolution, border, sensor fit,
shift, pixel aspect) and the camera of a 3D viewport (its own matrices, or the scene camera
framed by the view's zoom and offset). The projection maths is the tracer's (tracer/camera.py).
"""

import math

import numpy as np

from ..tracer.camera import (
    border_region,
    camera_zoom_factor,
    scaled_resolution,
    view_plane,
    window_camera,
)
from ..tracer.scene import Camera
from .report import ExportReport


def render_resolution(render):
    """The frame in pixels after the resolution percentage."""
    return scaled_resolution(render.resolution_x, render.resolution_y,
                             render.resolution_percentage)


def render_region(render, width, height):
    """The render region (border) in pixels, y from the bottom, or the whole frame."""
    if not render.use_border:
        return (0, 0, width, height)
    return border_region((render.border_min_x, render.border_max_x),
                         (render.border_min_y, render.border_max_y), width, height)


def export_camera(scene, depsgraph, report=None):
    """The scene camera: its projection, and its depth of field (camera.dof) as Cycles
    reads it. What Lumina does not model (panoramic and custom cameras, rolling shutter,
    stereoscopy, a light or an empty as the camera) is reported, with what renders instead."""
    if scene.camera is None:
        raise ValueError("the scene has no active camera; add a camera and make it active "
                         "(Scene Properties > Camera)")
    report = report if report is not None else ExportReport()
    cam_ob = scene.camera.evaluated_get(depsgraph)
    render = scene.render
    width, height = render_resolution(render)
    matrix = np.array(cam_ob.matrix_world, dtype=np.float64)
    # Cycles ignores the camera object's scale (transform_clear_scale in blender/camera.cpp).
    matrix[:3, :3] /= np.linalg.norm(matrix[:3, :3], axis=0, keepdims=True)
    region = render_region(render, width, height)
    pixel_aspect = (render.pixel_aspect_x, render.pixel_aspect_y)
    warn_unmodelled_render_camera(scene, report)
    if cam_ob.type != "CAMERA":
        return stand_in_camera(cam_ob, matrix, width, height, pixel_aspect, region, report)
    cam = cam_ob.data
    warn_unmodelled_camera_type(cam, report)
    orthographic = cam.type == "ORTHO"
    plane_min, plane_max = view_plane(
        width, height, cam.sensor_width, cam.sensor_height, cam.sensor_fit,
        lens=cam.lens, ortho_scale=cam.ortho_scale if orthographic else None,
        shift=(cam.shift_x, cam.shift_y), pixel_aspect=pixel_aspect)
    return Camera(cam_to_world=matrix, width=width, height=height, plane_min=plane_min,
                  plane_max=plane_max, orthographic=orthographic, clip_start=cam.clip_start,
                  clip_end=cam.clip_end, region=region,
                  **depth_of_field(cam, matrix, orthographic, depsgraph, report))


# Cycles' BlenderCamera defaults (blender/camera.cpp), for an object that is not a camera.
DEFAULT_LENS, DEFAULT_SENSOR = 50.0, (36.0, 24.0)
DEFAULT_CLIP = (1e-5, 1e5)


def stand_in_camera(cam_ob, matrix, width, height, pixel_aspect, region, report):
    """A light or an empty as the scene camera, as Cycles renders it: a perspective camera
    from the object's place with Cycles' default lens, or for a spot light the lens whose
    view fits the cone (16 / tan(spot_size / 2), blender_camera_from_object)."""
    lens = DEFAULT_LENS
    spot = getattr(cam_ob.data, "spot_size", None) if cam_ob.type == "LIGHT" else None
    if spot is not None and math.tan(0.5 * spot) > 0.0:
        lens = 16.0 / math.tan(0.5 * spot)
    report.warn(f"the active camera '{cam_ob.name}' is a {cam_ob.type.lower()} object, not a "
                f"camera: it renders as a {lens:.3g} mm perspective camera from its place "
                "(as Cycles); make a camera object active for its own lens")
    plane_min, plane_max = view_plane(width, height, *DEFAULT_SENSOR, "AUTO", lens=lens,
                                      pixel_aspect=pixel_aspect)
    return Camera(cam_to_world=matrix, width=width, height=height, plane_min=plane_min,
                  plane_max=plane_max, clip_start=DEFAULT_CLIP[0], clip_end=DEFAULT_CLIP[1],
                  region=region)


PANORAMA_NAMES = {"EQUIRECTANGULAR": "equirectangular",
                  "EQUIANGULAR_CUBEMAP_FACE": "equiangular cubemap face",
                  "MIRRORBALL": "mirror ball", "FISHEYE_EQUIDISTANT": "fisheye equidistant",
                  "FISHEYE_EQUISOLID": "fisheye equisolid",
                  "FISHEYE_LENS_POLYNOMIAL": "fisheye lens polynomial",
                  "CENTRAL_CYLINDRICAL": "central cylindrical"}


def warn_unmodelled_camera_type(cam, report):
    """Panoramic and custom (OSL) cameras render as the perspective camera of their lens,
    as the viewport draws them, with a warning instead of a silent pinhole image."""
    if cam.type == "PANO":
        kind = PANORAMA_NAMES.get(cam.panorama_type, cam.panorama_type.lower())
        report.warn(f"panoramic cameras ({kind}) are not modelled: the camera renders as a "
                    f"perspective camera with its {cam.lens:.3g} mm lens and sensor")
    elif cam.type == "CUSTOM":
        report.warn("custom (OSL) cameras are not modelled: the camera renders as a "
                    f"perspective camera with its {cam.lens:.3g} mm lens and sensor")


def warn_unmodelled_render_camera(scene, report):
    """Scene-wide camera effects Lumina does not model: a rolling shutter (Cycles' own
    setting, which acts only with motion blur) and stereoscopic views."""
    cycles = getattr(scene, "cycles", None)
    rolling = getattr(cycles, "rolling_shutter_type", "NONE") if cycles is not None else "NONE"
    if rolling != "NONE" and scene.render.use_motion_blur:
        report.warn("a rolling shutter (Cycles' Motion Blur > Rolling Shutter) is not "
                    "modelled: every row of the image sees the same instant")
    if scene.render.use_multiview:
        report.warn("stereoscopy (Output > Stereoscopy) is not modelled: every view renders "
                    "the scene camera itself")


def depth_of_field(cam, matrix, orthographic, depsgraph, report):
    """The Camera fields of camera.dof, as Cycles' blender_camera_from_object reads them:
    aperture radius focal length / (2 F-stop) in scene units (lens in mm * 1e-3), or
    1 / (2 F-stop) for an orthographic camera; the focus object's distance along the
    camera's viewing axis (a bone's head when a focus bone is named), else the focus
    distance; blades, rotation and anamorphic ratio as they are. {} without depth of
    field."""
    dof = cam.dof
    if not dof.use_dof:
        return {}
    fstop = max(float(dof.aperture_fstop), 1e-5)
    size = (1.0 if orthographic else cam.lens * 1e-3) / (2.0 * fstop)
    focus = focus_distance(dof, matrix, depsgraph)
    ratio = float(dof.aperture_ratio)
    fields = dict(aperture_size=size, focus_distance=focus,
                  aperture_blades=int(dof.aperture_blades),
                  aperture_rotation=float(dof.aperture_rotation), aperture_ratio=ratio)
    if not np.isfinite([size, focus, ratio, fields["aperture_rotation"]]).all() or ratio <= 0:
        report.warn("the camera's depth of field has a value that is not a finite number "
                    "(a driver?): it renders without depth of field")
        return {}
    if focus < 1e-5:
        report.warn("the camera's focus distance is 0 (or its focus object is at the "
                    "camera): nothing is in focus, as Cycles renders it")
    # Cycles clamps the focus distance to 1e-5 (scene/camera.cpp).
    fields["focus_distance"] = max(focus, 1e-5)
    return fields


def focus_distance(dof, matrix, depsgraph):
    """The distance in focus: the focus object's (or its focus bone's) distance along the
    camera's viewing axis, |dot(z axis, camera - target)|, as Cycles'
    blender_camera_focal_distance; the focus distance without a focus object."""
    target = dof.focus_object
    if target is None:
        return float(dof.focus_distance)
    target = target.evaluated_get(depsgraph)
    placement = np.array(target.matrix_world, np.float64)
    pose = getattr(target, "pose", None)
    if pose is not None and dof.focus_subtarget:
        bone = pose.bones.get(dof.focus_subtarget)
        if bone is not None:
            placement = placement @ np.array(bone.matrix, np.float64)
    axis = matrix[:3, 2] / np.linalg.norm(matrix[:3, 2])
    return float(abs(axis @ (matrix[:3, 3] - placement[:3, 3])))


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
    whole region, scaled by the view's zoom and moved by its offset (tracer/camera.py), and
    its depth of field, as Cycles' viewport shows it in camera view."""
    cam_ob = obj.evaluated_get(depsgraph)
    cam = cam_ob.data
    orthographic = cam.type == "ORTHO"
    plane_min, plane_max = view_plane(
        width, height, cam.sensor_width, cam.sensor_height, cam.sensor_fit, lens=cam.lens,
        ortho_scale=cam.ortho_scale if orthographic else None,
        shift=(cam.shift_x, cam.shift_y),
        zoom=camera_zoom_factor(region_data.view_camera_zoom),
        offset=tuple(region_data.view_camera_offset))
    matrix = np.array(cam_ob.matrix_world, np.float64)
    # The viewport has no report to show; F12 says what is wrong with the lens.
    lens = depth_of_field(cam, matrix, orthographic, depsgraph, ExportReport())
    return Camera(cam_to_world=matrix, width=int(width),
                  height=int(height), plane_min=plane_min, plane_max=plane_max,
                  orthographic=orthographic, clip_start=cam.clip_start,
                  clip_end=cam.clip_end, **lens)
