"""A material's node tree -> a ShaderProgram (engine/tracer/shader_program.py), compiled once
per export: links, unlinked socket defaults, reroutes, muted nodes (their internal links),
nested node groups and Blender's socket conversions, down to the Materials.TABLE_ROWS rows
the shaders drive (engine/export/shader_closures.py). Instructions whose inputs are all
constant are evaluated here (constant folding), so a graph that varies nowhere gives
constant rows and no program. Whatever is not evaluated is reported once, naming the
material, the node and the value used instead.

Reads node trees through node and socket attributes only (no bpy import).
"""

from dataclasses import dataclass

import numpy as np

from ..tracer.scene import Materials
from ..tracer.shader_program import (
    Instruction,
    ShaderProgram,
    constant_value,
    footprint_gradient_key,
)
from .shader_closures import CLOSURE_NODES
from .shader_surface import SURFACE_NODES
from .shader_values import VALUE_NODES

# Cycles' colour -> float conversion is the scene's luminance (svm/convert.h
# linear_rgb_to_gray): Rec.709 weights for Blender's default scene-linear space.
LUMA = (0.2126, 0.7152, 0.0722)

# What a socket type holds, as rows of a register.
SOCKET_KIND = {"VALUE": "float", "INT": "float", "BOOLEAN": "float", "VECTOR": "vector",
               "RGBA": "color", "SHADER": "shader"}
WIDTH = {"float": 1, "vector": 3, "color": 3}


@dataclass
class Source:
    """Where an input socket's value comes from: an output socket of a node that computes
    (kind "link", with the group scope it lives in), or a socket's own default value."""

    kind: str
    socket: object
    scope: tuple = ()


def widest(params, widths):
    return (max(widths, default=1),)


# The rows (1 or 3) of each op's outputs, from its arguments' rows: what lets the builder
# drop x * 1, x + 0 and the like without changing a register's shape.
OUTPUT_WIDTHS = {
    "math": widest, "mix_values": widest, "map_range": widest, "clamp": widest,
    "shininess": widest, "blend": lambda p, w: (max(w[1], w[3]),),
    "convert": lambda p, w: (3,) if p[0] == "broadcast" else (1,),
    "vector_math": lambda p, w: (3, 1), "ramp": lambda p, w: (3, 1),
    "separate": lambda p, w: (1, 1, 1), "checker": lambda p, w: (3, 1),
    "gradient": lambda p, w: (3, 1), "brick": lambda p, w: (3, 1), "noise": lambda p, w: (3, 1),
    "image": lambda p, w: (3, 1), "attribute": lambda p, w: (p[2],),
}


class ProgramBuilder:
    """Registers and instructions of one program, with constant folding and the algebra
    of 0 and 1 (x * 1 = x + 0 = x - 0 = x, x * 0 = 0)."""

    def __init__(self):
        self.constants = []
        self.widths = []
        self.instructions = []
        self.attributes = set()
        self.needs = set()
        self.textures = []
        self._constant_index = {}

    def const(self, value):
        value = np.asarray(value, np.float32).reshape(-1, 1)
        key = (value.shape, value.tobytes())
        if key not in self._constant_index:
            self._constant_index[key] = len(self.constants)
            self.constants.append(value)
            self.widths.append(len(value))
        return self._constant_index[key]

    def is_const(self, register):
        return self.constants[register] is not None

    def value(self, register):
        return self.constants[register]

    def emit(self, op, args, n_out=1, params=()):
        """Registers of the op's outputs: constants when every argument is one."""
        args = tuple(args)
        if all(self.is_const(a) for a in args):
            folded = constant_value(op, params, [self.constants[a] for a in args])
            if folded is not None:
                return tuple(self.const(v) for v in folded)
        simpler = self.simplified(op, args, params)
        if simpler is not None:
            return (simpler,)
        widths = OUTPUT_WIDTHS.get(op, lambda p, w: (3,) * n_out)(
            params, [self.widths[a] for a in args])
        out = tuple(range(len(self.constants), len(self.constants) + n_out))
        self.constants.extend([None] * n_out)
        self.widths.extend(widths)
        self.instructions.append(Instruction(op, args, out, params))
        return out

    def constant_is(self, register, number):
        value = self.constants[register]
        return value is not None and bool((value == number).all())

    def simplified(self, op, args, params):
        """An existing register equal to the op's result (or a constant), or None."""
        if op == "blend":
            wa, a, wb, b = args
            keep = a if self.constant_is(wb, 0.0) else b if self.constant_is(wa, 0.0) else None
            other = b if keep == a else a
            if keep is not None and self.widths[keep] >= self.widths[other]:
                return keep
            return None
        if op != "math" or params[1]:
            return None
        operation, (a, b, _) = params[0], args
        for x, y in ((a, b), (b, a)):
            narrow = self.widths[y] <= self.widths[x]
            if operation == "MULTIPLY" and self.constant_is(y, 0.0):
                return self.const([0.0] * max(self.widths[x], self.widths[y]))
            if narrow and ((operation == "MULTIPLY" and self.constant_is(y, 1.0))
                           or (operation == "ADD" and self.constant_is(y, 0.0))):
                return x
        if operation == "SUBTRACT" and self.constant_is(b, 0.0) and \
                self.widths[b] <= self.widths[a]:
            return a
        return None

    def math(self, operation, a, b, c=None):
        c = self.const(0.0) if c is None else c
        return self.emit("math", (a, b, c), params=(operation, False))[0]

    def texture(self, texture):
        """The program's index of a Texture (each texture once)."""
        for i, t in enumerate(self.textures):
            if t is texture:
                return i
        self.textures.append(texture)
        return len(self.textures) - 1


