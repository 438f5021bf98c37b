"""Compiled material programs: a flat list of instructions over registers, evaluated on a
batch of hits with whole-array numpy (Python loops over instructions only, never over hits).

engine/export/shader_graph.py compiles a node tree into a ShaderProgram; surface.py runs it
for the hits of its material. A register holds a float32 (k, N) array, or a (k, 1)
constant that broadcasts. Instruction ops are the node functions of nodes.py.
"""

from dataclasses import dataclass, field, replace

import numpy as np

from . import nodes
from .nodes import f32
from .textures import jacobian_footprint

F32 = np.float32


@dataclass(frozen=True)
class Instruction:
    op: str  # a key of OPS
    args: tuple  # register indices read
    out: tuple  # register indices written
    params: tuple = ()  # the node's settings (hashable), passed to the op


@dataclass
class ShaderProgram:
    """One material's node tree: registers 0..len(constants)-1 start as the constants
    (None for registers the instructions write); outputs name the Materials.TABLE_ROWS row
    each register drives; normal is the register of the shading normal, or None."""

    name: str
    constants: list
    instructions: list
    outputs: dict
    normal: int = None
    attributes: frozenset = frozenset()  # corner-attribute keys the program reads
    textures: tuple = ()  # SceneData.textures indices it samples
    needs: frozenset = frozenset()  # hit quantities beyond attributes: "p", "wo", "ng", "ns"
    # A textured program's "uvgradient:<map>" key: the Jacobian of the UV map its image
    # lookups' footprints are measured on (footprint_gradient_key unless given), one of its
    # attributes; None without textures.
    uv_gradient: str = None

    def __post_init__(self):
        self.attributes = frozenset(self.attributes)
        if self.textures:
            self.uv_gradient = self.uv_gradient or footprint_gradient_key(self.attributes)
            self.attributes |= {self.uv_gradient}

    def drives(self, row):
        """Whether the program sets `row` to a value that varies between hits."""
        register = self.outputs.get(row)
        return register is not None and self.constants[register] is None


def footprint_gradient_key(attributes):
    """The "uvgradient:" key of the UV map textures' footprints are measured on: the first
    UV map read, else the active one."""
    uv = min((k for k in attributes if k.startswith("uv:")), default="uv:")
    return "uvgradient:" + uv[len("uv:"):]


@dataclass
class HitInputs:
    """What a program reads at its hits: geometry (3, N) float32 rows, the corner
    attributes (key -> (k, N)) and the scene's textures."""

    n: int
    p: np.ndarray = None
    ns: np.ndarray = None
    ng: np.ndarray = None
    wo: np.ndarray = None
    attributes: dict = field(default_factory=dict)
    textures: list = field(default_factory=list)
    # (N,) ray-cone width |w| at the hits (cones.cone_at_hits), or None: no cones, level 0.
    cone_width: np.ndarray = None
    # The program's ShaderProgram.uv_gradient (evaluate sets it with the textures).
    uv_gradient: str = None
    # (3, 3, N) object-to-world normal matrices (inverse transpose), for object-space
    # normal maps; None when no program asks for them.
    object_normal_matrix: np.ndarray = None
    # shift(dp (3, N)) -> the HitInputs at p + dp (a Bump's offset evaluations), and the
    # (N,) length of those offsets.
    shift: object = None
    bump_offset: np.ndarray = None
    # What image_filter derived once for all image nodes of the batch (the footprint
    # ellipse): hit quantities, not per texture.
    shared: dict = field(default_factory=dict)


def evaluate(program, hits):
    """{row name: (k, N) float32} of the program at the hits, and the shading normal
    (3, N) or None."""
    registers = list(program.constants)
    hits = replace(hits, textures=program.textures, uv_gradient=program.uv_gradient)
    for ins in program.instructions:
        values = OPS[ins.op](hits, ins.params, *[registers[a] for a in ins.args])
        for register, value in zip(ins.out, values):
            registers[register] = value
    rows = {name: np.broadcast_to(registers[r], registers[r].shape[:1] + (hits.n,))
            for name, r in program.outputs.items()}
    normal = None if program.normal is None else registers[program.normal]
    return rows, normal


def op_math(hits, params, a, b, c):
    operation, use_clamp = params
    return (nodes.math_node(operation, a, b, c, use_clamp),)


def op_vector_math(hits, params, a, b, c, scale):
    return nodes.vector_math_node(params[0], a, b, c, scale)


def op_mix_color(hits, params, t, a, b):
    blend, clamp_factor, clamp_result = params
    return (nodes.mix_color(blend, t, a, b, clamp_factor, clamp_result),)


