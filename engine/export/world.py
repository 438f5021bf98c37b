"""The World -> the uniform world colour (the Background node's colour x strength)."""

import numpy as np

from .materials import uses_nodes


def export_world(world, report):
    """The uniform world colour: the Background node's colour x strength, or world.color."""
    if world is None:
        return np.zeros(3, np.float32)
    tree = getattr(world, "node_tree", None)
    if tree is not None and uses_nodes(world):
        outputs = [n for n in tree.nodes if n.bl_idname == "ShaderNodeOutputWorld"]
        active = [n for n in outputs if getattr(n, "is_active_output", False)] or outputs
        surface = active[0].inputs.get("Surface") if active else None
        if surface is not None and surface.is_linked:
            node = surface.links[0].from_node
            if node.bl_idname == "ShaderNodeBackground":
                colour = node.inputs["Color"]
                if colour.is_linked:
                    report.warn(f"the world colour comes from node "
                                f"'{colour.links[0].from_node.name}', which Lumina does not "
                                "evaluate: it renders the Background node's own Color; "
                                "unlink that input to see and set it")
                strength = float(node.inputs["Strength"].default_value)
                return np.array(colour.default_value[:3], np.float32) * strength
            report.warn(f"world shader '{node.name}' is not a Background node, so Lumina "
                        "renders the world's viewport colour; connect a Background node to "
                        "the World Output, or set World Properties > Viewport Display > "
                        "Color")
        elif surface is not None:
            return np.zeros(3, np.float32)
    return np.array(world.color[:3], np.float32)
