"""Surface attributes against Cycles (issue 14 item 1): a rotated, scaled, smooth UV sphere
whose Emission shows one attribute, rendered by Cycles (0 bounces, a 0.01 px filter: one
sample at each pixel centre), against the attribute Lumina exports and interpolates at the
hit of the same pixel's camera ray (engine/tracer/attributes.py hit_attributes): the
active UV map, a byte colour attribute on points (decoded to linear), generated
coordinates, and the UV map's tangent as Cycles' Tangent node gives it (world space,
perpendicular to the shading normal), shown as (t + 1) / 2.

Numbers are printed with -s (lines starting with ATTRIBUTES |)."""

import bpy
import numpy as np
import pytest

from engine.tracer.accel import Accelerator
from engine.tracer.attributes import hit_attributes
from engine.tracer.camera import generate_camera_rays
from engine.tracer.interaction import surface_interaction
from tests.support.cycles import (
    ensure_lumina,
    erode,
    fresh_scene,
    render_linear,
    scenes,
    set_cycles,
)

SIZE = 96


def emission_of(key):
    """A material whose Emission Color is what `key` reads (tangents as (t + 1) / 2)."""
    material = scenes.shader_material(f"Show {key}", "ShaderNodeEmission", Strength=1.0)
    tree = material.node_tree
    emission = tree.nodes["Emission"]
    if key == "color:Paint":
        source = tree.nodes.new("ShaderNodeVertexColor")
        source.layer_name = "Paint"
        output = source.outputs["Color"]
    elif key == "tangent:":
        tangent = tree.nodes.new("ShaderNodeTangent")
        tangent.direction_type = "UV_MAP"
        half = tree.nodes.new("ShaderNodeVectorMath")
        half.operation = "MULTIPLY_ADD"
        half.inputs[1].default_value = (0.5, 0.5, 0.5)
        half.inputs[2].default_value = (0.5, 0.5, 0.5)
        tree.links.new(tangent.outputs["Tangent"], half.inputs[0])
        output = half.outputs[0]
    else:
        coords = tree.nodes.new("ShaderNodeTexCoord")
        output = coords.outputs["UV" if key == "uv:" else "Generated"]
    tree.links.new(output, emission.inputs["Color"])
    return material


def sphere_scene(engine, key, mesh="sphere"):
    scene = fresh_scene(engine, SIZE, SIZE)
    if mesh == "sphere":
        ball = scenes.smooth_sphere("Ball", (0.0, 0.0, 0.0), 1.0, emission_of(key),
                                    segments=24, rings=12)
    else:
        if mesh == "suzanne":  # quads, subdivided once and applied (the primitive's UVs)
            bpy.ops.mesh.primitive_monkey_add()
            ball = bpy.context.active_object
            ball.modifiers.new("Subdivision", "SUBSURF").levels = 1
            bpy.ops.object.modifier_apply(modifier="Subdivision")
        else:  # a cylinder with 12-cornered n-gon caps, turned to show one
            bpy.ops.mesh.primitive_cylinder_add(vertices=12, end_fill_type="NGON")
            ball = bpy.context.active_object
        bpy.ops.object.shade_smooth()
        ball.data.materials.append(emission_of(key))
    ball.rotation_euler = (0.4, -0.3, 0.9)
    ball.scale = (1.3, 1.3, 1.3)
    paint = ball.data.color_attributes.new("Paint", "BYTE_COLOR", "POINT")
    paint.data.foreach_set("color_srgb", np.random.default_rng(4).uniform(
        0, 1, len(paint.data) * 4))
    scenes.add_camera((0.0, -5.0, 1.0), (0.0, 0.0, 0.0), lens=50.0)
    set_cycles(scene, samples=1)
    return scene


def lumina_values(key):
    """(SIZE, SIZE, 3) top to bottom: the exported attribute at each pixel centre's hit
    (NaN where the ray misses)."""
    export = ensure_lumina().engine.export
    data = export.export_scene(bpy.context.evaluated_depsgraph_get())
    accel = Accelerator(data)
    y, x = np.mgrid[0:SIZE, 0:SIZE]
    px, py = (x.ravel() + 0.5), (y.ravel() + 0.5)  # rows from the bottom
    origins, directions, t_max, _ = generate_camera_rays(data.camera, px, py)
    hits = accel.intersect(origins, directions, t_max)
    rows = np.flatnonzero(hits.hit)
    si = surface_interaction(data, accel, hits, rows, origins, directions)
    values = hit_attributes(data, si, [key])[key]
    if key == "tangent:":
        values = values[:3] * 0.5 + 0.5
    image = np.full((SIZE * SIZE, 3), np.nan)
    k = min(3, len(values))
    image[rows, :k] = values[:k].T
    if k < 3:
        image[rows, k:] = 0.0
    return image.reshape(SIZE, SIZE, 3)[::-1]


@pytest.mark.parametrize("key", ["uv:", "color:Paint", "generated", "tangent:"])
def test_attributes_at_hits_match_cycles(key, tmp_path):
    ensure_lumina()
    scene = sphere_scene("CYCLES", key)
    cycles = render_linear(scene, tmp_path / "cycles.exr", "CYCLES")[..., :3]
    lumina = lumina_values(key)
    inside = erode(np.isfinite(lumina).all(axis=-1) & (cycles.max(axis=-1) > 0), 2)
    difference = np.abs(lumina - cycles).max(axis=-1)[inside]
    worst, p99 = float(difference.max()), float(np.percentile(difference, 99))
    print(f"ATTRIBUTES | {key} | pixels {inside.sum()} | mean {difference.mean():.2e} | "
          f"p99 {p99:.2e} | max {worst:.2e}")
    assert inside.sum() > 0.3 * SIZE * SIZE
    # The same numbers, to float32 rounding (measured: max 5.4e-6, the colour's).
    assert worst < 1e-4, (difference.mean(), p99, worst)


@pytest.mark.parametrize("mesh", ["suzanne", "ngons"])
def test_quad_and_ngon_tangents_are_cycles_mikktspace_over_triangles(mesh, tmp_path):
    """Lumina's tangents (MikkTSpace over the exported triangles, export/attributes.py
    triangle_tangents) against Cycles' (MikkTSpace over its triangles) on Suzanne's quads
    and a cylinder's n-gon caps. Blender's calc_tangents over the faces gave Suzanne a
    median 0.37 and a max 27 degrees, the n-gons' UV-gradient fallback more."""
    ensure_lumina()
    scene = sphere_scene("CYCLES", "tangent:", mesh=mesh)
    cycles = render_linear(scene, tmp_path / "cycles.exr", "CYCLES")[..., :3]
    lumina = lumina_values("tangent:")
    inside = erode(np.isfinite(lumina).all(axis=-1) & (cycles.max(axis=-1) > 0), 1)
    a, b = lumina[inside] * 2 - 1, cycles[inside] * 2 - 1
    cosine = (a * b).sum(-1) / np.linalg.norm(a, axis=-1) / np.linalg.norm(b, axis=-1)
    degrees = np.degrees(np.arccos(np.clip(cosine, -1, 1)))
    print(f"ATTRIBUTES | tangent: on {mesh} | pixels {inside.sum()} | median "
          f"{np.median(degrees):.4f} deg | mean {degrees.mean():.4f} deg | p99 "
          f"{np.percentile(degrees, 99):.3f} deg | max {degrees.max():.3f} deg")
    assert inside.sum() > 0.1 * SIZE * SIZE
    # Measured: Suzanne median 0.000, max 0.02 degrees (float32 and interpolation).
    assert np.median(degrees) < 0.01 and degrees.max() < 0.5
