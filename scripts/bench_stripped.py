"""Benchmark only: the diffuse-only scene rendered by a pipeline stripped by hand to camera
rays and shadow rays, on the Accelerator and a Film directly (no ShadingPlan, no
SurfaceInteraction, no CameraSamples, no secondary-ray stage, no edge-detection data).

It computes the same image as Lumina for a scene of Lambertian triangles lit by point and
sun lights (one centre ray per pixel), reusing only the engine's geometry formulas (pbrt-v4's
error bound and ray offset, smooth normals, the shadow-terminator lift), so what Lumina
spends beyond it is the cost of stages the scene does not need (issue 9's target: at most
1.1x). scripts/bench.py runs it beside Lumina and checks that the images agree."""

import time

import numpy as np

from engine.tracer.accel import Accelerator
from engine.tracer.bands import split_into_bands
from engine.tracer.camera import generate_camera_rays, region_pixel_centres
from engine.tracer.film import Film
from engine.tracer.interaction import (
    gamma,
    offset_ray_origin,
    shading_normals,
    terminator_safe_point,
)
from engine.tracer.scene import LIGHT_POINT, LIGHT_SUN
from engine.tracer.vec import dot

# pbrt-v4's ShadowEpsilon, as Lumina's shadow rays use it.
SHADOW_EPSILON = 1e-4


def check_supported(scene):
    """The stripped pipeline knows diffuse triangles, point and sun lights, nothing else."""
    mats = scene.materials
    if len(scene.spheres) or mats.specular.any() or mats.mirror.any() \
            or mats.transmission.any() or mats.emission.any():
        raise ValueError("the stripped pipeline renders diffuse-only triangle scenes")
    if not np.isin(scene.lights.kind, (LIGHT_POINT, LIGHT_SUN)).all():
        raise ValueError("the stripped pipeline knows point and sun lights only")


def shade_band(scene, accel, albedo, ambient, px, py):
    """Radiance (3, N) and depth (N,) of the centre rays through (px, py)."""
    origins, directions, t_max, cos_axis = generate_camera_rays(scene.camera, px, py)
    hits = accel.intersect(origins, directions, t_max, kind="camera")
    n = len(px)
    world = scene.world_color.astype(np.float32)
    rgb = np.repeat(world[:, None], n, axis=1)
    depth = np.full(n, np.inf, np.float32)
    rows = np.flatnonzero(hits.prim >= 0)
    if len(rows) == 0:
        return rgb, depth
    cam = scene.camera
    depth[rows] = (hits.t[rows] + cam.clip_start / cos_axis[rows]) * cos_axis[rows]
    tri, prim = accel.triangles, hits.prim[rows]
    u, v = hits.u[rows], hits.v[rows]
    corners = tri.corners[:, prim]
    b0 = np.float32(1.0) - u - v
    bp0, bp1, bp2 = b0 * corners[0:3], u * corners[3:6], v * corners[6:9]
    p = bp0 + bp1 + bp2
    p_error = np.float32(gamma(7)) * (np.abs(bp0) + np.abs(bp1) + np.abs(bp2))
    wo = (-directions[:, rows]).astype(np.float32)
    ng = tri.normal[:, prim]
    ng *= np.where(dot(ng, wo) >= 0.0, np.float32(1.0), np.float32(-1.0))
    ns = shading_normals(tri, prim, b0, u, v, ng)
    lifted = terminator_safe_point(tri, prim, p, corners, (b0, u, v), ns)
    shadow_origins = np.ascontiguousarray(offset_ray_origin(lifted, p_error, ng, ng).T)
    irradiance = np.zeros((3, len(rows)), np.float32)
    lights = scene.lights
    for i in range(len(lights)):
        if lights.kind[i] == LIGHT_SUN:
            to_light = np.repeat(-lights.direction[i].astype(np.float32)[:, None],
                                 len(rows), axis=1)
            t_shadow = np.full(len(rows), np.inf)
            scale = np.float32(1.0)
        else:
            delta = lights.position[i][:, None] - p.astype(np.float64)
            dist2 = dot(delta, delta)
            dist = np.sqrt(dist2)
            to_light = (delta / np.maximum(dist, 1e-300)).astype(np.float32)
            t_shadow = dist * np.float32(1.0 - SHADOW_EPSILON)
            scale = (1.0 / np.maximum(dist2, 1e-300)).astype(np.float32)
        cosine = dot(ns, to_light)
        lit = cosine > 0.0
        blocked = accel.occluded(shadow_origins, to_light.T, np.where(lit, t_shadow, -1.0),
                                 live=int(np.count_nonzero(lit)))
        weight = np.where(lit & ~blocked, cosine * scale, np.float32(0.0))
        irradiance += lights.intensity[i].astype(np.float32)[:, None] * weight
    kd = albedo[:, scene.face_material[prim]]
    radiance = kd * np.float32(1.0 / np.pi) * irradiance
    radiance += (ambient[scene.face_material[prim]] * kd) * world[:, None]
    rgb[:, rows] = radiance
    return rgb, depth


def render_stripped(scene, accel=None):
    """One thread, band by band as Lumina cuts them; returns (film, seconds, accel)."""
    check_supported(scene)
    accel = accel or Accelerator(scene)
    film = Film(scene.camera.region)
    albedo = np.ascontiguousarray(scene.materials.diffuse.T, np.float32)
    ambient = np.asarray(scene.materials.ambient, np.float32)
    start = time.perf_counter()
    for band in split_into_bands(scene.camera.region, scene.settings.chunk_rays):
        px, py = region_pixel_centres(band.x0, band.y0, band.x1, band.y1)
        rgb, depth = shade_band(scene, accel, albedo, ambient, px, py)
        pixels = film.band(band.y0, band.y1)
        film.rgb_sum[:, pixels] = np.maximum(rgb, np.float32(0.0))
        film.alpha_sum[pixels] = 1.0
        film.count[pixels] = 1.0
        film.depth[pixels] = depth
    return film, time.perf_counter() - start, accel
