"""Lumina's user interface: property groups, panels by the editor tab they appear in, the
operators, and the built-in panels Lumina shares with other engines."""

import bpy

from . import (
    builtin_panels,
    light_panels,
    material_panels,
    object_panels,
    operators,
    properties,
    render_panels,
    world_panels,
)

# Registration order: a parent panel before its children, render panels in the order they
# are shown.
CLASS_MODULES = (operators, render_panels, light_panels, object_panels, material_panels,
                 world_panels)


def register():
    properties.register()
    for module in CLASS_MODULES:
        for cls in module.CLASSES:
            bpy.utils.register_class(cls)
    builtin_panels.register()


def unregister():
    builtin_panels.unregister()
    for module in reversed(CLASS_MODULES):
        for cls in reversed(module.CLASSES):
            bpy.utils.unregister_class(cls)
    properties.unregister()
