"""Camera rays: film positions to world-space rays, as Blender and Cycles project them."""

import math

import numpy as np

from .scene import Camera


def view_plane(width, height, sensor_width, sensor_height, sensor_fit, lens=None,
               ortho_scale=None, shift=(0.0, 0.0), pixel_aspect=(1.0, 1.0), zoom=1.0,
               offset=(0.0, 0.0)):
    """The view plane of a Blender camera: (plane_min, plane_max) at distance 1 (perspective)
    or in world units (orthographic).

    Follows BKE_camera_params_compute_viewplane (Blender's source, camera.cc): the sensor fits
    the larger image side under 'AUTO', shift is in units of that side, and the pixel aspect
    stretches y by aspect_y / aspect_x. zoom and offset are a viewport's camera view
    (camera_zoom_factor, RegionView3D.view_camera_offset): the plane grows by zoom about its
    shifted centre and moves by 2 * offset times the image size, as
    BKE_camera_params_from_view3d sets them (equal to Cycles' blender_camera_viewplane).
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
    dx = shift[0] * viewfac + 2.0 * offset[0] * width
    dy = shift[1] * viewfac + 2.0 * offset[1] * height
    half_x, half_y = 0.5 * width * zoom, 0.5 * ycor * height * zoom
    plane_min = ((-half_x + dx) * pixsize, (-half_y + dy) * pixsize)
    plane_max = ((half_x + dx) * pixsize, (half_y + dy) * pixsize)
    return plane_min, plane_max


def camera_zoom_factor(view_camera_zoom):
    """How much more than the camera's frame a viewport's camera view shows, from
    RegionView3D.view_camera_zoom: 1 / BKE_screen_view3d_zoom_to_fac, where the factor is
    (sqrt 2 + zoom / 50)^2 / 4 (Blender's screen.cc; Cycles' 'magic zoom formula' in
    blender/camera.cpp is the same). Zoom 0 shows twice the frame's width."""
    return 4.0 / (math.sqrt(2.0) + view_camera_zoom / 50.0) ** 2


def window_view_plane(window_matrix):
    """(plane_min, plane_max, orthographic, clip_start, clip_end) of an OpenGL projection
    matrix (RegionView3D.window_matrix, rows as mathutils prints them), as Blender's
    perspective_m4 / orthographic_m4 build it from a view plane and clip distances.

    Perspective: m00 = 2n / (r - l), m02 = (r + l) / (r - l), m22 = -(f + n) / (f - n),
    m23 = -2fn / (f - n), so the plane at distance 1 spans (m02 -+ 1) / m00 and
    n = m23 / (m22 - 1), f = m23 / (m22 + 1). Orthographic: m00 = 2 / (r - l),
    m03 = -(r + l) / (r - l), m22 = -2 / (f - n), m23 = -(f + n) / (f - n).
    """
    m = np.asarray(window_matrix, np.float64).reshape(4, 4)
    orthographic = abs(m[3, 3] - 1.0) < 1e-6 and abs(m[3, 2]) < 1e-6
    with np.errstate(divide="ignore", invalid="ignore"):  # a degenerate matrix: non-finite
        return _window_view_plane(m, orthographic)


def _window_view_plane(m, orthographic):
    if orthographic:
        x = ((-1.0 - m[0, 3]) / m[0, 0], (1.0 - m[0, 3]) / m[0, 0])
        y = ((-1.0 - m[1, 3]) / m[1, 1], (1.0 - m[1, 3]) / m[1, 1])
        near, far = (m[2, 3] + 1.0) / m[2, 2], (m[2, 3] - 1.0) / m[2, 2]
    else:
        x = ((m[0, 2] - 1.0) / m[0, 0], (m[0, 2] + 1.0) / m[0, 0])
        y = ((m[1, 2] - 1.0) / m[1, 1], (m[1, 2] + 1.0) / m[1, 1])
        near, far = m[2, 3] / (m[2, 2] - 1.0), m[2, 3] / (m[2, 2] + 1.0)
    return (x[0], y[0]), (x[1], y[1]), orthographic, float(near), float(far)


def window_camera(view_matrix, window_matrix, width, height, clip=None):
    """The Camera of a 3D viewport's free (perspective or orthographic) view, from its view
    matrix (world to view) and window matrix, for a film of width x height pixels.

    clip: (start, end) as the viewport has them (Cycles reads View3D.clip_start / clip_end,
    halved and mirrored for an orthographic view); the window matrix's own are float32
    and lose digits as end / start grows (m22 + 1 is about 2 start / end), so they are
    only the fallback.
    """
    plane_min, plane_max, orthographic, near, far = window_view_plane(window_matrix)
    if clip is not None:
        near, far = float(clip[0]), float(clip[1])
    if not np.isfinite([*plane_min, *plane_max, near, far]).all() or far <= near:
        raise ValueError("the viewport's projection is degenerate; reset the view "
                         "(View > Frame All) or its clip distances")
    cam_to_world = np.linalg.inv(np.asarray(view_matrix, np.float64).reshape(4, 4))
    return Camera(cam_to_world=cam_to_world, width=int(width), height=int(height),
                  plane_min=plane_min, plane_max=plane_max, orthographic=orthographic,
                  clip_start=near, clip_end=far)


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


def region_pixel_centres(x0, y0, x1, y1):
    """Pixel-centre film coordinates of a region (x0, y0, x1, y1), row-major with row 0 at
    the bottom."""
    xs = np.arange(x0, x1, dtype=np.float64) + 0.5
    ys = np.arange(y0, y1, dtype=np.float64) + 0.5
    return np.tile(xs, len(ys)), np.repeat(ys, len(xs))


def scaled_resolution(width, height, percentage):
    """The frame in pixels after the resolution percentage, in Blender's integer arithmetic
    (BKE_render_resolution: size * percentage / 100; a float scale gives 28 for 29 % of
    100, because 100 * 0.29 = 28.999...)."""
    return (max(1, width * percentage // 100), max(1, height * percentage // 100))


def border_region(border_x, border_y, width, height):
    """The pixels (x0, y0, x1, y1), y from the bottom, of a render border given as
    (min, max) fractions of the frame, or the whole frame when the border is empty. Pixel
    edges are Blender's own (render_init_from_main: float border x int size, truncated to
    int), so the region fills exactly the render result Blender hands the engine."""
    def edge(fraction, size):
        return int(np.float32(fraction) * np.float32(size))

    x0, x1 = edge(border_x[0], width), edge(border_x[1], width)
    y0, y1 = edge(border_y[0], height), edge(border_y[1], height)
    if x1 <= x0 or y1 <= y0:
        return (0, 0, width, height)
    return (x0, y0, x1, y1)
