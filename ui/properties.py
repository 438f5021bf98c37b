"""Lumina's settings: PropertyGroups registered on Scene (scene.lumina).

The field names are Lumina's public Python API; keep them stable.
"""

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, PointerProperty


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
    fresnel: EnumProperty(
        name="Fresnel", default="SCHLICK",
        items=[("SCHLICK", "Schlick", "Schlick's approximation R0 + (1 - R0)(1 - cos)^5"),
               ("EXACT", "Exact", "The dielectric Fresnel equations for unpolarised light")],
        description="How glass splits light between reflection and refraction")
    min_throughput: FloatProperty(
        name="Min Throughput", default=1.0 / 512.0, min=0.0, max=1.0, precision=5,
        description="Reflected and refracted rays whose weight is below this stop: they "
                    "can no longer change an 8-bit pixel")
    output: EnumProperty(
        name="Output", default="COLOR",
        items=[("COLOR", "Color", "The shaded image"),
               ("DEPTH", "Depth Map", "An 8-bit encoded depth map in the Combined pass; only "
                                      "camera rays are traced")],
        description="What the Combined pass holds")
    depth_encoding: EnumProperty(
        name="Encoding", default="LINEAR",
        items=[("LINEAR", "Linear", "Depth normalised between near and far"),
               ("INVERSE", "Inverse", "1 / depth normalised between 1 / near and 1 / far: "
                                      "more levels close to the camera")],
        description="How a depth maps to the 256 levels of the depth map")
    depth_auto: BoolProperty(
        name="Automatic Range", default=True,
        description="Near and far from the nearest and farthest visible geometry")
    depth_near: FloatProperty(
        name="Near", default=0.1, min=1e-6, unit="LENGTH",
        description="Depth that maps to white (or black when inverted)")
    depth_far: FloatProperty(
        name="Far", default=100.0, min=1e-6, unit="LENGTH",
        description="Depth that maps to black (or white when inverted)")
    depth_invert: BoolProperty(
        name="Invert", default=False, description="Near is black and far is white")


CLASSES = (LuminaSceneSettings,)


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.Scene.lumina = PointerProperty(type=LuminaSceneSettings)


def unregister():
    del bpy.types.Scene.lumina
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