def node_label(node):
    return f"node '{node.name}' ({node.bl_idname.replace('ShaderNode', '')})"


class GraphCompiler:
    """Compiles one material's tree. textures(image_node, user) -> Texture or None
    (engine/export/images.py)."""

    def __init__(self, material, report, textures=None):
        self.material = material
        self.report = report
        self.textures = textures
        self.builder = ProgramBuilder()
        self._memo = {}

    # --- warnings -------------------------------------------------------------------------
    def warn(self, node, what, instead):
        self.report.warn(f"material '{self.material.name}', {node_label(node)}: {what} is "
                         f"not evaluated by Lumina; it uses {instead}")

    # --- sockets ----------------------------------------------------------------------------
    def resolve(self, socket, scope):
        """The Source of an input socket, through reroutes, muted nodes and muted links,
        group inputs and node groups."""
        link = next((lk for lk in socket.links if lk.is_valid and not lk.is_muted), None) \
            if socket.is_linked else None
        if link is None:
            return Source("default", socket, scope)
        return self.resolve_output(link.from_node, link.from_socket, scope)

    def resolve_output(self, node, output, scope):
        kind = node.bl_idname
        if kind == "NodeReroute":
            return self.resolve(node.inputs[0], scope)
        if kind == "NodeGroupInput":
            if not scope:
                return Source("default", output, scope)
            group = scope[-1]
            inner = group.inputs.get(output.identifier) if hasattr(group.inputs, "get") else None
            inner = inner or next((s for s in group.inputs if s.identifier == output.identifier),
                                  None)
            return Source("default", output, scope) if inner is None else \
                self.resolve(inner, scope[:-1])
        if getattr(node, "mute", False):
            through = next((lk.from_socket for lk in node.internal_links
                            if lk.to_socket.identifier == output.identifier), None)
            return Source("default", output, scope) if through is None else \
                self.resolve(through, scope)
        if kind == "ShaderNodeGroup":
            return self.resolve_group(node, output, scope)
        return Source("link", output, scope)

    def resolve_group(self, node, output, scope):
        tree = node.node_tree
        outputs = [n for n in tree.nodes if n.bl_idname == "NodeGroupOutput"] if tree else []
        active = [n for n in outputs if getattr(n, "is_active_output", False)] or outputs
        if not active:
            self.warn(node, "a node group without a Group Output", "0")
            return Source("default", output, scope)
        inner = next((s for s in active[0].inputs if s.identifier == output.identifier), None)
        if inner is None:
            return Source("default", output, scope)
        return self.resolve(inner, scope + (node,))

    def input(self, node, identifier, scope, kind):
        """Register (or Closure for kind "shader") of a node's input socket, converted."""
        socket = next(s for s in node.inputs if s.identifier == identifier)
        return self.socket_value(socket, scope, kind)

    def socket_value(self, socket, scope, kind):
        source = self.resolve(socket, scope)
        if source.kind == "default":
            return self.default(source.socket, kind)
        out = source.socket
        value = self.node_output(out.node, out, source.scope)
        return self.convert(value, SOCKET_KIND.get(out.type, "float"), kind, out.node)

    def is_linked(self, node, identifier, scope):
        socket = next(s for s in node.inputs if s.identifier == identifier)
        return self.resolve(socket, scope).kind == "link"

    def default(self, socket, kind):
        if kind == "shader":
            return None
        value = getattr(socket, "default_value", 0.0)
        try:
            values = [float(v) for v in value]
        except TypeError:
            values = [float(value)]
        from_kind = "float" if len(values) == 1 else "vector"
        return self.convert(self.builder.const(values[:3]), from_kind, kind, None)

    def convert(self, register, from_kind, to_kind, node):
        """Blender's implicit conversions (svm/convert.h)."""
        if to_kind == "shader" or from_kind == "shader":
            if to_kind == from_kind:
                return register
            if node is not None:
                self.warn(node, "a link between a shader and a value socket", "nothing")
            return None if to_kind == "shader" else self.builder.const(0.0)
        if WIDTH[from_kind] == WIDTH[to_kind]:
            return register
        if to_kind == "float":
            params = ("luminance", LUMA) if from_kind == "color" else ("average",)
            return self.builder.emit("convert", (register,), params=params)[0]
        return self.builder.emit("convert", (register,), params=("broadcast",))[0]

    # --- nodes ------------------------------------------------------------------------------
    def node_output(self, node, output, scope):
        """Register or Closure of one output of a computing node (memoised per scope)."""
        key = (tuple(n.name for n in scope), node.name)
        if key not in self._memo:
            self._memo[key] = self.compile_node(node, scope)
        outputs = self._memo[key]
        if output.identifier in outputs:
            return outputs[output.identifier]
        return self.builder.const([0.0] * WIDTH.get(SOCKET_KIND.get(output.type), 1)) \
            if output.type != "SHADER" else None

    def compile_node(self, node, scope):
        kind = node.bl_idname
        handler = VALUE_NODES.get(kind) or SURFACE_NODES.get(kind) or CLOSURE_NODES.get(kind)
        if handler is None:
            return self.unsupported(node)
        return handler(self, node, scope)

    def unsupported(self, node):
        """A node Lumina does not evaluate: its outputs are 0 (shaders: none), said once."""
        shader = any(o.type == "SHADER" for o in node.outputs)
        self.warn(node, "this node", "no shader (black)" if shader else "0 for its outputs")
        return {}

    def compile_surface(self, output_node):
        """The Closure on the active Material Output's Surface input, or None (then the
        hand-read parameters stand: for a shader Lumina does not model, the viewport
        display colour, which the warning names)."""
        surface = output_node.inputs.get("Surface")
        source = self.resolve(surface, ()) if surface is not None else None
        if source is None or source.kind != "link":
            return None
        node = source.socket.node
        if node.bl_idname not in CLOSURE_NODES:
            self.warn(node, "this shader", "the material's viewport display colour")
            return None
        return self.socket_value(surface, (), "shader")

    def program(self, closure, rows):
        """The ShaderProgram of a Closure, restricted to `rows` (Materials.TABLE_ROWS)."""
        outputs = {name: r for name, r in closure.rows.items() if name in rows}
        if "alpha" in rows:
            outputs["alpha"] = closure.alpha
        return self.finish(outputs, closure.normal)

    def value_program(self, register):
        """A program of one value (a Bump's Height), its output named "value"."""
        return self.finish({"value": register}, None)

    def finish(self, outputs, normal):
        """The program of the instructions `outputs` and `normal` depend on (the others,
        e.g. unused outputs of a Texture Coordinate node, are dropped)."""
        b = self.builder
        needed = set(outputs.values()) | ({normal} if normal is not None else set())
        kept = []
        for ins in reversed(b.instructions):
            if needed.intersection(ins.out):
                kept.append(ins)
                needed.update(ins.args)
        kept.reverse()
        textures = sorted({ins.params[0] for ins in kept if ins.op == "image"})
        remap = {old: new for new, old in enumerate(textures)}
        kept = [Instruction(i.op, i.args, i.out, (remap[i.params[0]],) + i.params[1:])
                if i.op == "image" else i for i in kept]
        attributes = {i.params[0] for i in kept if i.op == "attribute"}
        # The program's own images measure their footprint on its own UV maps, not on a
        # map only a Bump's height reads (the height program has its own key).
        uv_gradient = footprint_gradient_key(attributes) if textures else None
        for i in kept:
            if i.op == "bump":
                attributes |= i.params[0].attributes
        return ShaderProgram(
            name=self.material.name, constants=list(b.constants), instructions=kept,
            outputs=outputs, normal=normal, attributes=frozenset(attributes),
            textures=tuple(b.textures[t] for t in textures), needs=frozenset(b.needs),
            uv_gradient=uv_gradient)


