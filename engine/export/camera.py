"""Cameras -> Camera: the scene camera of a final render (resolution, border, sensor fit,
shift, pixel aspect) and the camera of a 3D viewport (its own matrices, or the scene camera
framed by the view's zoom and offset). The projection maths is the tracer's (tracer/camera.py).
"""

import numpy as np

from ..tracer.camera import (
    border_region,
    camera_zoom_factor,
    scaled_resolution,
    view_plane,
    window_camera,
)
from ..tracer.scene import Camera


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
    whole region, scaled by the view's zoom and moved by its offset (tracer/camera.py)."""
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
