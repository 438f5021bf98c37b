"""Specular optics of perfect mirrors and dielectrics, vectorised over rays.

Directions are (3, N) rows (engine/tracer/vec.py); d points along the ray (towards the surface),
n is the unit normal on the side the ray comes from (dot(d, n) < 0).
"""

import numpy as np

from .vec import dot


def reflect(d, n):
    """Mirror direction r = d - 2 (d . n) n (the assignment's reflection formula)."""
    return d - 2.0 * dot(d, n) * n


def refract(d, n, eta):
    """Snell refraction of unit d through a surface with normal n, eta = n_i / n_t.

    t = eta d + (eta cos_i - sqrt(k)) n with cos_i = -d.n and k = 1 - eta^2 (1 - cos_i^2)
    (Shirley and Marschner, "Fundamentals of Computer Graphics", 4th ed., 13.1; the
    assignment's refraction formula). Where k < 0 the light is totally internally
    reflected: those rows are returned as zero vectors with tir True.
    Returns (t, cos_t, tir).
    """
    cos_i = -dot(d, n)
    k = 1.0 - eta * eta * (1.0 - cos_i * cos_i)
    tir = k < 0.0
    cos_t = np.sqrt(np.maximum(k, 0.0))
    t = eta * d + (eta * cos_i - cos_t) * n
    t = np.where(tir, 0.0, t)
    return t.astype(d.dtype), cos_t, tir


def fresnel_schlick(cos_i, cos_t, eta_i, eta_t, tir):
    """Schlick's approximation R = R0 + (1 - R0)(1 - cos)^5, R0 = ((n_i - n_t)/(n_i + n_t))^2
    (Schlick 1994, "An Inexpensive BRDF Model for Physically-based Rendering").

    cos is taken in the rarer medium: the incident angle when entering a denser medium, the
    transmitted angle when leaving one (Schlick's formula is for the angle on the less dense
    side; with the incident angle it would not reach 1 at the critical angle). Total internal
    reflection gives 1.
    """
    r0 = ((eta_i - eta_t) / (eta_i + eta_t)) ** 2
    cos = np.where(eta_i <= eta_t, cos_i, cos_t)
    r = r0 + (1.0 - r0) * (1.0 - cos) ** 5
    return np.where(tir, 1.0, r)


def fresnel_dielectric(cos_i, cos_t, eta_i, eta_t, tir):
    """The Fresnel equations for unpolarised light at a dielectric interface:
    R = (r_s^2 + r_p^2) / 2, r_s = (n_i cos_i - n_t cos_t) / (n_i cos_i + n_t cos_t),
    r_p = (n_t cos_i - n_i cos_t) / (n_t cos_i + n_i cos_t) (Hecht, "Optics", 4th ed., 4.6;
    pbrt-v4 FrDielectric). Total internal reflection gives 1."""
    rs = (eta_i * cos_i - eta_t * cos_t) / (eta_i * cos_i + eta_t * cos_t)
    rp = (eta_t * cos_i - eta_i * cos_t) / (eta_t * cos_i + eta_i * cos_t)
    return np.where(tir, 1.0, 0.5 * (rs * rs + rp * rp))


def beer_transmittance(sigma, distance):
    """Beer-Lambert law T = exp(-sigma s) per channel; sigma (3, N) per unit length, s (N,).
    With sigma = -ln(absorption_color) / absorption_distance this is the issue's
    I(s) = I(0) absorption_color^(s / absorption_distance). A clear medium (sigma 0) passes
    everything even over an infinite distance (a ray that leaves through a hole)."""
    with np.errstate(invalid="ignore"):
        optical_depth = sigma * distance
    return np.exp(-np.nan_to_num(optical_depth, nan=0.0))



def fresnel_transmittance(cos_i, eta_i, eta_t, fresnel="SCHLICK"):
    """T = 1 - R of an interface crossed at cos_i > 0 from index eta_i into eta_t, with
    Snell's cos_t = sqrt(1 - (eta_i / eta_t)^2 (1 - cos_i^2)) (refract's k); 0 under total
    internal reflection (k < 0). R is Schlick's or the exact equations (fresnel "SCHLICK" or
    "EXACT", as for refracted rays). What a shadow ray keeps of its light at each glass
    surface it crosses unbent (engine/tracer/transmittance.py)."""
    eta = eta_i / eta_t
    k = 1.0 - eta * eta * (1.0 - cos_i * cos_i)
    tir = k < 0.0
    cos_t = np.sqrt(np.maximum(k, 0.0))
    equation = fresnel_dielectric if fresnel == "EXACT" else fresnel_schlick
    with np.errstate(invalid="ignore", divide="ignore"):  # 0 / 0 at grazing TIR: R = 1
        reflectance = equation(cos_i, cos_t, eta_i, eta_t, tir)
    return 1.0 - np.clip(reflectance, 0.0, 1.0)
