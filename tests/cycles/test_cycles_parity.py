"""Parity with Cycles on scenes both light transport models render alike.

Cycles runs as a direct-lighting reference: max bounces 0 (light and world still reach a
surface directly; nothing bounces), lights of radius 0 and a sun of angle 0, Diffuse BSDF
materials, CPU, no denoiser, no adaptive sampling. Unless a case says otherwise its pixel
filter is 0.01 px wide, so each sample goes through the pixel centre, as Lumina's one camera
ray per pixel does; with delta lights and a constant world the Cycles estimate then has no
noise and 4 samples are plenty.

Metric (docs/cycles-parity.md): over the pixels 'away from edges' (cycles_support.
comparison_mask: covered in both renders, eroded by 2 px, away from strong local gradients,
not near-black), mean relative difference = sum |L - C| / sum C over pixels and RGB, i.e.
mean(|L - C|) / mean(C). Targets: <= 2 %; camera masks agree on >= 99.5 % of pixels.

Set LUMINA_PARITY_REPORT=path to append every measured number to that file as JSON lines.
"""

import math

import bpy
import numpy as np
import pytest

from tests.support.blender import blender_has
from tests.support.cycles import (
    alpha_mask,
    assert_finite,
    assert_parity,
    diffuse_bsdf_material,
    fresh_scene,
    plane,
    record_parity,
    relative_difference,
    render_linear,
    scenes,
    set_cycles,
)

TARGET = 0.02
MASK_AGREEMENT = 0.995


def render_both(build, tmp_path, name, **cycles):
    """Build the scene twice from scratch (one factory reset each) and render it with Lumina
    and with Cycles to linear 32-bit EXR."""
    images = {}
    for engine in ("LUMINA", "CYCLES"):
        scene = build(engine)
        set_cycles(scene, **cycles)
        images[engine] = render_linear(scene, tmp_path / f"{name}_{engine}.exr", engine)
        assert_finite(images[engine])
    return images["LUMINA"], images["CYCLES"]


def check_parity(name, lumina, cycles, min_pixels):
    return assert_parity(name, lumina, cycles, TARGET, min_pixels, per_pixel=True)


# --- 1. point light on a diffuse plane and Suzanne ---------------------------------------

def suzanne_scene(material_kind):
    def build(engine):
        scene = fresh_scene(engine, 160, 120)
        scene.render.film_transparent = True
        if material_kind == "diffuse":
            material = diffuse_bsdf_material("Grey", (0.8, 0.8, 0.8))
            orange = diffuse_bsdf_material("Orange", (0.8, 0.35, 0.1))
        else:  # Principled with no specular layer: Lambert diffuse in Blender 4+
            material = scenes.diffuse_material("Grey", (0.8, 0.8, 0.8), 1.0, 0.0)
            orange = scenes.diffuse_material("Orange", (0.8, 0.35, 0.1), 1.0, 0.0)
        plane("Ground", 12.0, material)
        bpy.ops.mesh.primitive_monkey_add(size=1.6, location=(0.0, 0.0, 1.0),
                                          rotation=(math.radians(-10), 0, math.radians(20)))
        suzanne = bpy.context.active_object
        subsurf = suzanne.modifiers.new("Subdivision", "SUBSURF")
        subsurf.levels = subsurf.render_levels = 1
        bpy.ops.object.shade_smooth()
        suzanne.data.materials.append(orange)
        scenes.add_light("POINT", "Lamp", (1.5, -2.0, 3.0), 500.0, radius=0.0)
        scenes.add_camera((0.0, -6.0, 3.5), (0.0, 0.0, 0.6), lens=40.0)
        return scene
    return build


@pytest.mark.parametrize("material_kind, filter_width, samples", [
    ("diffuse", 0.01, 4),
    ("principled-no-specular", 0.01, 4),
    ("diffuse", 1.5, 32),  # Cycles' default Blackman-Harris filter: edges differ, masked
])
def test_point_light_suzanne(tmp_path, material_kind, filter_width, samples):
    name = f"point light, plane + Suzanne, {material_kind}, filter {filter_width} px"
    lumina, cycles = render_both(suzanne_scene(material_kind), tmp_path, "suzanne",
                                 samples=samples, filter_width=filter_width)
    check_parity(name, lumina, cycles, min_pixels=8000)


