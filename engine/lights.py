"""Sampling lights with a size: area lights, point and spot lights with a radius, suns with an
angle (docs/lights.md).

Each sampler takes the shaded points p (3, N) and one stratified sample (u, v) in [0, 1)^2
per point, and returns, as sample_light in engine/shading.py does for a hard light:
the unit direction to the sampled point of the light (3, N) float32, the distance to it
(N,) float64 (inf for a sun), and the irradiance scale (N,) float32: what multiplies the
light's `intensity` (Lights, engine/scene.py) and the receiver's cosine to give this sample's
estimate of the irradiance, radiance x cos' / (d^2 pdf) with the pdf in area measure, or
radiance / pdf in solid angle. Averaged over the k x k strata it estimates the light's
integral. Light vectors are float64, as for hard lights (a sample's value does not depend on
the other hits of its batch). Radiance, pdf and units follow Cycles 4.2-5.0
(intern/cycles/kernel/light/{area,point,spot,distant}.h, scene/light.cpp); each was checked
against Cycles numerically (tests/test_lights_cycles.py).
"""

import numpy as np

from .sampling import hash_uniform
from .scene import LIGHT_AREA, LIGHT_SPOT, LIGHT_SUN
from .vec import dot

_MASK = np.uint64(0xFFFFFFFFFFFFFFFF)
# Hash dimensions of light samples start here (camera jitter uses 0 and 1), two per light.
LIGHT_DIMENSION = 16


def _mix64(x):
    """SplitMix64's finaliser (Steele, Lea and Flood, OOPSLA 2014), as engine/sampling.py."""
    with np.errstate(over="ignore"):
        x = x ^ (x >> np.uint64(30))
        x = (x * np.uint64(0xBF58476D1CE4E5B9)) & _MASK
        x ^= x >> np.uint64(27)
        x = (x * np.uint64(0x94D049BB133111EB)) & _MASK
        x ^= x >> np.uint64(31)
    return x


def point_key(p):
    """A 64-bit hash of each shaded point's float64 coordinates (3, N) -> (N,) uint64.

    The shaded point identifies a camera sample's hit whatever batch, band or thread traced
    it (its value is batch-independent), so light samples keyed on it make images identical
    across thread counts and band sizes without carrying pixel ids through the bounces."""
    bits = np.ascontiguousarray(p, np.float64).view(np.uint64)
    with np.errstate(over="ignore"):
        key = _mix64(bits[0] + np.uint64(0x9E3779B97F4A7C15))
        key = _mix64(key ^ bits[1])
        return _mix64(key ^ bits[2])


def stratum_sample(seed, key, light, stratum, k):
    """(u, v) in stratum (i, j) = (stratum % k, stratum // k) of [0, 1)^2 cut into k x k
    cells, jittered by a counter-based hash of (seed, point key, stratum, light's dimension)
    (Cook, "Stochastic sampling in computer graphics", 1986: one jittered sample per
    stratum). Returns two (N,) float64 arrays."""
    i, j = stratum % k, stratum // k
    dimension = LIGHT_DIMENSION + 2 * int(light)
    ju = hash_uniform(seed, key, stratum, dimension)
    jv = hash_uniform(seed, key, stratum, dimension + 1)
    return (i + ju) / k, (j + jv) / k


def concentric_disk(u, v):
    """Shirley and Chiu's concentric map of [0, 1)^2 onto the unit disk (area-preserving, so
    square strata become disk strata of equal area; pbrt-v4 SampleUniformDiskConcentric,
    util/sampling.h). Returns x, y."""
    a, b = 2.0 * u - 1.0, 2.0 * v - 1.0
    horizontal = np.abs(a) > np.abs(b)
    big = np.where(horizontal, a, b)
    small = np.where(horizontal, b, a)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(big != 0.0, small / np.where(big != 0.0, big, 1.0), 0.0)
    theta = np.where(horizontal, np.pi / 4.0 * ratio, np.pi / 2.0 - np.pi / 4.0 * ratio)
    return big * np.cos(theta), big * np.sin(theta)


def orthonormal_basis(w):
    """Two unit vectors completing the unit vectors w (3, N) or (3,) to a right-handed
    frame, without branches (Duff et al., "Building an orthonormal basis, revisited",
    JCGT 2017; pbrt-v4 CoordinateSystem)."""
    sign = np.where(w[2] >= 0.0, 1.0, -1.0)
    a = -1.0 / (sign + w[2])
    b = w[0] * w[1] * a
    b1 = np.stack([1.0 + sign * w[0] * w[0] * a, sign * b, -sign * w[0]])
    b2 = np.stack([b, sign + w[1] * w[1] * a, -w[1]])
    return b1, b2


