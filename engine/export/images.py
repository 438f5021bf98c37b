"""Blender images -> numpy texels, with the colour handling Cycles applies.

Cycles (blender/image.cpp BlenderImageLoader, kernel/svm/image.h): a float image is taken as
Blender holds it, already scene-linear (Blender converts float files when it loads them); an
8-bit image in the sRGB colour space is stored as bytes and converted to linear after
interpolation; other 8-bit images are read in their colour space (Non-Color and the linear
ones as they are). image.pixels gives the stored values (bytes / 255, floats as held), rows
from the bottom.
"""

import numpy as np

# Colour spaces whose values Lumina reads as scene-linear (Blender 4.x / 5.0 names).
LINEAR_SPACES = {"Linear Rec.709", "Linear", "Linear CIE-XYZ D65", "Non-Color", "Raw",
                 "Linear Rec.2020", "scene_linear"}
SRGB_SPACES = {"sRGB", "sRGB EOTF"}


def image_texels(image, report, user):
    """(texels (H, W, 3) float32 rows from the bottom, srgb_after_lookup) of a Blender image,
    or None (with a warning naming `user`) when it has no pixels."""
    width, height = (int(s) for s in image.size)
    if width < 1 or height < 1 or image.channels < 1:
        report.warn(f"{user}: image '{image.name}' has no pixels (a missing file?); Lumina "
                    "renders it magenta, as Cycles does; check the image's file path")
        return None
    if getattr(image, "source", "FILE") in ("SEQUENCE", "MOVIE"):
        report.warn(f"{user}: image '{image.name}' is a {image.source.lower()}; Lumina reads "
                    "the frame Blender has loaded")
    channels = int(image.channels)
    pixels = np.empty(width * height * channels, np.float32)
    image.pixels.foreach_get(pixels)
    pixels = pixels.reshape(height, width, channels)
    rgb = pixels[..., :3] if channels >= 3 else np.repeat(pixels[..., :1], 3, axis=2)
    space = image.colorspace_settings.name
    if image.is_float:
        return np.ascontiguousarray(rgb), False
    if space in SRGB_SPACES:
        return np.ascontiguousarray(rgb), True  # bytes: linearised after the lookup
    if space not in LINEAR_SPACES:
        report.warn(f"{user}: image '{image.name}' is in colour space '{space}', which "
                    "Lumina does not convert; it reads the values as linear")
    return np.ascontiguousarray(rgb), False


def missing_texels():
    """Cycles' colour for an image it cannot read (TEX_IMAGE_MISSING_R/G/B: magenta)."""
    return np.array([[[1.0, 0.0, 1.0]]], np.float32)