def is_varying(program):
    """Whether a program's rows or normal differ between hits (else it folds to constants)."""
    registers = list(program.outputs.values()) + [program.normal]
    return any(r is not None and program.constants[r] is None for r in registers)


# The shaders engine/export/materials.py reads from constant sockets by hand (its
# node_parameters); a material whose surface is one of these, with nothing linked into it,
# keeps those parameters exactly.
HAND_READ_SHADERS = {"ShaderNodeBsdfPrincipled", "ShaderNodeBsdfGlass", "ShaderNodeBsdfGlossy",
                     "ShaderNodeBsdfAnisotropic", "ShaderNodeBsdfDiffuse", "ShaderNodeEmission"}


def active_output(tree):
    outputs = [n for n in tree.nodes if n.bl_idname == "ShaderNodeOutputMaterial"
               and getattr(n, "target", "ALL") in ("ALL", "CYCLES")]
    active = [n for n in outputs if getattr(n, "is_active_output", False)] or outputs
    return active[0] if active else None


def hand_read(output):
    """Whether the output's surface is a hand-read shader with no link into it."""
    surface = output.inputs.get("Surface")
    if surface is None or not surface.is_linked:
        return True
    shader = surface.links[0].from_node
    return (shader.bl_idname in HAND_READ_SHADERS and not getattr(shader, "mute", False)
            and not any(s.is_linked for s in shader.inputs))


