"""Lumina's panels in Object Properties: mesh or analytic sphere, and the Ray Visibility
Cycles draws (Blender's own Visibility panel draws it for EEVEE only)."""

import bpy

from .base import LuminaPanel, split_layout


class LUMINA_PT_object(LuminaPanel, bpy.types.Panel):
    """Mesh or analytic sphere (object.lumina.primitive)."""

    bl_label = "Lumina"
    bl_context = "object"
    context_attribute = "object"

    @classmethod
    def poll(cls, context):
        return super().poll(context) and context.object.type == "MESH"

    def draw(self, context):
        split_layout(self.layout).prop(context.object.lumina, "primitive")


class LUMINA_PT_ray_visibility(LuminaPanel, bpy.types.Panel):
    """Object Properties > Visibility > Ray Visibility: the rays that see the object, as
    Cycles draws it (Blender's own Visibility panel draws these for EEVEE only)."""

    bl_label = "Ray Visibility"
    bl_context = "object"
    bl_parent_id = "OBJECT_PT_visibility"
    context_attribute = "object"
    OBJECT_TYPES = {"MESH", "CURVE", "SURFACE", "FONT", "META", "EMPTY"}

    @classmethod
    def poll(cls, context):
        return super().poll(context) and context.object.type in cls.OBJECT_TYPES

    def draw(self, context):
        column = split_layout(self.layout).column()
        column.prop(context.object, "visible_camera", text="Camera", toggle=False)
        column.prop(context.object, "visible_shadow", text="Shadow", toggle=False)


CLASSES = (LUMINA_PT_object, LUMINA_PT_ray_visibility)