def cone_directions(w, one_minus_cos_max, u, v):
    """Uniform directions in the cone of half angle theta_max around the unit vectors w
    (pbrt-v4 SampleUniformCone; Cycles sample_uniform_cone). cos theta = 1 - u (1 - cos
    theta_max), with sin^2 theta from (1 - cos)(1 + cos), so cones of 1e-4 rad stay exact."""
    one_minus_cos = u * one_minus_cos_max
    cos_theta = 1.0 - one_minus_cos
    sin_theta = np.sqrt(np.maximum(one_minus_cos * (2.0 - one_minus_cos), 0.0))
    phi = 2.0 * np.pi * v
    b1, b2 = orthonormal_basis(w)
    if w.ndim == 1:
        w, b1, b2 = w[:, None], b1[:, None], b2[:, None]
    return (cos_theta * w + (sin_theta * np.cos(phi)) * b1 + (sin_theta * np.sin(phi)) * b2,
            cos_theta, sin_theta)


def sin_sqr_to_one_minus_cos(sin_sqr):
    """1 - cos from sin^2 without cancellation (Cycles util/math_base.h)."""
    return sin_sqr / (1.0 + np.sqrt(np.maximum(1.0 - sin_sqr, 0.0)))


def smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def spot_attenuation(cos_angle, cos_half, smooth):
    """Cycles' spot cone (kernel/light/spot.h): smoothstep((cos - cos_half) / smooth), where
    smooth = (1 - cos_half) * blend; a hard cut when blend is 0."""
    if smooth <= 0.0:
        return (cos_angle > cos_half).astype(np.float32)
    return smoothstep((cos_angle - cos_half) / smooth)


def spot_cone(lights, index, from_light):
    """Cycles' spot cone along float32 unit directions from the light (or its sampled
    point) to the shaded points, taken in the light's scaled frame (kernel/light/spot.h)."""
    local = lights.spot_frame[index].astype(np.float32) @ from_light
    cos_angle = local[2] / np.maximum(np.sqrt(dot(local, local)), np.float32(1e-30))
    return spot_attenuation(cos_angle, np.float32(lights.spot_cos_half[index]),
                            np.float32(lights.spot_smooth[index]))


def sample_light(lights, index, p):
    """A hard light (point or spot of radius 0, sun of angle 0): the unit direction to light
    `index` (3, N), the distance to it (N,; inf for a sun), and the irradiance scale (N,)
    that multiplies the light's colour (3,) on a surface facing it. One shadow ray."""
    n = p.shape[1]
    direction = lights.direction[index].astype(np.float32)
    if lights.kind[index] == LIGHT_SUN:
        to_light = np.repeat(-direction[:, None], n, axis=1)
        return to_light, np.full(n, np.inf, np.float32), np.ones(n, np.float32)
    # Float64 whatever p's type (float32 on triangles, float64 on spheres), so a sample's
    # value never depends on which other hits share its batch.
    delta = lights.position[index][:, None] - p.astype(np.float64)
    dist2 = dot(delta, delta)
    dist = np.sqrt(dist2)
    to_light = (delta / np.maximum(dist, 1e-300)).astype(np.float32)
    # Point and spot: intensity I (W/sr) gives irradiance I / d^2 (inverse-square law).
    scale = (1.0 / np.maximum(dist2, 1e-300)).astype(np.float32)
    if lights.kind[index] == LIGHT_SPOT:
        scale *= spot_cone(lights, index, -to_light)
    return to_light, dist, scale


def _towards(points, p):
    """Unit float32 directions from p to points (both float64 (3, N)), and the distances."""
    delta = points - p
    dist2 = dot(delta, delta)
    dist = np.sqrt(dist2)
    return delta / np.maximum(dist, 1e-300), dist, dist2


def sample_area_light(lights, index, p, u, v):
    """A point uniform over the area light's rectangle (u, v directly) or ellipse (the
    concentric disk map), pdf 1 / A. The light is one-sided, emitting along its direction
    (the object's -Z) with radiance L = I / A (Cycles area.h: eval_fac = 1 / (pi A) of the
    power); so the estimate is L cos' A / d^2 = I cos' / d^2, cos' at the light. Cycles'
    spread is taken at 180 degrees (export warns about others)."""
    if lights.ellipse[index]:
        x, y = concentric_disk(u, v)
        a, b = 0.5 * x, 0.5 * y
    else:
        a, b = u - 0.5, v - 0.5
    centre = lights.position[index][:, None]
    q = centre + lights.extent_u[index][:, None] * a + lights.extent_v[index][:, None] * b
    to_light, dist, dist2 = _towards(q, p)
    cos_light = -dot(lights.direction[index][:, None], to_light)
    scale = np.maximum(cos_light, 0.0) / np.maximum(dist2, 1e-300)
    return to_light.astype(np.float32), dist, scale.astype(np.float32)


