"""Depth of field against Cycles (issue 18 item 1): the same thin lens (aperture from
F-stop and focal length, focus distance, blades and rotation, anamorphic ratio) rendered
by both engines. docs/camera.md quotes the numbers.

Both engines average the pixel's area here: Cycles with a 1 px box filter and many samples,
Lumina with UNIFORM n x n strata (each with its own lens sample), so the defocus blur is
the only thing that differs from the direct-lighting parity scenes. Cycles' own noise is
measured too, from two seeds, and reported beside the difference.
"""

import math

import numpy as np
import pytest

from tests.support.cycles import (
    assert_finite,
    comparison_mask,
    diffuse_bsdf_material,
    fresh_scene,
    plane,
    record_parity,
    relative_difference,
    render_linear,
    scenes,
    set_cycles,
)

TARGET = 0.03
CYCLES_SAMPLES = 1024  # the bokeh's moments; the boxes' pixels need fewer
BOXES_CYCLES_SAMPLES = 256
LUMINA_STRATA = 16  # 16 x 16 = 256 samples per pixel
SIZE = (96, 72)


def set_both(scene, seed=0, samples=CYCLES_SAMPLES):
    set_cycles(scene, samples=samples, filter_width=1.0, seed=seed)
    scene.cycles.pixel_filter_type = "BOX"
    scene.lumina.antialiasing = "UNIFORM"
    scene.lumina.samples = LUMINA_STRATA


def boxes_scene(engine, seed=0, blades=0, rotation=0.0, ratio=1.0):
    """Three cubes at 4, 6 and 10 units on a ground plane, focused on the middle one at
    f/0.125 with a 50 mm lens (aperture radius 0.2): the near and far cubes blur by about
    4 px, the far ground by up to 7."""
    # A black world: Lumina's ambient term from the world is not occluded (Cycles' world
    # light is), a difference of the shading (1.4 % here) that would hide the lens's.
    scene = fresh_scene(engine, *SIZE, world=(0.0, 0.0, 0.0))
    set_both(scene, seed, BOXES_CYCLES_SAMPLES)
    plane("Ground", 30.0, diffuse_bsdf_material("Ground", (0.6, 0.6, 0.6)))
    colours = ((0.8, 0.2, 0.1), (0.2, 0.7, 0.2), (0.2, 0.3, 0.8))
    for (x, y), colour in zip(((-0.9, -2.0), (0.0, 0.0), (1.5, 4.0)), colours):
        bpy_cube(f"Cube{x}", (x, y, 0.4), 0.8, diffuse_bsdf_material(f"C{x}", colour))
    scenes.add_light("POINT", "Lamp", (2.0, -4.0, 5.0), 1500.0)
    camera = scenes.add_camera((0.0, -6.0, 1.2), (0.0, 0.0, 0.4), lens=50.0)
    set_depth_of_field(camera, 6.0, 0.125, blades, rotation, ratio)
    return scene


def set_depth_of_field(camera, distance, fstop, blades, rotation, ratio):
    """The camera's Depth of Field on, focused at `distance`, with this aperture."""
    dof = camera.data.dof
    dof.use_dof = True
    dof.focus_distance = distance
    dof.aperture_fstop = fstop
    dof.aperture_blades = blades
    dof.aperture_rotation = rotation
    dof.aperture_ratio = ratio


def bpy_cube(name, location, size, material):
    h = size / 2.0
    vertices = [(x, y, z) for z in (-h, h) for y in (-h, h) for x in (-h, h)]
    faces = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2),
             (1, 3, 7, 5)]
    return scenes.mesh_object(name, vertices, faces, material, location=location)


BEADS = (-3.0, 0.0, 3.0)  # x of the three beads: one third of the frame each


def bokeh_scene(engine, seed=0, blades=6, rotation=0.35, ratio=1.0):
    """Three small emissive spheres (about 5 px) far behind the focus plane on a black world:
    each images to the aperture's shape (blades, rotation, ratio), about 16 px across,
    blurred by the sphere's own disk."""
    scene = fresh_scene(engine, *SIZE, world=(0.0, 0.0, 0.0))
    set_both(scene, seed)
    lamp = scenes.shader_material("Lamp", "ShaderNodeEmission", Color=(1.0, 0.9, 0.7, 1.0),
                                  Strength=20.0)
    for x, z in zip(BEADS, (0.6, 0.0, -0.7)):
        scenes.smooth_sphere(f"Bead{x}", (x, 12.0, z), 0.25, lamp, 32, 16)
    camera = scenes.add_camera((0.0, -2.0, 0.0), (0.0, 12.0, 0.0), lens=50.0)
    set_depth_of_field(camera, 1.0, 0.45, blades, rotation, ratio)
    return scene


