"""Lumina's panel in World Properties: what Lumina reads of the world, and the sun it can
take from an environment image."""

import bpy

from .base import LuminaPanel, split_layout


class LUMINA_PT_world(LuminaPanel, bpy.types.Panel):
    """The world's light as Lumina uses it: a uniform colour or an environment image (its
    SH9 irradiance lights ambient terms), and optionally the image's sun as a light."""

    bl_label = "Lumina"
    bl_context = "world"
    context_attribute = "world"

    def draw(self, context):
        layout = split_layout(self.layout)
        layout.prop(context.scene.lumina, "environment_sun")
        texture = environment_texture(context.world)
        column = layout.column()
        column.active = False
        if texture is None:
            column.label(text="Uniform world colour")
        else:
            image = texture.image.name if texture.image is not None else "no image"
            column.label(text=f"Environment: {image} ({texture.projection.title()})")


def environment_texture(world):
    """The first Environment Texture node of the world's graph, or None."""
    tree = getattr(world, "node_tree", None)
    if tree is None:
        return None
    return next((n for n in tree.nodes if n.bl_idname == "ShaderNodeTexEnvironment"), None)


CLASSES = (LUMINA_PT_world,)
