"""Glossy reflection and refraction against Cycles: a rough metal ball (Roughness 0.2, 0.4)
and a frosted glass ball (0.2) in a striped environment, the same single-scattering GGX lobe
in both engines (Principled BSDF, distribution 'GGX', white base colour: Cycles' F82 metal
Fresnel is then 1, Lumina's km). docs/materials.md quotes the numbers."""

import numpy as np
import pytest

from tests.support import scenes
from tests.support.cycles import (
    comparison_mask,
    fresh_scene,
    record_parity,
    relative_difference,
    render_linear,
    set_cycles,
)

GLOSSY_SAMPLES = 10  # Lumina: 100 rays per camera ray at the first glossy bounce
GLASS_BOUNCES = 32
CYCLES_SAMPLES = 512  # the three numbers move by under 0.1 % from 1024 samples


def striped_texels(width=256, height=128, stripes=16):
    """Vertical stripes (warm / cool, alternating in u) that brighten towards the zenith."""
    u = (np.arange(width) + 0.5) / width
    v = (np.arange(height) + 0.5) / height
    uu, vv = np.meshgrid(u, v)
    warm = (np.floor(uu * stripes) % 2 == 0)[..., None]
    colour = np.where(warm, np.array([1.0, 0.8, 0.5]), np.array([0.1, 0.2, 0.5]))
    return colour * (0.4 + 0.6 * vv[..., None])


def glossy_ball_scene(engine, make_material, size=(96, 72), bounces=1):
    """make_material: called once the fresh scene exists (a reset removes materials)."""
    scene = fresh_scene(engine, *size)
    set_cycles(scene, samples=CYCLES_SAMPLES)
    cycles = scene.cycles
    cycles.max_bounces = bounces
    cycles.glossy_bounces = bounces
    cycles.transmission_bounces = bounces
    cycles.blur_glossy = 0.0  # Filter Glossy would widen lobes after the first
    scene.render.film_transparent = True  # the ball only: alpha 0 around it in both
    scene.lumina.glossy_samples = GLOSSY_SAMPLES
    scene.lumina.max_depth = bounces
    scene.lumina.fresnel = "EXACT"
    image = scenes.float_image("Stripes", striped_texels())
    scenes.set_environment_world(scene, image, rotation=(0.3, 0.0, 0.5))
    scenes.smooth_sphere("Ball", (0.0, 0.0, 0.0), 1.0, make_material(), 96, 48)
    scenes.add_camera((0.0, -4.0, 0.6), (0.0, 0.0, 0.0), lens=50.0)
    return scene


def rough_metal(roughness):
    material = scenes.metal_material("Rough Metal", (1.0, 1.0, 1.0), roughness)
    material.node_tree.nodes["Principled BSDF"].distribution = "GGX"
    return material


def frosted_glass(roughness):
    material = scenes.glass_material("Frosted Glass", 1.5)
    bsdf = material.node_tree.nodes["Principled BSDF"]
    bsdf.inputs["Roughness"].default_value = roughness
    bsdf.distribution = "GGX"
    return material


def both_engines(tmp_path, build, name):
    images = {}
    for engine in ("LUMINA", "CYCLES"):
        scene = build(engine)
        images[engine] = render_linear(scene, tmp_path / f"{name}_{engine}.exr", engine)
    return images["LUMINA"], images["CYCLES"]


@pytest.mark.parametrize("roughness", [0.2, 0.4])
def test_a_rough_metal_ball_matches_cycles(tmp_path, roughness):
    lumina, cycles = both_engines(
        tmp_path, lambda engine: glossy_ball_scene(engine, lambda: rough_metal(roughness)), "metal")
    mask = comparison_mask(lumina, cycles, erosion=2, contrast=1.0)
    value, bias = relative_difference(lumina, cycles, mask)
    record_parity(f"glossy metal roughness {roughness}", "mean relative", value, 0.05)
    record_parity(f"glossy metal roughness {roughness}", "bias", bias, 0.03)
    assert mask.sum() > 1000
    assert value < 0.05 and abs(bias) < 0.03


def test_frosted_glass_matches_cycles(tmp_path):
    """Roughness 0.2, IOR 1.5, exact Fresnel: in, internal reflections, out. 32 bounces:
    at grazing angles rough glass traps light by total internal reflection at its
    microfacets, and at 8 Cycles' paths stop black where Lumina's return the world (2 %
    of the ball, all at its rim; docs/materials.md)."""
    lumina, cycles = both_engines(
        tmp_path, lambda engine: glossy_ball_scene(engine, lambda: frosted_glass(0.2),
                                                   bounces=GLASS_BOUNCES),
        "glass")
    mask = comparison_mask(lumina, cycles, erosion=2, contrast=1.0)
    value, bias = relative_difference(lumina, cycles, mask)
    record_parity("frosted glass roughness 0.2", "mean relative", value, 0.05)
    record_parity("frosted glass roughness 0.2", "bias", bias, 0.03)
    assert mask.sum() > 1000
    assert value < 0.05 and abs(bias) < 0.03
