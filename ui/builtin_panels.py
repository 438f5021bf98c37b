"""Blender's built-in panels that apply to Lumina: those other engines share (output,
dimensions, colour management, world, camera, passes...) get "LUMINA" in their
COMPAT_ENGINES while Lumina is registered."""

import bpy

from .base import ENGINE

# Blender's built-in panels that draw only what every engine has (output, dimensions, colour
# management, world, camera, passes...) carry COMPAT_ENGINES; these ones draw EEVEE- or
# Workbench-specific settings and stay hidden under Lumina.
EXCLUDED_PANELS = {
    "DATA_PT_light",  # draws only the light type for non-EEVEE engines: Lumina has its own
    "DATA_PT_EEVEE_light", "DATA_PT_EEVEE_light_distance", "DATA_PT_EEVEE_shadow",
    "RENDER_PT_eevee_next_sampling", "RENDER_PT_simplify", "VIEWLAYER_PT_eevee_next_layer_passes",
    # EEVEE's motion blur (its steps, depth scale) and shutter curve: Lumina draws its own
    # Motion Blur panel, and its shutter is a box.
    "RENDER_PT_eevee_motion_blur", "RENDER_PT_eevee_motion_blur_curve",
}
SOURCE_ENGINES = ("BLENDER_RENDER", "BLENDER_EEVEE", "BLENDER_EEVEE_NEXT")


def compatible_panels():
    """Built-in panels that other engines share and that apply to Lumina too."""
    panels = []
    for panel in bpy.types.Panel.__subclasses__():
        engines = getattr(panel, "COMPAT_ENGINES", None)
        # Lumina's own panels carry {"LUMINA"} alone, so none of them is picked here.
        if engines is None or panel.__name__ in EXCLUDED_PANELS:
            continue
        if any(engine in engines for engine in SOURCE_ENGINES):
            panels.append(panel)
    return panels


# The built-in panels register() added "LUMINA" to, so unregister() takes it from those
# alone (Lumina's own panels in other modules keep theirs).
_ADDED_TO = []


def register():
    for panel in compatible_panels():
        if ENGINE not in panel.COMPAT_ENGINES:
            panel.COMPAT_ENGINES.add(ENGINE)
            _ADDED_TO.append(panel)


def unregister():
    while _ADDED_TO:
        _ADDED_TO.pop().COMPAT_ENGINES.discard(ENGINE)