def bokeh_statistics(image, blades):
    """Per bead (one third of the frame each): flux, centroid, second moments <x^2>, <y^2>,
    <xy> and, for a polygon, the phase of its blades-fold angular harmonic (the direction
    of its corners)."""
    luma = image[..., :3].sum(axis=-1)[::-1]  # rows bottom to top, as the film
    h, w = luma.shape
    ys, xs = np.mgrid[0:h, 0:w] + 0.5
    rows = []
    for k in range(len(BEADS)):
        part = np.zeros_like(luma)
        part[:, k * w // 3:(k + 1) * w // 3] = luma[:, k * w // 3:(k + 1) * w // 3]
        flux = part.sum()
        cx, cy = (part * xs).sum() / flux, (part * ys).sum() / flux
        dx, dy = xs - cx, ys - cy
        m = [(part * a).sum() / flux for a in (dx * dx, dy * dy, dx * dy)]
        phase = None
        if blades >= 3:
            phase = np.angle((part * (dx * dx + dy * dy) ** 2
                              * np.exp(1j * blades * np.arctan2(dy, dx))).sum())
        rows.append((flux, cx, cy, m, phase))
    return rows


def render(build, tmp_path, name, engine, **kwargs):
    image = render_linear(build(engine, **kwargs), tmp_path / f"{name}_{engine}.exr", engine)
    assert_finite(image)
    return image


@pytest.mark.parametrize("blades, ratio", [(0, 1.0), (5, 1.6)])
def test_a_defocused_scene_matches_cycles(tmp_path, blades, ratio):
    name = f"dof boxes blades {blades} ratio {ratio}"
    kwargs = dict(blades=blades, rotation=math.radians(10.0), ratio=ratio)
    lumina = render(boxes_scene, tmp_path, "boxes", "LUMINA", **kwargs)
    cycles = render(boxes_scene, tmp_path, "boxes", "CYCLES", **kwargs)
    cycles_again = render(boxes_scene, tmp_path, "boxes2", "CYCLES", seed=7, **kwargs)
    mask = comparison_mask(lumina, cycles)
    value, bias = relative_difference(lumina, cycles, mask)
    noise, _ = relative_difference(cycles_again, cycles, mask)
    whole = np.ones(mask.shape, bool)
    everywhere, _ = relative_difference(lumina, cycles, whole)
    noise_everywhere, _ = relative_difference(cycles_again, cycles, whole)
    record_parity(name, "pixels compared", int(mask.sum()), ">= 30 %")
    record_parity(name, "mean relative sum|L-C|/sum C", value, TARGET)
    record_parity(name, "bias", bias, "(report)")
    record_parity(name, "Cycles seed-to-seed, same mask", noise, "(report)")
    record_parity(name, "mean relative, every pixel", everywhere, TARGET)
    record_parity(name, "Cycles seed-to-seed, every pixel", noise_everywhere, "(report)")
    assert mask.mean() > 0.3
    assert value < TARGET and abs(bias) < 0.005
    assert everywhere < TARGET


@pytest.mark.parametrize("blades, rotation, ratio", [
    (6, math.radians(20.0), 1.0), (5, math.radians(-30.0), 1.0), (0, 0.0, 2.0)])
def test_bokeh_shapes_match_cycles(tmp_path, blades, rotation, ratio):
    """The shape of each bead's bokeh, by its flux, centroid, second moments (within 4 %:
    about 2 % is the two engines' sampling noise on a 5 px bead) and the direction of its
    corners: a blade count, rotation or ratio read differently from Cycles would turn or
    squeeze them. (Per pixel, a bokeh's lens hits are noisy in both engines; its moments
    are not.)"""
    name = f"dof bokeh blades {blades} rotation {math.degrees(rotation):.0f} ratio {ratio}"
    kwargs = dict(blades=blades, rotation=rotation, ratio=ratio)
    lumina = render(bokeh_scene, tmp_path, "bokeh", "LUMINA", **kwargs)
    cycles = render(bokeh_scene, tmp_path, "bokeh", "CYCLES", **kwargs)
    whole = np.ones(lumina.shape[:2], bool)
    value, bias = relative_difference(lumina, cycles, whole)
    record_parity(name, "mean relative sum|L-C|/sum C, every pixel", value, "(report)")
    record_parity(name, "bias", bias, "(report)")
    worst_size = worst_turn = 0.0
    for ours, theirs in zip(bokeh_statistics(lumina, blades), bokeh_statistics(cycles, blades)):
        # Flux: each pixel's lens strata meet its pixel strata in a random order, so each
        # lens stratum integrates the film with one random point per pixel (about 1 %
        # noise on a 5 px bead at 256 samples).
        assert abs(ours[0] / theirs[0] - 1.0) < 0.03
        assert abs(ours[1] - theirs[1]) < 0.25 and abs(ours[2] - theirs[2]) < 0.25
        mxx, myy, mxy = ours[3]
        cxx, cyy, cxy = theirs[3]
        assert cxx + cyy > 12.0  # about 16 px across (half that in x at ratio 2)
        size = max(abs(mxx / cxx - 1.0), abs(myy / cyy - 1.0))
        worst_size = max(worst_size, size)
        assert size < 0.04
        assert abs(mxy - cxy) < 0.03 * math.sqrt(cxx * cyy)
        if blades >= 3:
            turn = abs(np.angle(np.exp(1j * (ours[4] - theirs[4])))) / blades
            worst_turn = max(worst_turn, math.degrees(turn))
            assert math.degrees(turn) < 2.0
    record_parity(name, "worst second-moment ratio - 1", worst_size, 0.04)
    if blades >= 3:
        record_parity(name, "worst corner direction difference (degrees)", worst_turn, 2.0)
