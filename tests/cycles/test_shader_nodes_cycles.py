"""Lumina's shader-node evaluation (engine/tracer/nodes.py via the compiled programs) against
Cycles' own, node by node: each material is Emission of Strength 1 whose Color is one node's
output, fed by values that vary over the tile (a = 4u - 2, b = 4v - 2 from the UV square),
and one orthographic render of a grid of tiles per node family gives Cycles' value and
Lumina's at every pixel centre (0.01 px filter, no lights: the pixel is the emission).

Negative values are clipped to 0 in both (Lumina's film does not keep negative radiance);
a pixel agrees when |L - C| <= 2e-3 (1 + |C|). Discontinuous nodes (floor, compare,
checker, brick) may flip at a pixel whose centre lies on their edge, so each tile needs
99 % of its pixels to agree.
"""

import bpy
import numpy as np
import pytest

from tests.support import shader_graphs as graphs
from tests.support.cycles import fresh_scene, record_parity, render_linear, set_cycles
from tests.support.shader_graphs import emission_material, link, node, tile_grid

TOLERANCE = 2e-3
AGREEING = 0.99
COLUMNS = 8
PIXELS = 16

MATH_OPERATIONS = [e.identifier for e in bpy.types.ShaderNodeMath.bl_rna.properties[
    "operation"].enum_items]
VECTOR_OPERATIONS = [e.identifier for e in bpy.types.ShaderNodeVectorMath.bl_rna.properties[
    "operation"].enum_items]
BLEND_TYPES = [e.identifier for e in bpy.types.ShaderNodeMix.bl_rna.properties[
    "blend_type"].enum_items]


def combine(tree, x, y, z):
    n = node(tree, "ShaderNodeCombineXYZ")
    for socket, value in zip("XYZ", (x, y, z)):
        if isinstance(value, float):
            n.inputs[socket].default_value = value
        else:
            link(tree, value, n.inputs[socket])
    return n.outputs["Vector"]


# Operations whose result jumps wherever a / b crosses an integer: their b is kept in
# [0.8, 1.8] (b / 4 + 1.3), away from 0 where the jumps crowd within a pixel.
PERIODIC = {"MODULO", "FLOORED_MODULO", "WRAP", "SNAP", "PINGPONG"}


def shifted(tree, value):
    """value / 4 + 1.3: [-2, 2] mapped into [0.8, 1.8]."""
    n = node(tree, "ShaderNodeMath", operation="MULTIPLY_ADD")
    link(tree, value, n.inputs[0])
    n.inputs[1].default_value, n.inputs[2].default_value = 0.25, 1.3
    return n.outputs[0]


def socket(n, identifier):
    return next(s for s in n.inputs if s.identifier == identifier)


def math_case(operation):
    def build(tree, a, b, uv):
        n = node(tree, "ShaderNodeMath", operation=operation)
        link(tree, a, n.inputs[0])
        link(tree, shifted(tree, b) if operation in PERIODIC else b, n.inputs[1])
        n.inputs[2].default_value = 0.5
        return n.outputs[0]
    return build


def vector_math_case(operation):
    def build(tree, a, b, uv):
        n = node(tree, "ShaderNodeVectorMath", operation=operation)
        link(tree, combine(tree, a, b, 0.5), n.inputs[0])
        second = (combine(tree, shifted(tree, b), 0.7, shifted(tree, a))
                  if operation in PERIODIC else combine(tree, b, 0.3, a))
        link(tree, second, n.inputs[1])
        third = combine(tree, 0.2, 0.1, 0.3) if operation == "WRAP" else combine(tree, 0.2, a, b)
        link(tree, third, n.inputs[2])
        n.inputs[3].default_value = 0.7  # Scale, and Refract's IOR
        value = operation in ("DOT_PRODUCT", "DISTANCE", "LENGTH")
        return n.outputs["Value" if value else "Vector"]
    return build


def mix_case(blend):
    def build(tree, a, b, uv):
        n = node(tree, "ShaderNodeMix", data_type="RGBA", blend_type=blend)
        socket(n, "Factor_Float").default_value = 0.7
        link(tree, uv, socket(n, "A_Color"))
        link(tree, combine(tree, 0.8, b, a), socket(n, "B_Color"))
        return next(o for o in n.outputs if o.identifier == "Result_Color")
    return build


