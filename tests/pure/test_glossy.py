"""Glossy reflection and refraction (engine/tracer/glossy.py, integrate.trace_glossy_lobes):
the lobes' energy against the perfect mirror and clear glass, a furnace against an
independent estimate of single-scattering GGX's albedo, bit-identity where no lobe is rough,
determinism, min_throughput and the ray counts."""

import numpy as np
import pytest

from engine.tracer.bands import render_scene
from engine.tracer.glossy import (
    GLOSSY_THRESHOLD,
    ggx_lambda,
    rough_dielectric,
    rough_reflection,
    visible_normals,
)
from tests.support import scenes_pure


def ggx_normal_samples(roughness, theta, n, seed):
    """(alpha, wo, m, wo.m): n microfacet normals m drawn from D(m) cos (Walter et al. 2007,
    eq. 35) in float64, for the view direction wo at incidence theta."""
    alpha = roughness * roughness
    rng = np.random.default_rng(seed)
    u, v = rng.random(n), rng.random(n)
    wo = np.array([np.sin(theta), 0.0, np.cos(theta)])
    cos_m = 1.0 / np.sqrt(1.0 + alpha * alpha * u / (1.0 - u))
    sin_m = np.sqrt(1.0 - cos_m * cos_m)
    m = np.stack([sin_m * np.cos(2 * np.pi * v), sin_m * np.sin(2 * np.pi * v), cos_m])
    return alpha, wo, m, wo @ m


def ggx_albedo(roughness, theta, n=1_000_000, seed=1):
    """Directional albedo of a single-scattering GGX mirror (F = 1) at incidence theta,
    estimated in float64 by sampling the distribution of normals D(m) cos (Walter et al.
    2007, eq. 35), not the visible normals the tracer uses: weight G2 (wo.m) / ((wo.n)(m.n))."""
    alpha, wo, m, om = ggx_normal_samples(roughness, theta, n, seed)
    wi = 2.0 * om * m - wo[:, None]
    ok = (wi[2] > 0) & (om > 0)

    def lam(c):
        return 0.5 * (np.sqrt(1.0 + alpha * alpha * (1.0 - c * c) / (c * c)) - 1.0)

    g2 = 1.0 / (1.0 + lam(wo[2]) + lam(np.where(ok, wi[2], 1.0)))
    return float(np.where(ok, g2 * om / (wo[2] * m[2]), 0.0).mean())


def furnace_value(roughness, tilt, **kwargs):
    scene = scenes_pure.rough_mirror_quad(roughness, tilt, **kwargs)
    return render_scene(scene).film.rgba()[..., :3]


# --- the lobes --------------------------------------------------------------------------

def test_visible_normals_face_the_viewer_and_are_unit():
    rng = np.random.default_rng(3)
    n = np.tile(np.array([[0.0], [0.0], [1.0]], np.float32), 1000)
    wo = rng.normal(size=(3, 1000)).astype(np.float32)
    wo[2] = np.abs(wo[2]) + 0.05
    wo /= np.linalg.norm(wo, axis=0)
    u, v = rng.random(1000).astype(np.float32), rng.random(1000).astype(np.float32)
    m = visible_normals(n, wo, np.full(1000, 0.3, np.float32), u, v)
    np.testing.assert_allclose(np.linalg.norm(m, axis=0), 1.0, atol=1e-5)
    assert (m[2] > 0).all() and ((m * wo).sum(axis=0) > -1e-6).all()


@pytest.mark.parametrize("cos_i", [1.0, 0.6, 0.2])
def test_the_lobes_energy_goes_to_the_mirror_and_clear_glass_as_roughness_goes_to_zero(cos_i):
    """At roughness -> 0 every microfacet is the macro normal: G2 / G1 -> 1, the mirror
    ray carries km, and glass splits R and 1 - R about the same directions as clear glass."""
    k = 256
    sin_i = np.sqrt(1.0 - cos_i * cos_i)
    d = np.tile(np.array([[sin_i], [0.0], [-cos_i]], np.float32), k)
    n = np.tile(np.array([[0.0], [0.0], [1.0]], np.float32), k)
    rng = np.random.default_rng(0)
    u, v = rng.random(k).astype(np.float32), rng.random(k).astype(np.float32)
    alpha = np.full(k, 1e-4, np.float32)
    wi, ratio, valid = rough_reflection(d, n, n, alpha, u, v)
    assert valid.all()
    np.testing.assert_allclose(ratio, 1.0, atol=1e-4)
    np.testing.assert_allclose(wi[:, 0], [sin_i, 0.0, cos_i], atol=1e-3)
    one, ior = np.ones(k, np.float32), np.full(k, np.float32(1.5))
    (r_dir, r_weight, r_valid), (t_dir, t_weight, t_valid) = rough_dielectric(
        d, n, n, alpha, one, ior, "EXACT", u, v)
    from engine.tracer.optics import fresnel_dielectric, refract
    t_clear, cos_t, _ = refract(d, n, one / ior)
    clear_r = fresnel_dielectric(np.full(k, cos_i, np.float32), cos_t, one, ior, False)
    assert r_valid.all() and t_valid.all()
    # GGX's long tail tilts a few microfacets further: the means match.
    assert r_weight.mean() == pytest.approx(clear_r[0], abs=1e-3)
    assert t_weight.mean() == pytest.approx(1.0 - clear_r[0], abs=1e-3)
    assert (r_weight + t_weight <= 1.0 + 1e-6).all()
    assert np.median(np.abs(t_dir - t_clear)) < 1e-3


