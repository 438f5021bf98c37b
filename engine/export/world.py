"""The World -> a uniform world colour, or an environment image (tracer/environment.py).

The graphs read, as Cycles evaluates them: a Background node on the active World Output, its
Color from a constant, an Environment Texture, or a Mix / Add / Multiply (ShaderNodeMix or
the legacy MixRGB) of those with an unlinked factor, times its Strength; the texture's
Vector from the ray direction, a Texture Coordinate's Generated or Object output, through
any chain of Mapping nodes. Reroutes and muted nodes pass their input through, as Blender's
internal links do. Everything else gets one warning naming the node and what is used
instead. World Properties > Ray Visibility > Camera off shows black behind the scene.
"""

from dataclasses import dataclass, field

import numpy as np

from ..tracer.environment import EQUIRECTANGULAR, MIRROR_BALL, Environment, VectorStep
from .images import image_texels, missing_texels
from .materials import uses_nodes

# Blender's Environment Texture interpolation -> Cycles' (SVM treats Smart as Cubic).
INTERPOLATION = {"Linear": "Linear", "Closest": "Closest", "Cubic": "Cubic", "Smart": "Cubic"}
PROJECTION = {"EQUIRECTANGULAR": EQUIRECTANGULAR, "MIRROR_BALL": MIRROR_BALL}
PASS_THROUGH = {"NodeReroute"}


@dataclass
class World:
    """What the export hands the SceneData: the colour (or the environment) and visibility."""

    color: np.ndarray = field(default_factory=lambda: np.zeros(3, np.float32))
    environment: Environment = None
    camera: bool = True


@dataclass
class ColourTerm:
    """scale * texture + offset: a constant colour when texture is None."""

    offset: np.ndarray
    scale: np.ndarray = None
    texture: object = None  # the ShaderNodeTexEnvironment


def export_world(world, report):
    """The World of a Blender world datablock (None: black)."""
    if world is None:
        return World()
    camera = bool(getattr(getattr(world, "cycles_visibility", None), "camera", True))
    tree = getattr(world, "node_tree", None)
    if tree is None or not uses_nodes(world):
        return World(np.array(world.color[:3], np.float32), camera=camera)
    outputs = [n for n in tree.nodes if n.bl_idname == "ShaderNodeOutputWorld"]
    active = [n for n in outputs if getattr(n, "is_active_output", False)] or outputs
    surface = active[0].inputs.get("Surface") if active else None
    if surface is None:
        return World(np.array(world.color[:3], np.float32), camera=camera)
    node = linked_node(surface)
    if node is None:
        return World(camera=camera)  # an unlinked Surface: a black world, as in Cycles
    if node.bl_idname != "ShaderNodeBackground":
        report.warn(f"world shader '{node.name}' is not a Background node, so Lumina "
                    "renders the world's viewport colour; connect a Background node to "
                    "the World Output, or set World Properties > Viewport Display > Color")
        return World(np.array(world.color[:3], np.float32), camera=camera)
    strength = unlinked_value(node.inputs["Strength"], node, report)
    term = colour_term(node.inputs["Color"], world, report)
    if term.texture is None:
        return World(term.offset * np.float32(strength), camera=camera)
    environment = environment_of(term, strength, world, report)
    return World(environment.mean_radiance(), environment, camera)


def environment_of(term, strength, world, report):
    node = term.texture
    user = f"world '{world.name}', node '{node.name}'"
    texels, srgb = (image_texels(node.image, report, user) if node.image is not None
                    else (None, False))
    if node.image is None:
        report.warn(f"{user}: the Environment Texture has no image; Lumina renders it "
                    "magenta, as Cycles does; open an image in it")
    if texels is None:
        texels, srgb = missing_texels(), False
    return Environment(texels, projection=PROJECTION.get(node.projection, EQUIRECTANGULAR),
                       interpolation=INTERPOLATION.get(node.interpolation, "Linear"),
                       srgb=srgb, vector_steps=vector_steps(node, report),
                       scale=term.scale * np.float32(strength),
                       offset=term.offset * np.float32(strength),
                       name=node.image.name if node.image is not None else node.name)


# --- sockets and the nodes behind them ---------------------------------------------------

def linked_node(socket):
    """The node that feeds `socket`, through reroutes and muted nodes; None if unlinked."""
    output = linked_output(socket)
    return None if output is None else output.node


