"""Driving real Blender (the bpy module) from tests: load and register the add-on under the
package name Blender gives an extension, build scenes, render, read images back."""

import importlib.util
import sys
from pathlib import Path

import numpy as np

REPO_ROOT = Path(__file__).resolve().parents[2]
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
    """Register Lumina once per process (idempotent), its render statistics recorded."""
    import bpy

    addon = load_addon()
    if not hasattr(bpy.types.Scene, "lumina"):
        addon.register()
    record_render_stats(addon.engine)
    return addon


# The statistics of the latest render in this process (record_render_stats keeps them).
LATEST_RENDER_STATS = {}


def record_render_stats(engine_package):
    """Keep the statistics that each final render and preview of this add-on returns
    (engine/final_render.py's render_stats) in LATEST_RENDER_STATS; idempotent. The
    RenderEngine that Blender creates for a render is gone when bpy.ops.render.render
    returns, so tests and scripts read the numbers here."""
    for module, name in ((engine_package.final_render, "render_final"),
                         (engine_package.preview, "render_preview")):
        function = getattr(module, name)
        if getattr(function, "records_stats", False):
            continue

        def recording(*args, _function=function, **kwargs):
            stats = _function(*args, **kwargs)
            LATEST_RENDER_STATS.clear()
            LATEST_RENDER_STATS.update(stats or {})
            return stats

        recording.records_stats = True
        setattr(module, name, recording)


def latest_render_stats():
    """The statistics of the latest render in this process (empty before the first)."""
    return LATEST_RENDER_STATS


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


class RecordingLayout:
    """A stand-in for a panel's UILayout (panels cannot be drawn in a background Blender):
    records ("prop", name, active, data), ("label", text, active, None) and ("operator",
    idname, active, None) in `log`, active as Blender greys items (an inactive parent greys
    its children)."""

    def __init__(self, log, parent=None):
        self.log, self.parent, self.active = log, parent, True
        self.use_property_split = self.use_property_decorate = None

    def is_active(self):
        return self.active and (self.parent is None or self.parent.is_active())

    def prop(self, data, name, **kwargs):
        self.log.append(("prop", name, self.is_active(), data))

    def column(self, **kwargs):
        return RecordingLayout(self.log, self)

    row = box = split = column

    def separator(self, **kwargs):
        pass

    def label(self, text="", **kwargs):
        self.log.append(("label", text, self.is_active(), None))

    def operator(self, idname, **kwargs):
        self.log.append(("operator", idname, self.is_active(), None))


def draw_panel(panel, **context):
    """(layout, log) of a panel class's draw() in `context` (keyword attributes)."""
    from types import SimpleNamespace

    log = []
    layout = RecordingLayout(log)
    panel.draw(SimpleNamespace(layout=layout), SimpleNamespace(**context))
    return layout, log


def drawn_properties(panel, **context):
    """The property names a panel class's draw() shows in `context`."""
    return [entry[1] for entry in draw_panel(panel, **context)[1] if entry[0] == "prop"]


def custom_normals_are_floats():
    """Whether this Blender keeps custom normals as float corner vectors (a "custom_normal"
    FLOAT_VECTOR attribute: Blender 5.0), rather than encoded in 16 bits per corner fan
    (Blender 4.2), which moves a normal by up to about 1e-5."""
    import bpy

    mesh = bpy.data.meshes.new("custom normals probe")
    try:
        mesh.attributes.new("custom_normal", "FLOAT_VECTOR", "CORNER")
        return bool(mesh.has_custom_normals)
    finally:
        bpy.data.meshes.remove(mesh)


def blender_has(rna_type, name):
    """Whether this Blender's `rna_type` (a bpy.types class) has the property `name`. A test
    of a setting newer than Blender 4.2 (light Normalize, light temperature, ...) branches
    on it and, where it is missing, says so on the output (BLENDER 4.2 | ...) and checks
    what that Blender does instead: nothing is skipped (docs/compatibility.md)."""
    present = name in rna_type.bl_rna.properties
    if not present:
        import bpy

        print(f"\nBLENDER {bpy.app.version_string} | {rna_type.__name__}.{name} does not "
              "exist here: the test checks this Blender's behaviour without it")
    return present