def test_lambda_is_zero_at_normal_incidence_and_grows_with_roughness():
    cos = np.float32([1.0, 0.5, 0.5])
    lam = ggx_lambda(cos, np.float32([0.5, 0.1, 0.5]))
    assert lam[0] == 0.0 and 0.0 < lam[1] < lam[2]


# --- the furnace: a rough mirror in a uniform world ----------------------------------------

@pytest.mark.parametrize("roughness, tilt", [(0.2, 0.0), (0.4, 0.0), (0.4, 60.0),
                                             (0.8, 0.0), (0.8, 60.0)])
def test_a_rough_mirror_in_a_uniform_world_reflects_km_times_the_world_times_ggx_albedo(
        roughness, tilt):
    """The furnace: km x world x the single-scattering albedo, which the G2 / G1 loss and the
    samples below the horizon make < 1 (docs/materials.md: 3 % at roughness 0.4 seen
    head-on, 45 % at 0.8). The albedo is estimated independently (D-sampling, float64)."""
    km, world = np.array([0.9, 0.7, 0.5]), 0.5
    image = furnace_value(roughness, tilt, mirror=tuple(km), world=(world,) * 3,
                          glossy_samples=8)
    expected = km * world * ggx_albedo(roughness, np.radians(tilt))
    np.testing.assert_allclose(image.reshape(-1, 3).mean(axis=0), expected, rtol=0.01)
    assert (image.reshape(-1, 3) <= km * world * 1.0001).all()


def test_rough_glass_in_a_uniform_world_passes_or_reflects_what_clear_glass_does():
    """One rough glass interface (max depth 1), seen head-on: reflected plus refracted
    light is the world's, less single scattering's loss (small at roughness 0.3)."""
    image = furnace_value(0.3, 0.0, glass=True, glossy_samples=8)
    clear = furnace_value(0.0, 0.0, glass=True)
    np.testing.assert_allclose(clear, 0.5, rtol=1e-6)
    mean = image.mean()
    assert 0.5 * 0.97 < mean <= 0.5 * 1.0001


# --- no lobe rough: the existing path, bit for bit -----------------------------------------

@pytest.mark.parametrize("name", sorted(scenes_pure.MATERIAL_SCENES))
def test_roughness_at_or_below_the_threshold_renders_bit_identically(name):
    """Mirror and glass scenes with roughness 0 (the default) and with roughness at the
    threshold render exactly as without a roughness column: the smooth path is untouched.
    (Against main's renders of every scene in scenes_pure: checked when the feature landed,
    docs/materials.md.)"""
    build = scenes_pure.MATERIAL_SCENES[name]
    reference = render_scene(build()).film.rgba()
    scene = build()
    scene.materials.roughness[:] = GLOSSY_THRESHOLD
    renderer = render_scene(scene)
    assert not renderer.plan.glossy
    np.testing.assert_array_equal(renderer.film.rgba(), reference)
    assert "glossy reflection" not in renderer.accel.stats.rays


# --- determinism, throughput and ray counts --------------------------------------------------

@pytest.mark.parametrize("glass", [False, True])
def test_glossy_images_do_not_depend_on_threads_or_band_sizes(glass):
    images = []
    for threads, chunk in ((1, 1 << 16), (2, 300), (2, 97)):
        scene = scenes_pure.striped_glossy(0.3, glass=glass, size=(32, 24))
        scene.settings.threads, scene.settings.chunk_rays = threads, chunk
        images.append(render_scene(scene).film.rgba())
    for image in images[1:]:
        np.testing.assert_array_equal(image, images[0])
    assert np.isfinite(images[0]).all()


def test_the_seed_changes_the_glossy_samples():
    a = render_scene(scenes_pure.striped_glossy(0.3, size=(32, 24))).film.rgba()
    scene = scenes_pure.striped_glossy(0.3, size=(32, 24))
    scene.settings.seed = 7
    b = render_scene(scene).film.rgba()
    assert not np.array_equal(a, b)


def test_rays_below_min_throughput_are_not_spawned():
    """A dark rough mirror (km 0.01) under min_throughput 0.02 spawns no glossy ray; above
    it, one ray per stratum. The 1 / k^2 share of a stratum does not count against it."""
    dark = scenes_pure.rough_mirror_quad(0.3, mirror=(0.01,) * 3, glossy_samples=8)
    dark.settings.min_throughput = 0.02
    renderer = render_scene(dark)
    assert renderer.accel.stats.rays.get("glossy reflection", 0) == 0
    bright = scenes_pure.rough_mirror_quad(0.3, mirror=(0.05,) * 3, glossy_samples=8)
    bright.settings.min_throughput = 0.02  # below 0.05 x G2/G1, above its share 0.05 / 64
    renderer = render_scene(bright)
    assert renderer.accel.stats.rays["glossy reflection"] > 0


