"""Camera rays: film positions to world-space rays, as Blender and Cycles project them."""

import numpy as np


def view_plane(width, height, sensor_width, sensor_height, sensor_fit, lens=None,
               ortho_scale=None, shift=(0.0, 0.0), pixel_aspect=(1.0, 1.0)):
    """The view plane of a Blender camera: (plane_min, plane_max) at distance 1 (perspective)
    or in world units (orthographic).

    Follows BKE_camera_params_compute_viewplane (Blender's source, camera.cc): the sensor fits
    the larger image side under 'AUTO', shift is in units of that side, and the pixel aspect
    stretches y by aspect_y / aspect_x.
    """
    aspx, aspy = pixel_aspect
    ycor = aspy / aspx
    fit = sensor_fit
    if fit == "AUTO":
        sensor = sensor_width
        fit = "HORIZONTAL" if aspx * width >= aspy * height else "VERTICAL"
    else:
        sensor = sensor_width if fit == "HORIZONTAL" else sensor_height
    viewfac = width if fit == "HORIZONTAL" else ycor * height
    if ortho_scale is not None:
        pixsize = ortho_scale / viewfac
    else:
        pixsize = sensor / lens / viewfac
    dx = shift[0] * viewfac
    dy = shift[1] * viewfac
    plane_min = ((-0.5 * width + dx) * pixsize, (-0.5 * ycor * height + dy) * pixsize)
    plane_max = ((0.5 * width + dx) * pixsize, (0.5 * ycor * height + dy) * pixsize)
    return plane_min, plane_max


def film_to_camera(camera, px, py):
    """Film coordinates in pixels (x right, y up from the bottom edge) to view-plane points."""
    (x0, y0), (x1, y1) = camera.plane_min, camera.plane_max
    sx = x0 + (x1 - x0) * (np.asarray(px, np.float64) / camera.width)
    sy = y0 + (y1 - y0) * (np.asarray(py, np.float64) / camera.height)
    return sx, sy


def generate_camera_rays(camera, px, py):
    """World-space rays through film points, as (3, N) float64 origins and unit directions,
    with t_max and cos_axis (N,).

    Rays start on the clip-start plane and end on the clip-end plane, as Cycles clips them
    (camera_sample_perspective: the near clip is a plane, so t scales with 1 / cos).
    cos_axis is the cosine between each ray and the camera's viewing axis, which turns a ray
    distance into the depth along the axis.
    """
    sx, sy = film_to_camera(camera, px, py)
    m = camera.cam_to_world
    rot, eye = m[:3, :3], m[:3, 3]
    n = sx.shape[0]
    if camera.orthographic:
        z = -camera.clip_start
        origins = rot[:, :1] * sx + rot[:, 1:2] * sy + (rot[:, 2] * z + eye)[:, None]
        axis = -rot[:, 2] / np.linalg.norm(rot[:, 2])
        directions = np.repeat(axis[:, None], n, axis=1)
        t_max = np.full(n, camera.clip_end - camera.clip_start)
        return origins, directions, t_max, np.ones(n)
    # Float64: analytic spheres are intersected from these rays exactly (a sphere of radius
    # 1e-3 seen from 1e4 away needs more than float32's 7 digits); Embree gets a float32 copy.
    inv_len = 1.0 / np.sqrt(sx * sx + sy * sy + 1.0)  # rot is orthonormal
    directions = (rot[:, :1] * sx + rot[:, 1:2] * sy - rot[:, 2:3]) * inv_len
    cos_axis = inv_len
    origins = eye[:, None] + directions * (camera.clip_start / cos_axis)
    t_max = (camera.clip_end - camera.clip_start) / cos_axis
    return origins, directions, t_max, cos_axis


def tile_pixel_centres(x0, y0, x1, y1):
    """Pixel-centre film coordinates of a tile, row-major with row 0 at the bottom."""
    xs = np.arange(x0, x1, dtype=np.float64) + 0.5
    ys = np.arange(y0, y1, dtype=np.float64) + 0.5
    return np.tile(xs, len(ys)), np.repeat(ys, len(xs))