def op_mix_values(hits, params, t, a, b):
    return (nodes.mix_values(t, a, b, params[0]),)


def op_ramp(hits, params, fac):
    table, interpolate = params
    return nodes.ramp_lookup(np.asarray(table, np.float32).reshape(-1, 4), fac, interpolate)


def op_separate(hits, params, colour):
    values = nodes.SEPARATE_COLOR[params[0]](np.broadcast_to(f32(colour), (3,) + colour.shape[1:]))
    return values[0:1], values[1:2], values[2:3]


def op_combine(hits, params, x, y, z):
    x, y, z = np.broadcast_arrays(f32(x), f32(y), f32(z))
    return (nodes.COMBINE_COLOR[params[0]](np.concatenate([x, y, z])),)


def op_geometry(hits, params):
    """A hit quantity (3, N): "p" position, "ns" shading normal, "ng" true normal, "wo"
    incoming (towards the viewer), "reflection" (the view ray mirrored about ns)."""
    name = params[0]
    if name == "reflection":
        d = -hits.wo
        return (f32(d - 2.0 * nodes.dot3(d, hits.ns) * hits.ns),)
    return (f32(getattr(hits, name)),)


def op_attribute(hits, params):
    """A corner attribute interpolated at the hits, padded to `width` rows: (k, N) ->
    (width, N) (a UV map's (u, v) gains w = 0 as Blender's vectors do)."""
    key, first, width = params
    value = hits.attributes[key][first:first + width]
    if len(value) < width:
        value = np.concatenate([value, np.zeros((width - len(value), value.shape[1]), F32)])
    return (f32(value),)


def op_image(hits, params, vector):
    """The Image Texture node (flat projection): Texture.sample at the vector's (x, y)."""
    index, interpolation, extension, alpha_mode, alpha_linked = params
    texture = hits.textures[index]
    uv = np.ascontiguousarray(np.broadcast_to(f32(vector)[0:2], (2, hits.n)))
    colour, alpha = texture.sample(uv, interpolation=interpolation, extension=extension,
                                   alpha_mode=alpha_mode, alpha_linked=alpha_linked,
                                   **image_filter(texture, hits))
    return f32(colour), f32(alpha).reshape(1, -1)


def image_filter(texture, hits):
    """Texture.sample's filtering arguments at the hits: the anisotropic footprint ellipse
    of the ray cone's width through the UV map's Jacobian (the program's uv_gradient
    attribute; docs/materials.md "The checker target": 0.24-0.27x the bilinear RMSE, where
    isotropic levels reach 0.51x), computed once per batch and shared by the program's
    image nodes; nothing (level 0, Cycles' lookup) without ray cones."""
    if hits.cone_width is None or not hasattr(texture, "level_of_detail"):
        return {}
    # Keyed by the UV map: a bump's height program shares `shared` with its material and
    # may read another map.
    key = hits.uv_gradient
    if key not in hits.shared:
        hits.shared[key] = jacobian_footprint(hits.cone_width, -hits.wo, hits.ng,
                                              hits.attributes[key].reshape(2, 3, -1))
    return {"footprint": hits.shared[key]}


def op_normal_map(hits, params, strength, colour, tangent=None):
    """svm/tex_coord.h svm_node_normal_map: tangent space (tangent (4, N) world xyz + sign),
    or object / world space (already world) colours in [0, 1] mapped to [-1, 1]; Strength
    blends from the shading normal."""
    space = params[0]
    c = 2.0 * (np.broadcast_to(f32(colour), (3, hits.n)) - 0.5)
    ns = hits.ns
    if space == "TANGENT":
        t = tangent[0:3]
        b = tangent[3:4] * nodes.cross3(ns, t)
        n = nodes.safe_normalize3(c[0:1] * t + c[1:2] * b + c[2:3] * ns)
    else:
        n = nodes.safe_normalize3(c)
        if space == "OBJECT" and hits.object_normal_matrix is not None:
            n = nodes.safe_normalize3(nodes.apply3(hits.object_normal_matrix, n))
    strength = np.maximum(f32(strength), 0.0)
    n = np.where(strength != 1.0, nodes.safe_normalize3(ns + (n - ns) * strength), n)
    zero = nodes.dot3(n, n) == 0.0
    return (f32(np.where(zero, ns, n)),)


