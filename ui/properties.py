"""Lumina's settings: PropertyGroups registered on Scene (scene.lumina).

The field names are Lumina's public Python API; keep them stable.
"""

import bpy
from bpy.props import BoolProperty, IntProperty, PointerProperty


class LuminaSceneSettings(bpy.types.PropertyGroup):
    max_depth: IntProperty(
        name="Max Depth", default=8, min=0, soft_max=32, max=64,
        description="Bounces a ray may take (mirror and glass); deeper rays return the "
                    "background")
    shadows: BoolProperty(
        name="Shadows", default=True,
        description="Trace a shadow ray towards every light from every shaded point")
    threads: IntProperty(
        name="Threads", default=0, min=0, max=256,
        description="Threads that trace bands of the image; 0 uses all cores")
    seed: IntProperty(
        name="Seed", default=0, min=0,
        description="Seed of the sample pattern; the same seed gives the same image")


CLASSES = (LuminaSceneSettings,)


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.Scene.lumina = PointerProperty(type=LuminaSceneSettings)


def unregister():
    del bpy.types.Scene.lumina
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
