"""The bpy.types.RenderEngine: a thin dispatch to the final render (final_render.py), material
previews (preview.py) and the Rendered viewport (viewport.py).

F12 and background renders come to render(); preview thumbnails too, with is_preview set;
view_update / view_draw serve a viewport in Rendered shading (docs/viewport.md).
"""

import traceback

import bpy

from . import final_render, preview
from .viewport import ViewportState

# Each engine's ViewportState by id(engine), for __del__ (see there).
VIEWPORTS = {}


def free_viewports():
    """Stop every viewport's tracing thread (unregister: engines Blender has not deleted
    yet keep theirs otherwise)."""
    while VIEWPORTS:
        VIEWPORTS.popitem()[1].free()


class LuminaRenderEngine(bpy.types.RenderEngine):
    bl_idname = "LUMINA"
    bl_label = "Lumina"
    # Material, world and light preview thumbnails render with Lumina (engine/preview.py).
    bl_use_preview = True
    # Users keep Blender's own shader nodes; Lumina reads them (docs/materials.md).
    bl_use_shading_nodes_custom = False
    bl_use_postprocess = True

    @property
    def viewport(self):
        """The ViewportState while the engine serves a Rendered viewport, else None."""
        return VIEWPORTS.get(id(self))

    def __del__(self):
        # Blender deletes the engine when the viewport leaves Rendered shading: stop its
        # tracing thread (a daemon, so an unfinished work item never blocks exiting). The
        # state is found by the engine's id, not its attributes: when Blender has already
        # removed the engine's StructRNA (a new file, the add-on disabled) any attribute
        # access here raises ReferenceError.
        viewport = VIEWPORTS.pop(id(self), None)
        if viewport is not None:
            viewport.free()
        try:
            parent = getattr(super(), "__del__", None)
        except ReferenceError:
            parent = None
        if parent is not None:
            parent()

    def update_render_passes(self, scene=None, renderlayer=None):
        """The passes Lumina fills, for the compositor's Render Layers node and the
        multilayer EXR: Combined; Depth (one float, channel Z) with the Z pass; Normal
        (world-space XYZ, as Cycles writes it) with the Normal pass; Lumina Samples."""
        self.register_pass(scene, renderlayer, "Combined", 4, "RGBA", "COLOR")
        if renderlayer.use_pass_z:
            self.register_pass(scene, renderlayer, "Depth", 1, "Z", "VALUE")
        if renderlayer.use_pass_normal:
            self.register_pass(scene, renderlayer, "Normal", 3, "XYZ", "VECTOR")
        settings = getattr(renderlayer, "lumina", None)
        if settings is not None and settings.use_pass_samples:
            self.register_pass(scene, renderlayer, final_render.SAMPLES_PASS, 1, "X", "VALUE")

    def render(self, depsgraph):
        try:
            if self.is_preview:
                preview.render_preview(self, depsgraph)
            else:
                final_render.render_final(self, depsgraph)
        except Exception as error:  # a bug must end in a message, never a lost session
            traceback.print_exc()
            self.report({"ERROR"}, f"Lumina: the render failed with an internal error "
                                   f"({type(error).__name__}: {error}); please report it "
                                   "with the console output")

    # --- the viewport (Rendered shading) -----------------------------------------------

    def view_update(self, context, depsgraph):
        """The scene changed (or the viewport just switched to Rendered): export what the
        depsgraph's updates changed and restart the progressive render."""
        try:
            if self.viewport is None:
                VIEWPORTS[id(self)] = ViewportState(depsgraph.scene)
            self.viewport.update(self, context, depsgraph)
        except Exception as error:  # a bug must end in a message, never a broken viewport
            traceback.print_exc()
            self.report({"ERROR"}, f"Lumina: the viewport render failed ({type(error).__name__}: "
                                   f"{error}); please report it with the console output")

    def view_draw(self, context, depsgraph):
        """Draw the latest image (never waits for tracing); redraw again while passes are
        pending."""
        if self.viewport is None:
            return
        try:
            busy = self.viewport.draw(self, context, depsgraph)
        except Exception as error:
            traceback.print_exc()
            self.report({"ERROR"}, f"Lumina: drawing the viewport failed "
                                   f"({type(error).__name__}: {error})")
            return
        if busy:
            # Blender draws again soon: the thread's next band or pass shows then. Only the
            # drawing thread tags redraws (the engine may be freed under a tracing thread).
            self.tag_redraw()