# --- 2. a diffuse sphere in a uniform world ----------------------------------------------

def test_uniform_world_sphere(tmp_path):
    """An unoccluded convex diffuse surface under a uniform world of radiance W reflects
    albedo x W: Lumina's ambient term, and Cycles' direct world light."""
    world, albedo = (0.5, 0.5, 0.5), (0.8, 0.4, 0.2)

    def build(engine):
        scene = fresh_scene(engine, 160, 120, world=world)
        scene.render.film_transparent = True
        bpy.ops.mesh.primitive_uv_sphere_add(segments=48, ring_count=24, radius=1.0)
        bpy.ops.object.shade_smooth()
        bpy.context.active_object.data.materials.append(diffuse_bsdf_material("S", albedo))
        scenes.add_camera((0.0, -5.0, 0.0), (0.0, 0.0, 0.0), lens=50.0)
        return scene

    lumina, cycles = render_both(build, tmp_path, "sphere", samples=16)
    mask = check_parity("uniform world, diffuse sphere", lumina, cycles, min_pixels=4000)
    expected = np.array(albedo) * np.array(world)
    lumina_error = np.abs(lumina[..., :3][mask] / expected - 1.0).max()
    record_parity("uniform world, diffuse sphere", "Lumina max |L/(albedo*W) - 1|",
                  lumina_error, 1e-3)
    assert lumina_error < 1e-3


# --- 3. sun and spot on a plane ----------------------------------------------------------

GROUND_ALBEDO = 0.7
WIDTH, HEIGHT, ORTHO_SCALE = 160, 120, 10.0


def smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def ground_points():
    """World position of the ground (z = 0) seen by each pixel of the top-down camera."""
    x = ((np.arange(WIDTH) + 0.5) / WIDTH - 0.5) * ORTHO_SCALE
    y = (0.5 - (np.arange(HEIGHT) + 0.5) / HEIGHT) * ORTHO_SCALE * HEIGHT / WIDTH
    gx, gy = np.meshgrid(x, y)
    return np.stack([gx, gy, np.zeros_like(gx)], axis=-1)


def light_on_ground_scene(kind, light_out, modify=None):
    """A diffuse ground, a small floating occluder (a shadow edge to exclude), one light,
    an orthographic camera looking straight down; modify(light object) changes the light."""
    def build(engine):
        scene = fresh_scene(engine, WIDTH, HEIGHT)
        scene.render.film_transparent = True
        plane("Ground", 30.0, diffuse_bsdf_material("Ground", (GROUND_ALBEDO,) * 3))
        plane("Occluder", 0.6, diffuse_bsdf_material("Occluder", (0.3, 0.6, 0.9)),
              location=(1.0, 1.0, 0.8))
        if kind == "SUN":
            light = scenes.add_light("SUN", "Sun", (0.0, 0.0, 5.0), 3.0,
                                     rotation=(math.radians(35), 0.0, math.radians(30)))
            light.data.angle = 0.0
        elif kind == "POINT":
            light = scenes.add_light("POINT", "Lamp", (0.3, 0.2, 2.0), 300.0, radius=0.0)
        else:
            light = scenes.add_light("SPOT", "Spot", (-1.0, -0.5, 3.0), 800.0, radius=0.0)
            scenes.aim(light, (0.8, 0.4, 0.0))
            light.data.spot_size = math.radians(60.0)
            light.data.spot_blend = 0.6
        if modify is not None:
            modify(light)
        camera = scenes.add_camera((0.0, 0.0, 10.0), (0.0, 0.0, 0.0))
        camera.rotation_euler = (0.0, 0.0, 0.0)
        camera.data.type = "ORTHO"
        camera.data.ortho_scale = ORTHO_SCALE
        bpy.context.view_layer.update()
        light_out["matrix"] = np.array(light.matrix_world)
        light_out["data"] = {"energy": light.data.energy,
                             "spot_size": getattr(light.data, "spot_size", 0.0),
                             "spot_blend": getattr(light.data, "spot_blend", 0.0)}
        return scene
    return build