def linked_output(socket):
    """The output socket behind `socket` (through reroutes and muted nodes), or None."""
    seen = 0
    while socket is not None and socket.is_linked and seen < 256:
        link = socket.links[0]
        node = link.from_node
        if node.bl_idname not in PASS_THROUGH and not getattr(node, "mute", False):
            return link.from_socket
        socket = pass_through_input(node, link.from_socket)
        seen += 1
    return None


def pass_through_input(node, output):
    """The input a reroute or muted node passes to `output` (its internal link), or None."""
    if node.bl_idname in PASS_THROUGH:
        return node.inputs[0] if len(node.inputs) else None
    for link in getattr(node, "internal_links", ()):
        if link.to_socket == output:
            return link.from_socket
    return None


def unlinked_value(socket, node, report):
    """A float input's own value; a link there is warned about and ignored."""
    if socket.is_linked:
        report.warn(f"world node '{node.name}': its {socket.name} input is linked, which "
                    f"Lumina does not evaluate; it uses the input's own value "
                    f"{float(socket.default_value):g}")
    return float(socket.default_value)


def colour_term(socket, world, report):
    """The ColourTerm a colour input evaluates to."""
    output = linked_output(socket)
    if output is None:
        return ColourTerm(np.array(socket.default_value[:3], np.float32))
    node = output.node
    kind = node.bl_idname
    if kind == "ShaderNodeTexEnvironment":
        if output.name != "Color":
            report.warn(f"world node '{node.name}': its {output.name} output is not read; "
                        "Lumina uses its Color")
        return ColourTerm(np.zeros(3, np.float32), np.ones(3, np.float32), node)
    if kind == "ShaderNodeRGB":
        return ColourTerm(np.array(output.default_value[:3], np.float32))
    if kind in ("ShaderNodeMix", "ShaderNodeMixRGB"):
        return mixed_term(node, world, report)
    instead = np.array(socket.default_value[:3], np.float32)
    what = ("a Sky Texture, which Lumina does not evaluate" if kind == "ShaderNodeTexSky"
            else f"node '{node.name}' ({node.bl_label}), which Lumina does not evaluate")
    report.warn(f"world '{world.name}': the background colour comes from {what}; it renders "
                f"the input's own colour ({', '.join(f'{c:.3g}' for c in instead)}) instead; "
                "use an Environment Texture or a colour there, or unlink the input to set it")
    return ColourTerm(instead)


def mixed_term(node, world, report):
    """Mix (MIX, ADD, MULTIPLY blends) of two colour terms with an unlinked factor."""
    if node.bl_idname == "ShaderNodeMix" and getattr(node, "data_type", "RGBA") != "RGBA":
        report.warn(f"world node '{node.name}' mixes {node.data_type.lower()} values, which "
                    "Lumina does not evaluate; it uses the node's A colour")
    blend = getattr(node, "blend_type", "MIX")
    inputs = colour_inputs(node)
    factor = unlinked_value(inputs[0], node, report)
    factor = min(max(factor, 0.0), 1.0) if getattr(node, "clamp_factor", True) else factor
    a, b = (colour_term(s, world, report) for s in inputs[1:3])
    if getattr(node, "use_clamp", False) or getattr(node, "clamp_result", False):
        report.warn(f"world node '{node.name}' clamps its result, which Lumina does not do "
                    "for an environment; it mixes without the clamp")
    if a.texture is not None and b.texture is not None and a.texture != b.texture:
        report.warn(f"world node '{node.name}' combines two environment textures; Lumina "
                    f"evaluates one, '{a.texture.name}', and uses its other input's colour")
        b = ColourTerm(np.zeros(3, np.float32) if blend != "MULTIPLY" else np.ones(3, np.float32))
    return combine_terms(a, b, blend, np.float32(factor), node, report)


def colour_inputs(node):
    """(Factor, A, B) sockets: ShaderNodeMix has float, vector and colour sockets of each
    name (the RGBA ones are the colour sockets); MixRGB has Fac, Color1, Color2."""
    if node.bl_idname == "ShaderNodeMixRGB":
        return node.inputs["Fac"], node.inputs["Color1"], node.inputs["Color2"]
    colours = [s for s in node.inputs if s.type == "RGBA"]
    factor = next(s for s in node.inputs if s.name == "Factor" and s.type == "VALUE")
    return factor, colours[0], colours[1]


