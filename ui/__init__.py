"""Lumina's user interface: property groups and panels."""

from . import material_panel, panels, properties


def register():
    properties.register()
    panels.register()
    material_panel.register()


def unregister():
    material_panel.unregister()
    panels.unregister()
    properties.unregister()
