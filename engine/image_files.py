"""Image files read without touching the user's bpy.data: a frame of an image sequence
that Blender has not loaded is read into a temporary BlendData (bpy.data.temp_data, a
Main of its own), so it is safe from the render thread too; nothing is added to the file."""

import numpy as np


def read_image_file(path, colour_space):
    """(pixels (H, W, C) float32 rows from the bottom, is_float) of an image file read as
    Blender reads it in `colour_space` (float files converted to scene linear, bytes as
    code / 255), or None when Blender cannot read it."""
    import bpy
    with bpy.data.temp_data() as temp:
        try:
            image = temp.images.load(path, check_existing=False)
        except RuntimeError:
            return None
        try:
            image.colorspace_settings.name = colour_space
        except TypeError:
            pass  # a colour space this config lacks: the file's own, as Blender keeps it
        width, height = (int(s) for s in image.size)
        channels = int(image.channels)
        if min(width, height, channels) < 1 or len(image.pixels) != width * height * channels:
            return None
        pixels = np.empty(width * height * channels, np.float32)
        image.pixels.foreach_get(pixels)
        return pixels.reshape(height, width, channels), bool(image.is_float)
