"""The Rendered viewport (view_update / view_draw): what a viewport keeps between updates,
the export cache (export/viewport_cache.py), the progressive render of the current view
(tracer/progressive.py) and the texture on show (display.py); docs/viewport.md."""

from .display import ViewportDisplay
from .export import ExportCache, ExportReport, export_view_camera
from .tracer import depth as depth_map
from .tracer.progressive import ProgressiveRenderer, ViewportSession


class ViewportState:
    """What a Rendered viewport keeps: the export cache, the progressive render of the
    current view (tracer/progressive.py) and the texture on show (display.py)."""

    def __init__(self, scene):
        transfer = depth_map.display_transfer(scene.view_settings.view_transform,
                                              scene.display_settings.display_device)
        self.cache = ExportCache()
        self.session = ViewportSession(ProgressiveRenderer(depth_transfer=transfer))
        self.display = ViewportDisplay()
        self.reported = set()

    def update(self, engine, context, depsgraph):
        camera = self.camera(engine, context, depsgraph)
        if camera is None:
            return
        report = ExportReport()
        updates = depsgraph.updates if self.cache.data is not None else None
        data = self.cache.sync(depsgraph, camera, updates, report)
        for warning in report.warnings:
            self.report_once(engine, "WARNING", warning)
        self.session.show(data, camera)

    def draw(self, engine, context, depsgraph):
        """Draw; True while the renderer has passes to come."""
        region = context.region
        camera = self.camera(engine, context, depsgraph)
        if camera is not None:
            # Edits of scene.lumina send no depsgraph update: compare the settings here.
            data = self.cache.update_settings(depsgraph.scene)
            self.session.show(data, camera)
        renderer = self.session.renderer
        if renderer.error is not None:
            message, details = renderer.error
            if message not in self.reported:
                print(details)
            self.report_once(engine, "ERROR", f"the viewport render failed: {message}")
        self.display.update(renderer.snapshot(self.display.generation))
        engine.bind_display_space_shader(depsgraph.scene)
        try:
            self.display.draw(region.width, region.height)
        finally:
            engine.unbind_display_space_shader()
        busy = renderer.busy
        engine.update_stats("", "Lumina | " + ("Rendering" if busy else "Done"))
        return busy

    def camera(self, engine, context, depsgraph):
        """The view's Camera, or None (with a message) for a region Lumina cannot draw."""
        region = context.region
        if region.width < 1 or region.height < 1:
            return None
        try:
            return export_view_camera(depsgraph, context.space_data, context.region_data,
                                      region.width, region.height)
        except ValueError as error:
            self.report_once(engine, "WARNING", str(error))
            return None

    def report_once(self, engine, level, message):
        if message not in self.reported:
            self.reported.add(message)
            engine.report({level}, f"Lumina: {message}")

    def free(self):
        self.session.close(timeout=0.2)
        self.display.free()
