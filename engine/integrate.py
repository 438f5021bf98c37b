"""The wavefront Whitted integrator: camera rays -> hits -> direct light with shadow rays.

All rays of a batch live in structure-of-arrays numpy arrays; Python loops run over lights
(in shading) and over batches, never over rays. Only rays that are still alive are carried
from one stage to the next.
"""

from dataclasses import dataclass

import numpy as np

from .camera import generate_camera_rays
from .interaction import triangle_interaction
from .shading import ShadingPlan, direct_lighting


@dataclass
class CameraSamples:
    """What one camera ray through each film position brought back."""

    rgb: np.ndarray  # (3, N) float32 linear radiance
    alpha: np.ndarray  # (N,) float32: 1 where a surface was hit, or everywhere when opaque
    depth: np.ndarray  # (N,) float32 distance along the camera axis; inf where nothing was hit
    prim: np.ndarray  # (N,) int32 triangle hit, -1 for none


def trace_camera_samples(scene, accel, px, py, plan=None):
    """Radiance along camera rays through film points (px, py), in pixels from the bottom."""
    plan = plan or ShadingPlan(scene)
    origins, directions, t_max, cos_axis = generate_camera_rays(scene.camera, px, py)
    hits = accel.intersect(origins, directions, t_max, kind="camera")
    n = len(px)
    hit = hits.hit
    background = 0.0 if scene.settings.film_transparent else scene.world_color[:, None]
    rgb = np.empty((3, n), np.float32)
    rgb[:] = background
    depth = np.full(n, np.inf, np.float32)
    rows = np.flatnonzero(hit)
    if len(rows) and scene.settings.output == "DEPTH":
        depth[rows] = camera_depth(scene.camera, hits.t[rows], cos_axis[rows])
    elif len(rows):
        si = triangle_interaction(accel.triangles, scene.face_material, hits.prim[rows],
                                  hits.u[rows], hits.v[rows], directions[:, rows],
                                  hits.t[rows])
        rgb[:, rows] = direct_lighting(scene, accel, si, plan)
        depth[rows] = camera_depth(scene.camera, hits.t[rows], cos_axis[rows])
    alpha = hit.astype(np.float32) if scene.settings.film_transparent else np.ones(n, np.float32)
    return CameraSamples(rgb=sanitize(rgb), alpha=alpha, depth=depth, prim=hits.prim)


def camera_depth(camera, t, cos_axis):
    """Distance along the camera's viewing axis (Cycles' Depth): the ray distance from the
    camera, clip start included, times the cosine to the axis."""
    start = camera.clip_start / (1.0 if camera.orthographic else cos_axis)
    return (t + start) * cos_axis


def sanitize(rgb):
    """No NaN or Inf ever reaches the film: such a sample becomes black, and negative
    radiance is clipped (the tests expect neither to occur)."""
    return np.maximum(np.nan_to_num(rgb, nan=0.0, posinf=0.0, neginf=0.0), np.float32(0.0))
