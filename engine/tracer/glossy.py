"""Glossy reflection and refraction: rough mirrors and frosted glass by distributed ray tracing
(Cook, Porter and Carpenter, "Distributed Ray Tracing", SIGGRAPH 1984).

The lobe is GGX (Trowbridge-Reitz) with alpha = roughness^2, as Cycles' microfacet closures
(intern/cycles/kernel/closure/bsdf_microfacet.h). Microfacet normals m are drawn from the
distribution of normals visible from the outgoing direction (Heitz 2018, "Sampling the GGX
Distribution of Visible Normals", JCGT 7(4)), so a sample's estimator f cos / pdf reduces to

    reflection:  F G2(wo, wi) / G1(wo)
    refraction:  (1 - F) G2(wo, wi) / G1(wo)    (Walter et al. 2007, eqs. 21 and 38-41)

with the height-correlated Smith masking-shadowing G2 = 1 / (1 + L(wo) + L(wi)) and
G1 = 1 / (1 + L(wo)), L the GGX Smith Lambda. F is Lumina's mirror colour km for a metal
(a constant Fresnel: km at roughness 0 is what the perfect mirror carries), and the dielectric
Fresnel term (Schlick or exact, as for clear glass) at the microfacet, cos = wo.m, for glass.
At roughness -> 0 every m is the macro normal, G2 / G1 -> 1, and the weights become km, R and
1 - R: the perfect mirror and clear glass. Refraction carries no 1 / eta^2 radiance factor,
as clear glass does not (nor does Cycles). A sample whose direction ends up on the wrong side
of the surface is dropped: that, and G2 / G1 < 1, is single-scattering GGX's energy loss
(the light a real rough surface would scatter again between its microfacets; Cycles' 'GGX'
loses it too, its 'MULTI_GGX' puts it back). docs/materials.md has the numbers.

Random numbers are counter-based (sampling.hash_uniform) keyed by the shaded point, like the
light samples (lights.point_key), in dimensions GLOSSY_DIMENSION + 2 * bounce and + 1.
Nothing here imports bpy; vectors are (3, N) float32 rows (vec.py).
"""

import numpy as np

from .lights import concentric_disk, orthonormal_basis
from .optics import fresnel_dielectric, fresnel_schlick, reflect, refract
from .sampling import hash_uniform
from .vec import dot

# Hash dimensions of glossy lobes: (1 << 20) + 2 * bounce and + 1 (issue 18's reservation;
# camera jitter uses 0 and 1, the lens 2 and 3, the shutter 4, lights 16 + 2 * light).
GLOSSY_DIMENSION = 1 << 20

# At or below this Roughness a lobe is traced as the perfect mirror / clear glass ray (the
# existing spawn path, bit for bit). Measured on the striped metal ball of the Cycles test
# (scripts/bench_glossy.py, docs/materials.md): at roughness 0.02 one mirror ray differs from
# the converged lobe by 0.07 8-bit sRGB steps on average and 1.4 steps at the 99th
# percentile; at 0.05 by 0.9 on average but 16 steps along the stripes' edges.
GLOSSY_THRESHOLD = 0.02

# Codes of RayBatch.glossy: how a ray relates to glossy lobes (None when the scene has none).
SPECULAR_PATH = 0  # no glossy scattering on its way from the camera
GLOSSY_SPAWNED = 1  # sampled from a glossy lobe at this bounce (its own ray kind)
AFTER_GLOSSY = 2  # a mirror / clear glass ray of a path that had a glossy bounce already


def glossy_uv(seed, key, stratum, k, bounce):
    """(u, v) float32 in stratum (stratum % k, stratum // k) of [0, 1)^2, jittered by the
    hash of (seed, point key, stratum, GLOSSY_DIMENSION + 2 * bounce (+ 1)), as
    lights.stratum_sample does for light samples."""
    i, j = stratum % k, stratum // k
    dimension = GLOSSY_DIMENSION + 2 * int(bounce)
    ju = hash_uniform(seed, key, stratum, dimension)
    jv = hash_uniform(seed, key, stratum, dimension + 1)
    return ((i + ju) / k).astype(np.float32), ((j + jv) / k).astype(np.float32)


def ggx_lambda(cos_theta, alpha):
    """Smith's Lambda of GGX, (-1 + sqrt(1 + alpha^2 tan^2 theta)) / 2 (Heitz 2014,
    "Understanding the Masking-Shadowing Function", eq. 72; Cycles bsdf_lambda<GGX>)."""
    cos2 = np.maximum(cos_theta * cos_theta, np.float32(1e-12))
    tan2 = np.maximum(1.0 - cos2, 0.0) / cos2
    return np.float32(0.5) * (np.sqrt(1.0 + alpha * alpha * tan2) - 1.0)


