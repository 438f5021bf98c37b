"""Lumina's panel in Light Properties."""

import bpy

from .base import LuminaPanel, split_layout


class LUMINA_PT_light(LuminaPanel, bpy.types.Panel):
    """Light settings Lumina uses, laid out as Cycles' light panel (Blender's DATA_PT_light
    draws only the type for us; the spot's cone is Blender's Spot Shape panel): colour and
    power, the light's size (radius, angle, area shape and size), shadows."""

    bl_label = "Light"
    bl_context = "data"
    context_attribute = "light"

    def draw(self, context):
        light = context.light
        self.layout.row().prop(light, "type", expand=True)
        layout = split_layout(self.layout)
        col = layout.column()
        if hasattr(light, "use_temperature"):  # Blender 4.5+
            row = col.column(align=True, heading="Temperature").row(align=True)
            row.prop(light, "use_temperature", text="")
            sub = row.row()
            sub.active = light.use_temperature
            sub.prop(light, "temperature", text="")
            col.prop(light, "color", text="Tint" if light.use_temperature else "Color")
        else:
            col.prop(light, "color")
        col = layout.column()
        col.prop(light, "energy", text="Strength" if light.type == "SUN" else "Power")
        for name in ("exposure", "normalize"):  # Blender 4.2+
            if hasattr(light, name):
                col.prop(light, name)
        col = layout.column()
        if light.type in {"POINT", "SPOT"}:
            col.prop(light, "shadow_soft_size", text="Radius")
            if hasattr(light, "use_soft_falloff"):  # Blender 4.1+
                col.prop(light, "use_soft_falloff")
        elif light.type == "SUN":
            col.prop(light, "angle")
        elif light.type == "AREA":
            col.prop(light, "shape")
            sub = col.column(align=True)
            if light.shape in {"SQUARE", "DISK"}:
                sub.prop(light, "size")
            else:
                sub.prop(light, "size", text="Size X")
                sub.prop(light, "size_y", text="Y")
        layout.prop(light, "use_shadow", text="Cast Shadow")


CLASSES = (LUMINA_PT_light,)