def colour_node_case(kind, output="Color", **settings):
    """A node of one colour input (from the UV) plus constant settings of its inputs."""
    def build(tree, a, b, uv):
        n = node(tree, kind)
        for name, value in settings.items():
            n.inputs[name].default_value = value
        link(tree, uv, n.inputs["Color"])
        return n.outputs[output]
    return build


def map_range_case(kind, vector=False):
    def build(tree, a, b, uv):
        n = node(tree, "ShaderNodeMapRange", interpolation_type=kind,
                 data_type="FLOAT_VECTOR" if vector else "FLOAT", clamp=False)
        if vector:
            link(tree, combine(tree, a, b, 0.3), socket(n, "Vector"))
            socket(n, "From_Min_FLOAT3").default_value = (-1.1, 1.4, 0.1)
            socket(n, "Steps_FLOAT3").default_value = (4.0, 3.0, 2.0)
            return n.outputs["Vector"]
        link(tree, a, socket(n, "Value"))
        socket(n, "From Min").default_value, socket(n, "From Max").default_value = -1.5, 1.0
        socket(n, "Steps").default_value = 4.0
        return n.outputs["Result"]
    return build


def ramp_case(interpolation):
    def build(tree, a, b, uv):
        n = node(tree, "ShaderNodeValToRGB")
        ramp = n.color_ramp
        ramp.interpolation = interpolation
        ramp.elements[0].color = (0.1, 0.6, 0.2, 1.0)
        ramp.elements[1].color = (0.9, 0.2, 0.7, 1.0)
        middle = ramp.elements.new(0.4)
        middle.color = (0.3, 0.3, 0.9, 1.0)
        separate = node(tree, "ShaderNodeSeparateXYZ")
        link(tree, uv, separate.inputs["Vector"])
        link(tree, separate.outputs["X"], n.inputs["Fac"])
        return n.outputs["Color"]
    return build


def texture_case(kind, **settings):
    def build(tree, a, b, uv):
        n = node(tree, kind, **settings)
        link(tree, combine(tree, a, b, 0.25), n.inputs["Vector"])
        return n.outputs["Color"]
    return build


def noise_case(detail, distortion, normalize):
    def build(tree, a, b, uv):
        n = node(tree, "ShaderNodeTexNoise", normalize=normalize)
        n.inputs["Scale"].default_value = 2.5
        n.inputs["Detail"].default_value = detail
        n.inputs["Distortion"].default_value = distortion
        link(tree, combine(tree, a, b, 0.25), n.inputs["Vector"])
        return n.outputs["Color"]
    return build


def separate_combine_case(mode):
    """Separate Color in `mode`, its channels recombined as RGB (and back through Combine
    in the same mode, for the inverse)."""
    def build(tree, a, b, uv):
        separate = node(tree, "ShaderNodeSeparateColor", mode=mode)
        link(tree, uv, separate.inputs["Color"])
        combined = node(tree, "ShaderNodeCombineColor", mode=mode)
        for channel in ("Red", "Green", "Blue"):
            shifted = node(tree, "ShaderNodeMath", operation="MULTIPLY_ADD")
            link(tree, separate.outputs[channel], shifted.inputs[0])
            shifted.inputs[1].default_value, shifted.inputs[2].default_value = 0.8, 0.1
            link(tree, shifted.outputs[0], combined.inputs[channel])
        return combined.outputs["Color"]
    return build


def mapping_case(kind):
    def build(tree, a, b, uv):
        n = node(tree, "ShaderNodeMapping", vector_type=kind)
        link(tree, combine(tree, a, b, 0.4), socket(n, "Vector"))
        socket(n, "Location").default_value = (0.2, -0.1, 0.3)
        socket(n, "Rotation").default_value = (0.3, 0.5, 0.9)
        socket(n, "Scale").default_value = (1.5, 0.7, 1.2)
        return n.outputs["Vector"]
    return build