def shadowing_ratio(cos_o, cos_i, alpha):
    """G2(wo, wi) / G1(wo) = (1 + L(wo)) / (1 + L(wo) + L(wi)), height-correlated Smith;
    cosines to the macro normal, taken as |cos| (wi may be below it, for refraction)."""
    lambda_o = ggx_lambda(cos_o, alpha)
    return (1.0 + lambda_o) / (1.0 + lambda_o + ggx_lambda(np.abs(cos_i), alpha))


def visible_normals(n, wo, alpha, u, v):
    """Microfacet normals (3, N) of GGX alpha about the unit normals n, drawn from the
    normals visible from wo (Heitz 2018, listing 1), with the disk sample from Shirley and
    Chiu's concentric map so that k x k strata stay strata."""
    b1, b2 = orthonormal_basis(n)
    # The view direction in the frame of the hemisphere configuration (stretched by alpha).
    vx, vy, vz = alpha * dot(wo, b1), alpha * dot(wo, b2), np.maximum(dot(wo, n), 1e-7)
    inv = 1.0 / np.sqrt(vx * vx + vy * vy + vz * vz)
    vx, vy, vz = vx * inv, vy * inv, vz * inv
    lensq = vx * vx + vy * vy
    flat = lensq < 1e-14  # looking straight down the normal: any tangent frame will do
    inv_len = 1.0 / np.sqrt(np.where(flat, 1.0, lensq))
    t1x = np.where(flat, 1.0, -vy * inv_len)
    t1y = np.where(flat, 0.0, vx * inv_len)
    # T2 = V x T1 (T1 has no z component).
    t2x, t2y, t2z = -vz * t1y, vz * t1x, vx * t1y - vy * t1x
    p1, p2 = concentric_disk(u, v)
    s = 0.5 * (1.0 + vz)
    p2 = (1.0 - s) * np.sqrt(np.maximum(1.0 - p1 * p1, 0.0)) + s * p2
    p3 = np.sqrt(np.maximum(1.0 - p1 * p1 - p2 * p2, 0.0))
    # The hemisphere normal back to the ellipsoid (unstretched), then to world space.
    mx = alpha * (p1 * t1x + p2 * t2x + p3 * vx)
    my = alpha * (p1 * t1y + p2 * t2y + p3 * vy)
    mz = np.maximum(p2 * t2z + p3 * vz, 1e-7)
    inv = 1.0 / np.sqrt(mx * mx + my * my + mz * mz)
    m = (mx * inv) * b1 + (my * inv) * b2 + (mz * inv) * n
    return m.astype(np.float32)


def rough_reflection(d, n, ng, alpha, u, v):
    """Glossy reflection of rays d about GGX microfacets around n: directions (3, N), the
    estimator's G2 / G1 (N,) (times F, km, by the caller), and whether the ray leaves above
    both the macro normal and the geometric surface (ng on the ray's side)."""
    wo = -d
    m = visible_normals(n, wo, alpha, u, v)
    wi = reflect(d, m)
    cos_i = dot(wi, n)
    valid = (cos_i > 0.0) & (dot(wi, ng) > 0.0)
    return wi, shadowing_ratio(dot(wo, n), cos_i, alpha).astype(np.float32), valid


def rough_dielectric(d, n, ng, alpha, eta_i, eta_t, fresnel, u, v):
    """Frosted glass: one GGX microfacet normal per ray, both its Fresnel-weighted
    reflection and its refraction (Walter et al. 2007), as clear glass splits its ray.
    Returns (reflected directions, their weights F G2 / G1, valid) and (refracted
    directions, (1 - F) G2 / G1, valid); refraction is invalid under total internal
    reflection at the microfacet or when it would not cross the surface."""
    wo = -d
    m = visible_normals(n, wo, alpha, u, v)
    cos_o = dot(wo, n)
    t_dir, cos_t, tir = refract(d, m, eta_i / eta_t)
    cos_m = np.maximum(dot(wo, m), 0.0)
    equation = fresnel_dielectric if fresnel == "EXACT" else fresnel_schlick
    with np.errstate(invalid="ignore", divide="ignore"):
        reflectance = np.clip(np.nan_to_num(equation(cos_m, cos_t, eta_i, eta_t, tir), nan=1.0),
                              0.0, 1.0).astype(np.float32)
    r_dir = reflect(d, m)
    cos_r = dot(r_dir, n)
    r_valid = (cos_r > 0.0) & (dot(r_dir, ng) > 0.0)
    r_weight = reflectance * shadowing_ratio(cos_o, cos_r, alpha)
    cos_tn = dot(t_dir, n)
    t_valid = ~tir & (cos_tn < 0.0) & (dot(t_dir, ng) < 0.0)
    t_weight = (1.0 - reflectance) * shadowing_ratio(cos_o, cos_tn, alpha)
    return ((r_dir, r_weight.astype(np.float32), r_valid),
            (t_dir, t_weight.astype(np.float32), t_valid))
