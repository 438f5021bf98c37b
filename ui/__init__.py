"""Lumina's user interface: property groups and panels."""

from . import object_panels, panels, properties


def register():
    properties.register()
    panels.register()
    object_panels.register()


def unregister():
    object_panels.unregister()
    panels.unregister()
    properties.unregister()