FAMILIES = {
    "math": [(op, math_case(op)) for op in MATH_OPERATIONS],
    "vector math": [(op, vector_math_case(op)) for op in VECTOR_OPERATIONS],
    "mix colour": [(blend, mix_case(blend)) for blend in BLEND_TYPES],
    "colour": [
        ("invert", colour_node_case("ShaderNodeInvert", Fac=0.8)),
        ("gamma", colour_node_case("ShaderNodeGamma", Gamma=2.2)),
        ("bright/contrast", colour_node_case("ShaderNodeBrightContrast", Bright=0.1,
                                              Contrast=0.4)),
        ("hue/saturation/value", colour_node_case("ShaderNodeHueSaturation", Hue=0.3,
                                                   Saturation=1.4, Value=0.9, Fac=0.9)),
        ("separate/combine RGB", separate_combine_case("RGB")),
        ("separate/combine HSV", separate_combine_case("HSV")),
        ("separate/combine HSL", separate_combine_case("HSL")),
    ] + [(f"map range {k}", map_range_case(k)) for k in
         ("LINEAR", "STEPPED", "SMOOTHSTEP", "SMOOTHERSTEP")]
      + [(f"vector map range {k}", map_range_case(k, vector=True)) for k in
         ("LINEAR", "STEPPED", "SMOOTHSTEP", "SMOOTHERSTEP")]
      + [(f"ramp {k}", ramp_case(k)) for k in
         ("CONSTANT", "LINEAR", "EASE", "B_SPLINE", "CARDINAL")]
      + [(f"mapping {k}", mapping_case(k)) for k in ("POINT", "TEXTURE", "VECTOR", "NORMAL")],
    "textures": [("checker", texture_case("ShaderNodeTexChecker"))]
    + [(f"gradient {k}", texture_case("ShaderNodeTexGradient", gradient_type=k)) for k in
       ("LINEAR", "QUADRATIC", "EASING", "DIAGONAL", "SPHERICAL", "QUADRATIC_SPHERE", "RADIAL")]
    + [("brick", texture_case("ShaderNodeTexBrick", offset=0.3, offset_frequency=2,
                              squash=0.8, squash_frequency=3))]
    + [(f"noise {detail} {distortion} {normalize}", noise_case(detail, distortion, normalize))
       for detail, distortion, normalize in ((2.0, 0.0, True), (3.5, 0.0, True),
                                             (1.0, 0.6, True), (2.0, 0.0, False))],
}


def render_family(cases, tmp_path, engine):
    scene = fresh_scene(engine)
    materials = [emission_material(name, build) for name, build in cases]
    tile_grid(materials, COLUMNS, pixels=PIXELS)
    set_cycles(scene, samples=1)
    return render_linear(scene, tmp_path / f"{engine}.exr", engine)


def tile_window(index, count, shape):
    return graphs.tile_window(index, count, shape, COLUMNS, PIXELS)


@pytest.mark.parametrize("family", list(FAMILIES))
def test_nodes_evaluate_as_cycles(tmp_path, family, export_reports):
    cases = FAMILIES[family]
    lumina = np.maximum(render_family(cases, tmp_path, "LUMINA")[..., :3], 0.0)
    cycles = np.maximum(render_family(cases, tmp_path, "CYCLES")[..., :3], 0.0)
    failures = []
    for index, (name, _) in enumerate(cases):
        ys, xs = tile_window(index, len(cases), lumina.shape)
        lum, cyc = lumina[ys, xs], cycles[ys, xs]
        finite = np.isfinite(cyc).all(axis=-1) & (cyc.max(axis=-1) < 1e4)
        close = (np.abs(lum - cyc) <= TOLERANCE * (1.0 + np.abs(cyc))).all(axis=-1)
        share = float(close[finite].mean()) if finite.any() else 0.0
        record_parity(f"node {family}: {name}", "pixels agreeing", share, f">= {AGREEING}")
        if share < AGREEING:
            worst = np.unravel_index(np.argmax(np.abs(lum - cyc).max(-1) * finite), finite.shape)
            failures.append(f"{name}: {share:.1%} agree (Lumina {lum[worst]}, Cycles "
                            f"{cyc[worst]})")
    assert not failures, "; ".join(failures)
    assert not [w for r in export_reports for w in r.warnings], "a node was reported"