def op_bump(hits, params, strength, distance, normal):
    """svm/bump.h svm_node_set_bump with dP.dx, dP.dy = e T, e B (T, B orthonormal to the
    normal, e = hits.bump_offset): N' = normalize(N - distance grad h) for the gradient
    of the height along the surface, by one-sided differences at the hit and at p + e T,
    p + e B; blended from N by Strength."""
    height, invert = params
    n = np.broadcast_to(f32(normal), (3, hits.n))
    t = nodes.safe_normalize3(nodes.cross3(perpendicular(n), n))
    b = nodes.cross3(n, t)
    e = hits.bump_offset.reshape(1, -1)
    h = evaluate(height, hits)[0]["value"]
    hx = evaluate(height, hits.shift(e * t))[0]["value"]
    hy = evaluate(height, hits.shift(e * b))[0]["value"]
    scale = -f32(distance) if invert else f32(distance)
    bumped = nodes.safe_normalize3(n - scale * ((hx - h) * t + (hy - h) * b) / e)
    strength = np.maximum(f32(strength), 0.0)
    zero = nodes.dot3(bumped, bumped) == 0.0
    out = nodes.safe_normalize3(strength * bumped + (1.0 - strength) * n)
    return (f32(np.where(zero, n, out)),)


def perpendicular(n):
    """A helper axis not parallel to each normal (x, or y where n is near x)."""
    helper = np.zeros_like(n)
    near_x = np.abs(n[0]) > 0.9
    helper[0] = np.where(near_x, 0.0, 1.0)
    helper[1] = np.where(near_x, 1.0, 0.0)
    return helper


def op_shininess(hits, params, roughness):
    """engine/export/materials.py roughness_to_shininess per hit: s = 2 / alpha^2 - 2 with
    alpha = max(r^2, 0.01), within [1, 1e4]."""
    alpha = np.maximum(f32(roughness) ** 2, F32(1e-2))
    return (f32(np.clip(2.0 / (alpha * alpha) - 2.0, 1.0, 1e4)),)


def op_blend(hits, params, weight_a, a, weight_b, b):
    """(w_a a + w_b b) / (w_a + w_b), a where both weights are 0: how Mix / Add Shader
    combine a parameter the two closures hold with their weights (shader_graph.py)."""
    total = f32(weight_a) + f32(weight_b)
    safe = np.where(total != 0.0, total, F32(1.0))
    return (f32(np.where(total != 0.0, (weight_a * a + weight_b * b) / safe, a)),)


def op_convert(hits, params, value):
    """Socket type conversions as Blender makes them (svm/convert.h): colour -> float by
    the luminance weights, vector -> float the average, float -> vector / colour
    broadcast."""
    kind = params[0]
    value = f32(value)
    if kind == "luminance":
        w = params[1]
        return (f32(w[0] * value[0:1] + w[1] * value[1:2] + w[2] * value[2:3]),)
    if kind == "average":
        return (f32((value[0:1] + value[1:2] + value[2:3]) * F32(1.0 / 3.0)),)
    return (np.repeat(value[0:1], 3, axis=0),)


OPS = {
    "math": op_math,
    "vector_math": op_vector_math,
    "mix_color": op_mix_color,
    "mix_values": op_mix_values,
    "map_range": lambda h, p, *a: (nodes.map_range(p[0], *a, p[1]),),
    "clamp": lambda h, p, v, lo, hi: (nodes.clamp_node(p[0], v, lo, hi),),
    "ramp": op_ramp,
    "invert": lambda h, p, fac, c: (nodes.invert(fac, c),),
    "gamma": lambda h, p, c, g: (nodes.gamma(c, g),),
    "bright_contrast": lambda h, p, c, b, k: (nodes.bright_contrast(c, b, k),),
    "hsv": lambda h, p, hue, sat, val, fac, c: (nodes.hue_saturation_value(hue, sat, val, fac, c),),
    "separate": op_separate,
    "combine": op_combine,
    "checker": lambda h, p, v, c1, c2, s: nodes.checker(v, c1, c2, s),
    "gradient": lambda h, p, v: nodes.gradient(p[0], v),
    "brick": lambda h, p, *a: nodes.brick_texture(*a, p),
    "noise": lambda h, p, v: nodes.noise_texture_3d(v, *p),
    "mapping": lambda h, p, v, loc, rot, s: (nodes.mapping(p[0], v, loc, rot, s),),
    "geometry": op_geometry,
    "attribute": op_attribute,
    "image": op_image,
    "normal_map": op_normal_map,
    "blend": op_blend,
    "bump": op_bump,
    "shininess": op_shininess,
    "convert": op_convert,
}


def constant_value(op, params, args):
    """Evaluate one instruction on constant (k, 1) registers (the compiler's constant
    folding): the tuple of outputs, or None when the op reads the hits."""
    if op in ("geometry", "attribute", "image", "normal_map", "bump"):
        return None
    return OPS[op](HitInputs(n=1), params, *args)
