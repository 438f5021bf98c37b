"""The bpy.types.RenderEngine: export, trace band by band, write the RenderResult.

F12 and background renders come here. Bands finish in order of completion and are written
with begin_result / end_result, so the image fills in; test_break is polled between bands,
so Esc stops within the time of the bands in flight and keeps what is finished.
"""

import bpy

from .export import ExportReport, export_scene
from .tiles import TileRenderer


class LuminaRenderEngine(bpy.types.RenderEngine):
    bl_idname = "LUMINA"
    bl_label = "Lumina"
    bl_use_preview = False
    # Users keep Blender's own shader nodes; Lumina reads them (docs/materials.md).
    bl_use_shading_nodes_custom = False
    bl_use_postprocess = True

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.last_stats = None

    def __del__(self):
        parent = getattr(super(), "__del__", None)
        if parent is not None:
            parent()

    def render(self, depsgraph):
        report = ExportReport()
        self.update_stats("", "Lumina | Exporting scene")
        try:
            data = export_scene(depsgraph, report)
        except (ValueError, RuntimeError) as error:
            self.report({"ERROR"}, f"Lumina: {error}")
            return
        for warning in report.warnings:
            self.report({"WARNING"}, f"Lumina: {warning}")
        self.update_stats("", "Lumina | Building BVH")
        try:
            renderer = TileRenderer(data)
        except RuntimeError as error:
            self.report({"ERROR"}, f"Lumina: {error}")
            return
        self._trace(depsgraph, renderer, report)

    def _trace(self, depsgraph, renderer, report):
        film = renderer.film
        layer = depsgraph.view_layer.name
        ox, oy = film.region[:2]

        def write_tile(tile):
            w, h = tile.size
            result = self.begin_result(tile.x0 - ox, tile.y0 - oy, w, h, layer=layer)
            result.layers[0].passes["Combined"].rect = film.rgba(film.band(tile.y0, tile.y1))
            self.end_result(result)
            self.update_progress(renderer.progress)
            rays = renderer.accel.stats.total
            self.update_stats("", f"Lumina | Band {renderer.finished_tiles}/"
                                  f"{len(renderer.tiles)} | {rays / 1e6:.2f} M rays")

        renderer.run(on_tile=write_tile, should_stop=self.test_break)
        seconds = report.seconds + renderer.build_seconds + renderer.render_seconds
        rays = renderer.accel.stats.total
        self.last_stats = {"export_seconds": report.seconds,
                           "build_seconds": renderer.build_seconds,
                           "render_seconds": renderer.render_seconds,
                           "rays": dict(renderer.accel.stats.rays),
                           "cancelled": renderer.cancelled}
        state = "Cancelled" if renderer.cancelled else "Done"
        self.update_stats("", f"Lumina | {state} | {rays / 1e6:.2f} M rays in {seconds:.2f} s"
                              f" | stages: camera, shading"
                              f"{', shadows' if data_has_shadows(renderer) else ''}")
        LAST_RENDER_STATS.clear()
        LAST_RENDER_STATS.update(self.last_stats)


# The statistics of the latest render in this process (read by the demo and the tests).
LAST_RENDER_STATS = {}


def data_has_shadows(renderer):
    return renderer.scene.settings.shadows and len(renderer.scene.lights) > 0
