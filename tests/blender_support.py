"""Driving real Blender (the bpy module) from tests: load and register the add-on under the
package name Blender gives an extension, build scenes, render, read images back."""

import importlib.util
import sys
from pathlib import Path

import numpy as np

REPO_ROOT = Path(__file__).resolve().parent.parent
PACKAGE = "lumina"


def load_addon():
    """Import the repository root as the package `lumina` (as Blender would) and return it."""
    if PACKAGE in sys.modules:
        return sys.modules[PACKAGE]
    spec = importlib.util.spec_from_file_location(
        PACKAGE, REPO_ROOT / "__init__.py", submodule_search_locations=[str(REPO_ROOT)])
    module = importlib.util.module_from_spec(spec)
    sys.modules[PACKAGE] = module
    spec.loader.exec_module(module)
    return module


def register_addon():
    """Register Lumina once per process (idempotent)."""
    import bpy

    addon = load_addon()
    if not hasattr(bpy.types.Scene, "lumina"):
        addon.register()
    return addon


def read_image(path):
    """An image file read back through Blender as float RGBA (H, W, 4), rows top to bottom."""
    import bpy

    image = bpy.data.images.load(str(path), check_existing=False)
    try:
        w, h = image.size
        pixels = np.empty(w * h * 4, np.float32)
        image.pixels.foreach_get(pixels)
    finally:
        bpy.data.images.remove(image)
    return pixels.reshape(h, w, 4)[::-1]
