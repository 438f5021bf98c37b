"""Lumina's panels in Material Properties (the parameters Lumina renders with) and Object
Properties (mesh or analytic sphere)."""

import bpy

from ..engine.materials import material_parameters
from .base import LuminaPanel, split_layout

class LUMINA_PT_material(LuminaPanel, bpy.types.Panel):
    """Shows what Lumina uses: derived from the nodes (greyed out) or Lumina's own fields."""

    bl_label = "Lumina"
    bl_context = "material"
    context_attribute = "material"

    def draw(self, context):
        material = context.material
        settings = material.lumina
        layout = split_layout(self.layout)
        layout.prop(settings, "source")
        if settings.source == "CUSTOM":
            draw_custom(layout, settings)
        else:
            draw_derived(layout, material)


def draw_custom(layout, settings):
    diffuse = layout.column()
    diffuse.active = not settings.transmission  # glass has no diffuse term
    diffuse.prop(settings, "diffuse_color")
    for name in ("specular_color", "shininess", "ambient", "mirror_color"):
        layout.prop(settings, name)
    layout.prop(settings, "transmission")
    glass = layout.column()
    glass.active = settings.transmission
    for name in ("ior", "absorption_color", "absorption_distance"):
        glass.prop(settings, name)


def draw_derived(layout, material):
    """The values Lumina derives from the nodes, read-only (greyed), so a user sees them."""
    try:
        params = material_parameters(material)
    except ValueError as error:
        layout.label(text=str(error), icon="ERROR")
        return
    column = layout.column(align=True)
    column.enabled = False
    rows = [("Diffuse", params["diffuse"]), ("Specular", params["specular"]),
            ("Shininess", params["shininess"]), ("Ambient", params["ambient"]),
            ("Mirror", params["mirror"]), ("Glass", "yes" if params["transmission"] else "no")]
    if params["transmission"]:
        rows += [("IOR", params["ior"]), ("Absorption", params["absorption_color"]),
                 ("Absorption Distance", params["absorption_distance"])]
    for label, value in rows:
        split = column.split(factor=0.4)
        split.alignment = "RIGHT"
        split.label(text=label)
        split.label(text=format_value(value))


def format_value(value):
    if isinstance(value, (tuple, list)):
        return "  ".join(f"{v:.3f}" for v in value)
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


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


CLASSES = (LUMINA_PT_material, LUMINA_PT_object)


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)


def unregister():
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