def combine_terms(a, b, blend, factor, node, report):
    """Blender's MIX, ADD (A + f B) and MULTIPLY (A (1 - f + f B)) blends of two terms; one
    of them must be constant where they multiply."""
    texture = a.texture if a.texture is not None else b.texture

    def scale_of(term):
        return term.scale if term.scale is not None else np.zeros(3, np.float32)

    if blend == "MIX":
        return ColourTerm((1 - factor) * a.offset + factor * b.offset,
                          (1 - factor) * scale_of(a) + factor * scale_of(b), texture)
    if blend == "ADD":
        return ColourTerm(a.offset + factor * b.offset, scale_of(a) + factor * scale_of(b),
                          texture)
    if blend == "MULTIPLY":
        if b.texture is None:
            tint = (1 - factor) + factor * b.offset
            return ColourTerm(a.offset * tint, scale_of(a) * tint, a.texture)
        if a.texture is None:
            return ColourTerm(a.offset * (1 - factor),
                              a.offset * factor * scale_of(b), b.texture)
    report.warn(f"world node '{node.name}' uses the {blend.title()} blend, which Lumina does "
                "not evaluate for an environment; it mixes as Mix")
    return combine_terms(a, b, "MIX", factor, node, report)


# --- the texture's vector -----------------------------------------------------------------

def vector_steps(node, report):
    """The VectorSteps from the ray direction to the texture's Vector input, in order."""
    steps = []
    socket = node.inputs.get("Vector")
    for _ in range(64):
        output = linked_output(socket) if socket is not None else None
        if output is None:
            break
        source = output.node
        if source.bl_idname == "ShaderNodeMapping":
            steps.append(mapping_step(source, report))
            socket = source.inputs.get("Vector")
            continue
        if source.bl_idname == "ShaderNodeTexCoord" and output.name in ("Generated", "Object"):
            if output.name == "Object" and getattr(source, "object", None) is not None:
                report.warn(f"world node '{source.name}': Object coordinates of object "
                            f"'{source.object.name}' are not evaluated; Lumina uses the ray "
                            "direction")
            break
        report.warn(f"world node '{node.name}': its Vector comes from '{source.name}' "
                    f"({output.name}), which Lumina does not evaluate; it uses the ray "
                    "direction")
        break
    if not texture_mapping_is_identity(node):
        report.warn(f"world node '{node.name}' has its own Texture Mapping (node editor > "
                    "sidebar), which Lumina ignores; use a Mapping node instead")
    return tuple(reversed(steps))


def mapping_step(node, report):
    """A Mapping node as a VectorStep (Cycles svm_mapping: Point R (v S) + L, Texture
    R^T (v - L) / S, Vector R (v S), Normal normalise(R (v / S)))."""
    location, rotation, scale = (np.array(unlinked_vector(node, name, report), np.float64)
                                 for name in ("Location", "Rotation", "Scale"))
    rotate = euler_to_matrix(rotation)
    kind = getattr(node, "vector_type", "POINT")
    inverse_scale = np.divide(1.0, scale, out=np.zeros(3), where=scale != 0.0)
    if kind == "TEXTURE":
        matrix = np.diag(inverse_scale) @ rotate.T
        return VectorStep(matrix, -(matrix @ location))
    if kind == "NORMAL":
        return VectorStep(rotate @ np.diag(inverse_scale), np.zeros(3), normalize=True)
    offset = location if kind == "POINT" else np.zeros(3)
    return VectorStep(rotate @ np.diag(scale), offset)


def unlinked_vector(node, name, report):
    socket = node.inputs.get(name)
    if socket is None:  # Vector and Normal types have no Location input
        return (0.0, 0.0, 0.0)
    if socket.is_linked:
        report.warn(f"world node '{node.name}': its {name} input is linked, which Lumina does "
                    "not evaluate; it uses the input's own value")
    return tuple(socket.default_value)


def euler_to_matrix(euler):
    """Cycles' euler_to_transform: XYZ Euler angles, R = Rz Ry Rx."""
    cx, cy, cz = np.cos(euler)
    sx, sy, sz = np.sin(euler)
    return np.array([[cy * cz, sy * sx * cz - cx * sz, sy * cx * cz + sx * sz],
                     [cy * sz, sy * sx * sz + cx * cz, sy * cx * sz - sx * cz],
                     [-sy, cy * sx, cy * cx]])


def texture_mapping_is_identity(node):
    mapping = getattr(node, "texture_mapping", None)
    if mapping is None:
        return True
    return (np.allclose(mapping.translation, 0.0) and np.allclose(mapping.rotation, 0.0)
            and np.allclose(mapping.scale, 1.0) and not mapping.use_min
            and not mapping.use_max and (mapping.mapping_x, mapping.mapping_y,
                                         mapping.mapping_z) == ("X", "Y", "Z"))