def analytic_ground(kind, light):
    """Radiance of the unshadowed ground: albedo / pi x irradiance, with Cycles' units (sun:
    strength S in W/m^2; spot: power P, intensity P / (4 pi) W/sr) and Cycles' spot cone
    smoothstep((cos - cos_half) / ((1 - cos_half) blend)). Also the blend-zone mask."""
    p = ground_points()
    matrix, data = light["matrix"], light["data"]
    axis = -matrix[:3, 2] / np.linalg.norm(matrix[:3, 2])
    if kind == "SUN":
        irradiance = data["energy"] * max(0.0, -axis[2]) * np.ones(p.shape[:2])
        blend = np.zeros(p.shape[:2], bool)
    else:
        delta = matrix[:3, 3] - p
        dist = np.linalg.norm(delta, axis=-1)
        to_light = delta / dist[..., None]
        cos_half = math.cos(data["spot_size"] / 2.0)
        attenuation = smoothstep((-(to_light @ axis) - cos_half)
                                 / ((1.0 - cos_half) * data["spot_blend"]))
        irradiance = data["energy"] / (4.0 * math.pi) * to_light[..., 2] / dist**2 * attenuation
        blend = (attenuation > 0.02) & (attenuation < 0.98)
    radiance = GROUND_ALBEDO / math.pi * irradiance
    image = np.ones(p.shape[:2] + (4,))
    image[..., :3] = radiance[..., None]
    return image, blend


@pytest.mark.parametrize("kind", ["SUN", "SPOT"])
def test_sun_and_spot_on_a_plane(tmp_path, kind):
    name = f"{kind.lower()} light on a plane"
    light = {}
    lumina, cycles = render_both(light_on_ground_scene(kind, light), tmp_path, kind)
    mask = check_parity(name, lumina, cycles, min_pixels=15000 if kind == "SUN" else 1500)

    # Both against the closed form on the ground (the occluder and its shadow excluded by
    # the mask: the ground there is not what analytic_ground describes).
    expected, blend = analytic_ground(kind, light)
    ground = mask & (np.abs(cycles[..., 2] - cycles[..., 0]) < 1e-6)  # grey: the ground
    for engine, image in (("Lumina", lumina), ("Cycles", cycles)):
        value, _ = relative_difference(image, expected, ground)
        record_parity(name, f"{engine} vs closed form", value, f"<= {TARGET}")
        assert value <= TARGET

    if kind == "SPOT":
        # The blend zone itself, where a wrong cone formula would show: away from the
        # silhouettes, not near-black, gradient allowed (it is the point here).
        zone = blend & alpha_mask(lumina) & alpha_mask(cycles) & (cycles[..., 0] > 1e-3)
        zone &= np.abs(cycles[..., 2] - cycles[..., 0]) < 1e-6
        value, bias = relative_difference(lumina, cycles, zone)
        record_parity(name, "blend-zone pixels", int(zone.sum()), ">= 1000")
        record_parity(name, "blend zone: mean relative difference", value, f"<= {TARGET}")
        record_parity(name, "blend zone: bias", bias, "(report)")
        assert zone.sum() >= 1000
        assert value <= TARGET


# --- light settings that change Cycles' light: temperature and a scaled spot cone -------

def test_light_temperature(tmp_path):
    if not blender_has(bpy.types.Light, "use_temperature"):
        # Blender 4.2 has no light temperature (4.5 added it): a light is its Color, which
        # every other parity case here checks, and Lumina reads no temperature there.
        assert "temperature" not in bpy.types.Light.bl_rna.properties
        return

    def warm(light):
        light.data.use_temperature = True
        light.data.temperature = 3000.0

    lumina, cycles = render_both(light_on_ground_scene("POINT", {}, warm), tmp_path, "warm")
    check_parity("point light, use_temperature 3000 K", lumina, cycles, min_pixels=15000)


