"""The colour management an image is written with, and the settings under which 8-bit files
of the depth map hold its encoded levels exactly (docs/depth.md)."""

import os

from .tracer import depth as depth_map


def output_colour_settings(scene):
    """The colour management an 8-bit file of the render is written with: the output's own
    override (Output Properties > Color Management: Override), or the scene's."""
    image_settings = scene.render.image_settings
    if getattr(image_settings, "color_management", "FOLLOW_SCENE") == "OVERRIDE":
        return image_settings.view_settings, image_settings.display_settings
    return scene.view_settings, scene.display_settings


def output_colour_management(scene):
    """(transfer, problems): the display transfer the depth map's greys are written for
    (tracer/depth.py), and what keeps the saved 8-bit file from holding the exact levels,
    as (label, sentence) pairs."""
    view, display = output_colour_settings(scene)
    problems = depth_map.exact_output_problems(
        view.view_transform, display.display_device, look=view.look,
        exposure=view.exposure, gamma=view.gamma, use_curve_mapping=view.use_curve_mapping,
        dither=scene.render.dither_intensity)
    return depth_map.display_transfer(view.view_transform, display.display_device), problems


def set_exact_output(scene):
    """Colour management under which written values are the encoded ones: a view transform
    with an exact 8-bit transfer (Standard unless the current one has one), Look None,
    Exposure 0, Gamma 1, no curves, Dither 0 (the Set Up Exact 8-bit Levels operator)."""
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


def ocio_config_path():
    """The OpenColorIO config Blender reads its colour spaces from (colormanagement.cc
    colormanagement_init): the file $OCIO names, else datafiles/colormanagement/config.ocio
    of Blender's user, local or system resources, the first that exists; None if none."""
    import bpy
    candidates = [os.environ.get("OCIO", "")]
    for kind in ("USER", "LOCAL", "SYSTEM"):
        root = bpy.utils.resource_path(kind)
        if root:
            candidates.append(os.path.join(root, "datafiles", "colormanagement", "config.ocio"))
    return next((path for path in candidates if path and os.path.isfile(path)), None)