def sample_disk_facing_point(lights, index, p, u, v):
    """Cycles' point and spot light with a radius r and Soft Falloff on (the default): a
    disk of radius r at the light, turned to face each shaded point, of radiance
    I / (pi r^2) (kernel/light/point.h, "ad-hoc radius based on oriented disk"; eval_fac =
    1 / (pi 4 pi r^2) of the power). Uniform over the disk (pdf 1 / (pi r^2)), the estimate
    is I cos' / d^2."""
    centre = lights.position[index][:, None]
    axis = p - centre  # the disk's normal: from the light to the shaded point
    axis /= np.maximum(np.sqrt(dot(axis, axis)), 1e-300)
    b1, b2 = orthonormal_basis(axis)
    x, y = concentric_disk(u, v)
    q = centre + lights.radius[index] * (x * b1 + y * b2)
    to_light, dist, dist2 = _towards(q, p)
    cos_light = -dot(axis, to_light)
    scale = np.maximum(cos_light, 0.0) / np.maximum(dist2, 1e-300)
    return to_light.astype(np.float32), dist, scale.astype(np.float32)


def sample_sphere_light(lights, index, p, ns, u, v):
    """A sphere light of radius r (Soft Falloff off) and radiance I / (pi r^2): outside the
    sphere, directions uniform in the cone of the visible cap (pdf 1 / (2 pi (1 - cos
    theta_max))), the hit distance by the law of cosines (Cycles kernel/light/point.h; pbrt-v4
    Sphere::Sample); inside it, uniform over the hemisphere around the shading normal ns
    (pdf 1 / (2 pi); Cycles takes the cosine-weighted one: the same integral)."""
    centre = lights.position[index][:, None]
    r = float(lights.radius[index])
    to_centre, d, d2 = _towards(centre, p)
    outside = d2 > r * r
    one_minus_cos_max = sin_sqr_to_one_minus_cos(np.minimum(r * r / np.maximum(d2, 1e-300),
                                                            1.0))
    cone, cos_theta, sin_theta = cone_directions(to_centre, one_minus_cos_max, u, v)
    hemisphere, _, _ = cone_directions(ns.astype(np.float64), np.ones_like(u), u, v)
    direction = np.where(outside, cone, hemisphere)
    cos_c = np.where(outside, cos_theta, dot(direction, to_centre))
    sin2_c = np.where(outside, sin_theta * sin_theta, np.maximum(1.0 - cos_c * cos_c, 0.0))
    chord = np.sqrt(np.maximum(r * r - d2 * sin2_c, 0.0))
    dist = np.where(outside, d * cos_c - chord, d * cos_c + chord)
    solid_angle = np.where(outside, 2.0 * np.pi * one_minus_cos_max, 2.0 * np.pi)
    scale = solid_angle / (np.pi * r * r)
    return direction.astype(np.float32), np.maximum(dist, 0.0), scale.astype(np.float32)


def sample_sun_cone(lights, index, n, u, v):
    """A sun of half angle h: directions uniform in the cone of half angle h around the
    direction to the sun (pdf 1 / (2 pi (1 - cos h))), radiance E / (pi sin^2 h) (Cycles
    kernel/light/distant.h, scene/light.cpp: eval_fac = 1 / (pi sin^2 h)); the estimate
    E 2 (1 - cos h) / sin^2 h = 2 E / (1 + cos h), so a fully visible cone gives E cos
    theta_0 on a surface, as a hard sun does."""
    h = float(lights.half_angle[index])
    one_minus_cos_h = 2.0 * np.sin(0.5 * h) ** 2
    w = -lights.direction[index]
    direction, _, _ = cone_directions(w, np.full(n, one_minus_cos_h), u, v)
    scale = np.full(n, 2.0 / (2.0 - one_minus_cos_h), np.float32)
    return direction.astype(np.float32), np.full(n, np.inf), scale


def sample_soft_light(lights, index, p, ns, u, v):
    """One stratified sample of soft light `index` for every shaded point: (to_light,
    dist, scale) as the samplers above return them, with a spot's cone applied."""
    kind = lights.kind[index]
    p = p.astype(np.float64)
    if kind == LIGHT_AREA:
        return sample_area_light(lights, index, p, u, v)
    if kind == LIGHT_SUN:
        return sample_sun_cone(lights, index, p.shape[1], u, v)
    if lights.sphere[index]:
        to_light, dist, scale = sample_sphere_light(lights, index, p, ns, u, v)
        inside = dot(lights.position[index][:, None] - p, lights.position[index][:, None] - p
                     ) <= lights.radius[index] ** 2
    else:
        to_light, dist, scale = sample_disk_facing_point(lights, index, p, u, v)
        inside = None
    if kind == LIGHT_SPOT:
        cone = spot_cone(lights, index, -to_light)
        # Inside a sphere spot Cycles applies no cone (spot.h: only when d^2 > r^2).
        scale = scale * (cone if inside is None else np.where(inside, np.float32(1.0), cone))
    return to_light, dist, scale