def test_spot_cone_follows_object_scale(tmp_path):
    def stretch(light):
        light.scale = (1.0, 2.0, 1.0)

    lumina, cycles = render_both(light_on_ground_scene("SPOT", {}, stretch), tmp_path,
                                 "stretched")
    check_parity("spot light scaled (1, 2, 1)", lumina, cycles, min_pixels=1500)


# --- 4. camera projection ----------------------------------------------------------------

CAMERA_CASES = {
    "perspective, shift (0.12, -0.08), 200x120": (
        200, 120, {"shift_x": 0.12, "shift_y": -0.08}),
    "orthographic, shift (-0.1, 0.15), 200x120": (
        200, 120, {"type": "ORTHO", "ortho_scale": 7.0, "shift_x": -0.1, "shift_y": 0.15}),
    "perspective, sensor fit VERTICAL, 120x180": (
        120, 180, {"sensor_fit": "VERTICAL", "sensor_height": 30.0, "shift_x": 0.05}),
    "perspective, sensor fit HORIZONTAL on a tall frame, 120x180": (
        120, 180, {"sensor_fit": "HORIZONTAL", "shift_y": 0.1}),
    "perspective, pixel aspect 2:1, shift x, 160x120": (
        160, 120, {"render.pixel_aspect_x": 2.0, "shift_x": 0.1}),
    "perspective, pixel aspect 1:1.5, shift y, 160x120": (
        160, 120, {"render.pixel_aspect_y": 1.5, "shift_y": 0.1}),
    "orthographic, VERTICAL, pixel aspect 1.3:1, 150x100": (
        150, 100, {"type": "ORTHO", "ortho_scale": 6.0, "sensor_fit": "VERTICAL",
                   "render.pixel_aspect_x": 1.3, "shift_x": 0.1}),
}


def camera_scene(width, height, settings):
    def build(engine):
        scene = fresh_scene(engine, width, height)
        scene.render.film_transparent = True
        material = diffuse_bsdf_material("Grey", (0.8, 0.8, 0.8))
        # Objects spread to the frame's edges and at several depths, so a wrong shift,
        # fit or aspect moves silhouettes.
        spots = [(-2.2, 0.0, 1.2), (2.0, 1.0, -1.0), (0.0, -0.5, 0.0), (1.5, -1.0, 1.6),
                 (-1.8, 1.5, -1.4), (3.0, 2.0, 0.6), (-3.2, -0.5, -0.4)]
        for i, location in enumerate(spots):
            if i % 2 == 0:
                bpy.ops.mesh.primitive_monkey_add(size=1.6, location=location,
                                                  rotation=(0.3 * i, 0.2, 0.5 * i))
            else:
                bpy.ops.mesh.primitive_ico_sphere_add(subdivisions=2, radius=0.9,
                                                      location=location)
            bpy.context.active_object.data.materials.append(material)
        camera = scenes.add_camera((0.3, -8.0, 0.4), (0.0, 0.0, 0.0), lens=35.0)
        for key, value in settings.items():
            if key.startswith("render."):
                setattr(scene.render, key[len("render."):], value)
            else:
                setattr(camera.data, key, value)
        scenes.add_light("SUN", "Sun", (0.0, 0.0, 5.0), 2.0)
        return scene
    return build


@pytest.mark.parametrize("case", list(CAMERA_CASES))
def test_camera_projection_masks(tmp_path, case):
    width, height, settings = CAMERA_CASES[case]
    lumina, cycles = render_both(camera_scene(width, height, settings), tmp_path, "camera",
                                 samples=1)
    assert lumina.shape == cycles.shape == (height, width, 4)
    a, b = alpha_mask(lumina), alpha_mask(cycles)
    agreement = float((a == b).mean())
    iou = float((a & b).sum() / max(1, (a | b).sum()))
    record_parity(f"camera: {case}", "object-mask agreement", agreement, f">= {MASK_AGREEMENT}")
    record_parity(f"camera: {case}", "object-mask IoU", iou, ">= 0.98")
    record_parity(f"camera: {case}", "coverage", float(b.mean()), "(report)")
    assert 0.05 < b.mean() < 0.95, "the objects must cover part of the frame"
    assert agreement >= MASK_AGREEMENT
    assert iou >= 0.98