def test_ray_counts_are_k_squared_at_the_first_glossy_bounce_then_one_per_lobe():
    k = 3
    scene = scenes_pure.rough_mirror_quad(0.3, glossy_samples=k)
    renderer = render_scene(scene)
    camera = renderer.accel.stats.rays["camera"]
    glossy = renderer.accel.stats.rays["glossy reflection"]
    assert 0.99 * k * k * camera <= glossy <= k * k * camera
    # Two rough mirrors facing each other: the first hit takes k^2, every later one 1.
    scene = scenes_pure.striped_glossy(0.3, glossy_samples=k, size=(24, 18), max_depth=6)
    scene.materials.mirror[0] = 0.5  # the ground mirrors too (rough, by its roughness)
    scene.materials.roughness[0] = 0.3
    renderer = render_scene(scene)
    rays = renderer.accel.stats.rays
    camera = rays["camera"]
    # At most k^2 per camera ray at its first glossy bounce, and per later bounce at most
    # one per ray of the bounce before.
    assert rays["glossy reflection"] <= k * k * camera * scene.settings.max_depth
    assert rays["glossy reflection"] > k * k * camera * 0.5


def test_a_scene_without_rough_lobes_traces_no_glossy_stage():
    renderer = render_scene(scenes_pure.MATERIAL_SCENES["mirrors"]())
    assert not renderer.plan.glossy
    assert set(renderer.accel.stats.rays) <= {"camera", "shadow", "reflection", "refraction",
                                              "sphere proxy"}


def dielectric_albedo(theta, roughness, eta_i, eta_t, n=400_000, seed=0):
    """Reflected and transmitted throughput of a single-scattering GGX dielectric interface
    (exact Fresnel, no radiance eta^2 factor: it cancels between entering and leaving)
    at incidence theta, sampling D(m) cos in float64 (Walter et al. 2007): both weights are
    Fresnel part x G2 (wo.m) / ((wo.n)(m.n))."""
    alpha, wo, m, om = ggx_normal_samples(roughness, theta, n, seed)
    eta = eta_i / eta_t
    sin_t = eta * np.sqrt(np.maximum(1.0 - om * om, 0.0))
    tir = sin_t >= 1.0
    ct = np.sqrt(np.maximum(1.0 - sin_t * sin_t, 0.0))
    ci = np.maximum(om, 1e-12)
    with np.errstate(invalid="ignore", divide="ignore"):
        rs = (eta_i * ci - eta_t * ct) / (eta_i * ci + eta_t * ct)
        rp = (eta_t * ci - eta_i * ct) / (eta_t * ci + eta_i * ct)
    fresnel = np.where(tir, 1.0, 0.5 * (rs * rs + rp * rp))
    wr = 2.0 * om * m - wo[:, None]
    wt = -eta * wo[:, None] + (eta * om - ct) * m

    def lam(c):
        c = np.maximum(np.abs(c), 1e-12)
        return 0.5 * (np.sqrt(1.0 + alpha * alpha * (1.0 - c * c) / (c * c)) - 1.0)

    base = np.where(om > 0, om / (wo[2] * m[2]), 0.0)
    lo = lam(wo[2])
    reflected = np.where(wr[2] > 0, fresnel / (1.0 + lo + lam(wr[2])), 0.0)
    transmitted = np.where(~tir & (wt[2] < 0), (1.0 - fresnel) / (1.0 + lo + lam(wt[2])), 0.0)
    return float((base * reflected).mean()), float((base * transmitted).mean())


@pytest.mark.parametrize("eta_i, eta_t", [(1.0, 1.5), (1.5, 1.0)])
@pytest.mark.parametrize("degrees", [0.0, 35.0, 40.0, 60.0, 75.0])
def test_rough_glass_weights_match_an_independent_estimate_entering_and_leaving(
        eta_i, eta_t, degrees):
    """The visible-normal estimator's mean reflected and refracted weights against sampling
    D: equal expectations (leaving near the critical angle, 41.8 degrees, microfacets
    reflect totally)."""
    theta = np.radians(degrees)
    n = 200_000
    rng = np.random.default_rng(1)
    d = np.tile(np.array([[-np.sin(theta)], [0.0], [-np.cos(theta)]], np.float32), n)
    normal = np.tile(np.array([[0.0], [0.0], [1.0]], np.float32), n)
    u, v = rng.random(n).astype(np.float32), rng.random(n).astype(np.float32)
    (_, r_weight, r_valid), (_, t_weight, t_valid) = rough_dielectric(
        d, normal, normal, np.full(n, 0.04, np.float32), np.full(n, eta_i, np.float32),
        np.full(n, eta_t, np.float32), "EXACT", u, v)
    reflected, transmitted = dielectric_albedo(theta, 0.2, eta_i, eta_t)
    assert (r_weight * r_valid).mean() == pytest.approx(reflected, abs=2e-3)
    assert (t_weight * t_valid).mean() == pytest.approx(transmitted, abs=2e-3)
