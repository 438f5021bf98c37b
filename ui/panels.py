"""Lumina's panels, laid out as Cycles lays out its own (use_property_split, one panel per
concern), and the registration of Blender's built-in panels that apply to Lumina."""

import bpy

from ..engine import depth as depth_map
from ..engine.render_engine import output_colour_management, output_colour_settings

from .base import ENGINE, LuminaPanel, split_layout

# Blender's built-in panels that draw only what every engine has (output, dimensions, colour
# management, world, camera, passes...) carry COMPAT_ENGINES; these ones draw EEVEE- or
# Workbench-specific settings and stay hidden under Lumina.
EXCLUDED_PANELS = {
    "DATA_PT_light",  # draws only the light type for non-EEVEE engines: Lumina has its own
    "DATA_PT_EEVEE_light", "DATA_PT_EEVEE_light_distance", "DATA_PT_EEVEE_shadow",
    "RENDER_PT_eevee_next_sampling", "RENDER_PT_simplify", "VIEWLAYER_PT_eevee_next_layer_passes",
}
SOURCE_ENGINES = ("BLENDER_RENDER", "BLENDER_EEVEE", "BLENDER_EEVEE_NEXT")


class LuminaRenderPanel(LuminaPanel):
    bl_context = "render"


class LUMINA_PT_sampling(LuminaRenderPanel, bpy.types.Panel):
    bl_label = "Sampling"

    def draw(self, context):
        layout = split_layout(self.layout)
        settings = context.scene.lumina
        layout.prop(settings, "antialiasing")
        col = layout.column()
        col.active = settings.antialiasing != "NONE"
        col.prop(settings, "samples")
        sub = col.column()
        sub.active = settings.antialiasing == "ADAPTIVE"
        sub.prop(settings, "adaptive_threshold")
        layout.prop(settings, "seed")


class LUMINA_PT_sampling_lights(LuminaRenderPanel, bpy.types.Panel):
    """Sampling > Lights, as Cycles' own sub-panel: soft shadows' shadow rays."""

    bl_label = "Lights"
    bl_parent_id = "LUMINA_PT_sampling"

    def draw(self, context):
        layout = split_layout(self.layout)
        layout.prop(context.scene.lumina, "light_samples")


class LUMINA_PT_light_paths(LuminaRenderPanel, bpy.types.Panel):
    bl_label = "Light Paths"

    def draw(self, context):
        layout = split_layout(self.layout)
        settings = context.scene.lumina
        layout.prop(settings, "max_depth")
        layout.prop(settings, "min_throughput")
        layout.prop(settings, "shadows")
        layout.prop(settings, "fresnel")


class LUMINA_PT_performance(LuminaRenderPanel, bpy.types.Panel):
    bl_label = "Performance"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        layout = split_layout(self.layout)
        layout.prop(context.scene.lumina, "threads")


class LUMINA_PT_passes(LuminaPanel, bpy.types.Panel):
    """Lumina's own passes, under View Layer Properties > Passes."""

    bl_label = "Lumina"
    bl_context = "view_layer"
    bl_parent_id = "VIEWLAYER_PT_layer_passes"

    def draw(self, context):
        layout = split_layout(self.layout)
        layout.prop(context.view_layer.lumina, "use_pass_samples")


class LUMINA_PT_depth(LuminaRenderPanel, bpy.types.Panel):
    """The depth map: what the Combined pass holds, the encoding and the range; and, for the
    depth map, whether an 8-bit file of it will hold the exact levels (docs/depth.md)."""

    bl_label = "Depth"

    def draw(self, context):
        layout = split_layout(self.layout)
        scene = context.scene
        settings = scene.lumina
        layout.prop(settings, "output")
        col = layout.column()
        col.active = settings.output == "DEPTH"
        col.prop(settings, "depth_encoding")
        col.prop(settings, "depth_auto")
        sub = col.column(align=True)
        sub.active = settings.output == "DEPTH" and not settings.depth_auto
        sub.prop(settings, "depth_near")
        sub.prop(settings, "depth_far")
        col.prop(settings, "depth_invert")
        if settings.output != "DEPTH":
            return
        _, problems = output_colour_management(scene)
        if problems:
            box = layout.box()
            box.label(text="8-bit files will not hold the exact levels:", icon="ERROR")
            for label, _ in problems:
                box.label(text=label)
            box.operator(LUMINA_OT_depth_exact_output.bl_idname, icon="COLOR")


class LUMINA_OT_depth_exact_output(bpy.types.Operator):
    """Set the colour management and dither so that 8-bit files of the depth map hold
    exactly the encoded levels: View Transform Standard, Look None, Exposure 0, Gamma 1, no
    curves, Dither 0"""

    bl_idname = "lumina.depth_exact_output"
    bl_label = "Set Up Exact 8-bit Levels"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        scene = context.scene
        view, display = output_colour_settings(scene)
        if depth_map.display_transfer("Standard", display.display_device) is None:
            display.display_device = "sRGB"  # HDR displays have no exact 8-bit greys
        if depth_map.display_transfer(view.view_transform, display.display_device) is None:
            view.view_transform = "Standard"
        view.look = "None"
        view.exposure = 0.0
        view.gamma = 1.0
        view.use_curve_mapping = False
        scene.render.dither_intensity = 0.0
        self.report({"INFO"}, "Lumina: View Transform Standard, Look None, Exposure 0, "
                              "Gamma 1, no curves, Dither 0")
        return {"FINISHED"}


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


CLASSES = (LUMINA_PT_sampling, LUMINA_PT_sampling_lights, LUMINA_PT_light_paths,
           LUMINA_PT_depth, LUMINA_PT_performance, LUMINA_PT_light,
           LUMINA_OT_depth_exact_output, LUMINA_PT_passes, LUMINA_PT_ray_visibility)


def compatible_panels():
    """Built-in panels that other engines share and that apply to Lumina too."""
    panels = []
    for panel in bpy.types.Panel.__subclasses__():
        engines = getattr(panel, "COMPAT_ENGINES", None)
        if engines is None or panel.__name__ in EXCLUDED_PANELS or panel in CLASSES:
            continue
        if any(engine in engines for engine in SOURCE_ENGINES):
            panels.append(panel)
    return panels


# The built-in panels register() added "LUMINA" to, so unregister() takes it from those
# alone (Lumina's own panels in other modules keep theirs).
_ADDED_TO = []


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    for panel in compatible_panels():
        if ENGINE not in panel.COMPAT_ENGINES:
            panel.COMPAT_ENGINES.add(ENGINE)
            _ADDED_TO.append(panel)


def unregister():
    while _ADDED_TO:
        _ADDED_TO.pop().COMPAT_ENGINES.discard(ENGINE)
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