# Rows a closure may set that the tracer may not have (another branch adds them), and the
# value that changes nothing.
NEUTRAL_ROWS = {"alpha": 1.0, "transmission_tint": 1.0}


def warn_unmodelled_rows(compiler, closure, output):
    """One warning per row the graph sets to something other than its neutral value that
    Materials.TABLE_ROWS has no row for (alpha, a glass tint)."""
    values = dict(closure.rows, alpha=closure.alpha)
    for name, neutral in NEUTRAL_ROWS.items():
        register = values.get(name)
        if name in Materials.TABLE_ROWS or register is None:
            continue
        glass = values.get("transmission")
        if name == "transmission_tint" and (
                glass is None or compiler.builder.constant_is(glass, 0.0)):
            continue  # no glass to tint
        if not compiler.builder.constant_is(register, neutral):
            compiler.warn(output, f"the surface's {name.replace('_', ' ')}",
                          "an opaque surface" if name == "alpha" else "untinted glass")


def compile_material(material, report, textures):
    """(program, constant rows) of a material's node tree: the ShaderProgram when some row
    or the normal varies between hits (else None), and {row: value} of the rows that are
    constant. None when the hand-read parameters stand (engine/export/materials.py)."""
    tree = getattr(material, "node_tree", None)
    output = active_output(tree) if tree is not None else None
    if output is None or hand_read(output):
        return None
    compiler = GraphCompiler(material, report, textures)
    closure = compiler.compile_surface(output)
    if closure is None:
        return None
    program = compiler.program(closure, Materials.TABLE_ROWS)
    warn_unmodelled_rows(compiler, closure, output)
    constants = {name: tuple(float(x) for x in program.constants[r].ravel())
                 for name, r in program.outputs.items() if program.constants[r] is not None}
    # The constant rows go into the material's table row; the program sets only the others.
    program.outputs = {name: r for name, r in program.outputs.items() if name not in constants}
    return (program if is_varying(program) else None), constants


def linked_inputs(material):
    """What drives each linked input of the shaders on the Surface output (through Mix /
    Add Shader, reroutes, muted nodes and groups): [(shader node, input name, what)], for
    the material panel. Reads the graph only (no images, no compiling)."""
    from .report import ExportReport
    tree = getattr(material, "node_tree", None)
    output = active_output(tree) if tree is not None else None
    surface = output.inputs.get("Surface") if output is not None else None
    if surface is None:
        return []
    walker = GraphCompiler(material, ExportReport())
    found, pending, seen = [], [(surface, ())], set()
    while pending:
        socket, scope = pending.pop()
        source = walker.resolve(socket, scope)
        if source.kind != "link" or (id(source.socket.node), source.scope) in seen:
            continue
        shader, scope = source.socket.node, source.scope
        seen.add((id(shader), scope))
        for inp in shader.inputs:
            if inp.type == "SHADER":
                pending.append((inp, scope))
                continue
            driver = walker.resolve(inp, scope) if inp.is_linked else None
            if driver is not None and driver.kind == "link":
                found.append((shader.name, inp.name, describe(driver.socket.node)))
    return found


def describe(node):
    """'Image Texture "Wood" (wood.png)', or the node's name and type, with the images
    upstream of it."""
    if node.bl_idname == "ShaderNodeTexImage":
        image = node.image.name if node.image is not None else "no image"
        return f"Image Texture '{node.name}' ({image})"
    images = sorted(upstream_images(node, set()))
    kind = node.bl_idname.replace("ShaderNode", "")
    return f"{node.name} ({kind})" + (f" from {', '.join(images)}" if images else "")


def upstream_images(node, seen):
    """Names of the images of Image Texture nodes feeding `node` (inside groups too)."""
    if id(node) in seen:
        return set()
    seen.add(id(node))
    images = set()
    if node.bl_idname == "ShaderNodeTexImage" and node.image is not None:
        images.add(node.image.name)
    if node.bl_idname == "ShaderNodeGroup" and node.node_tree is not None:
        for inner in node.node_tree.nodes:
            images |= upstream_images(inner, seen)
    for socket in node.inputs:
        for link in socket.links:
            images |= upstream_images(link.from_node, seen)
    return images
