"""Direct lighting: light sampling, shadow rays and the Blinn-Phong reflection model."""

import numpy as np

from .interaction import offset_ray_origin
from .scene import LIGHT_SPOT, LIGHT_SUN

# A shadow ray ends this fraction short of the light, as pbrt-v4's SpawnRayTo does
# (ShadowEpsilon), so geometry at the light's own position never occludes it.
SHADOW_EPSILON = 1e-4
INV_PI = 1.0 / np.pi


def dot(a, b):
    return np.einsum("ij,ij->i", a, b)


def smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def spot_attenuation(lights, index, to_light):
    """Cycles' spot cone (kernel/light/spot.h): smoothstep((cos - cos_half) / smooth), where
    smooth = (1 - cos_half) * blend; a hard cut when blend is 0."""
    cos_angle = -(to_light @ lights.direction[index])
    cos_half = lights.spot_cos_half[index]
    width = lights.spot_smooth[index]
    if width <= 0.0:
        return (cos_angle > cos_half).astype(np.float64)
    return smoothstep((cos_angle - cos_half) / width)


def sample_light(lights, index, p):
    """Direction to light `index`, the shadow ray's length, and the radiance scale it brings:
    incident irradiance on a surface facing the light, per channel (N, 3)."""
    n = len(p)
    colour = lights.intensity[index].astype(np.float64)
    if lights.kind[index] == LIGHT_SUN:
        to_light = np.broadcast_to(-lights.direction[index], (n, 3)).copy()
        return to_light, np.full(n, np.inf), np.broadcast_to(colour, (n, 3))
    delta = lights.position[index] - p
    dist2 = dot(delta, delta)
    dist = np.sqrt(dist2)
    to_light = delta / np.maximum(dist, 1e-300)[:, None]
    # Point and spot: intensity I (W/sr) gives irradiance I / d^2 (inverse-square law).
    scale = 1.0 / np.maximum(dist2, 1e-300)
    if lights.kind[index] == LIGHT_SPOT:
        scale = scale * spot_attenuation(lights, index, to_light)
    return to_light, dist, colour[None, :] * scale[:, None]


def spawn_shadow_rays(si, to_light, dist):
    """Origins offset off the surface towards the light, and where each ray must stop."""
    origins = offset_ray_origin(si.p, si.p_error, si.ng, to_light)
    t_max = np.where(np.isfinite(dist), dist * (1.0 - SHADOW_EPSILON), np.inf)
    return origins, t_max


def blinn_phong(materials, si, to_light):
    """Normalised Blinn-Phong BRDF times the cosine, per channel (N, 3).

    f = kd / pi + ks (s + 8) / (8 pi) (n.h)^s (Akenine-Moeller et al., "Real-Time Rendering",
    4th ed., eq. 9.59's normalisation), so kd is the albedo a diffuse Cycles surface has.
    """
    cos_l = np.maximum(dot(si.ns, to_light), 0.0)
    m = si.material
    kd = materials.diffuse[m].astype(np.float64)
    f = kd * INV_PI
    ks = materials.specular[m]
    lobe = ks.any(axis=1)
    if lobe.any():
        h = si.wo[lobe] + to_light[lobe]
        h /= np.maximum(np.linalg.norm(h, axis=1, keepdims=True), 1e-300)
        s = materials.shininess[m[lobe]].astype(np.float64)
        cos_h = np.maximum(dot(si.ns[lobe], h), 0.0)
        spec = (s + 8.0) / (8.0 * np.pi) * cos_h ** s
        f[lobe] += ks[lobe] * spec[:, None]
    return f * cos_l[:, None]


def direct_lighting(scene, accel, si):
    """Sum over lights of Blinn-Phong times unoccluded irradiance, plus emission and ambient
    (albedo x world colour: what a uniform world gives an unoccluded diffuse surface)."""
    mats = scene.materials
    m = si.material
    radiance = mats.emission[m].astype(np.float64)
    radiance += (mats.ambient[m, None] * mats.diffuse[m]) * scene.world_color
    for index in range(len(scene.lights)):
        to_light, dist, irradiance = sample_light(scene.lights, index, si.p)
        # Only lights in front of the geometric surface, with light to give, get a ray.
        lit = (dot(si.ng, to_light) > 0.0) & (irradiance.max(axis=1) > 0.0)
        if not lit.any():
            continue
        rows = np.flatnonzero(lit)
        if scene.settings.shadows:
            sub = _take(si, rows)
            origins, t_max = spawn_shadow_rays(sub, to_light[rows], dist[rows])
            blocked = accel.occluded(origins, to_light[rows], t_max)
            rows = rows[~blocked]
        if len(rows) == 0:
            continue
        sub = _take(si, rows)
        radiance[rows] += blinn_phong(mats, sub, to_light[rows]) * irradiance[rows]
    return radiance


def _take(si, rows):
    """The interactions at `rows` (a light's shadow rays are traced only where needed)."""
    return type(si)(**{name: getattr(si, name)[rows] for name in si.__dataclass_fields__})
