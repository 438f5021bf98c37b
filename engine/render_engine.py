"""The bpy.types.RenderEngine: export, trace band by band, write the RenderResult.

F12 and background renders come here. Bands finish in order of completion and are written
with begin_result / end_result, so the image fills in; test_break is polled between bands,
so Esc stops within the time of the bands in flight and keeps what is finished.

Passes: Combined always; Blender's Depth and Normal passes when the view layer's Z and
Normal passes are on; Lumina Samples when view_layer.lumina.use_pass_samples is. With
scene.lumina.output == 'DEPTH' the Combined pass is the 8-bit depth map (engine/depth.py,
docs/depth.md).

The viewport's Rendered shading (view_update / view_draw, ViewportState) and preview
thumbnails (is_preview) are described in docs/viewport.md.
"""

import traceback

import bpy
import numpy as np

from . import depth as depth_map
from .display import ViewportDisplay
from .export import ExportReport, export_scene, hidden_from_camera_by_shader
from .viewport_export import ExportCache, export_view_camera
from .tiles import TileRenderer
from .viewport import ProgressiveRenderer, ViewportSession, preview_settings


SAMPLES_PASS = "Lumina Samples"


class LuminaRenderEngine(bpy.types.RenderEngine):
    bl_idname = "LUMINA"
    bl_label = "Lumina"
    # Material, world and light preview thumbnails render with Lumina (_render_preview).
    bl_use_preview = True
    # Users keep Blender's own shader nodes; Lumina reads them (docs/materials.md).
    bl_use_shading_nodes_custom = False
    bl_use_postprocess = True

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.last_stats = None
        self.viewport = None  # ViewportState while the engine serves a Rendered viewport

    def __del__(self):
        # Blender deletes the engine when the viewport leaves Rendered shading: stop its
        # tracing thread (a daemon, so an unfinished work item never blocks exiting).
        viewport = getattr(self, "viewport", None)
        if viewport is not None:
            viewport.free()
        parent = getattr(super(), "__del__", None)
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
            self.register_pass(scene, renderlayer, SAMPLES_PASS, 1, "X", "VALUE")

    def render(self, depsgraph):
        try:
            self._render(depsgraph)
        except Exception as error:  # a bug must end in a message, never a lost session
            traceback.print_exc()
            self.report({"ERROR"}, f"Lumina: the render failed with an internal error "
                                   f"({type(error).__name__}: {error}); please report it "
                                   "with the console output")

    def _render(self, depsgraph):
        if self.is_preview:
            self._render_preview(depsgraph)
            return
        report = ExportReport()
        self.update_stats("", "Lumina | Exporting scene")
        try:
            data = export_scene(depsgraph, report)
        except (ValueError, RuntimeError) as error:
            self.report({"ERROR"}, f"Lumina: {error}")
            return
        for warning in report.warnings:
            self.report({"WARNING"}, f"Lumina: {warning}")
        encoder = None
        if data.settings.output == "DEPTH":
            transfer, problems = output_colour_management(depsgraph.scene)
            for _, problem in problems:
                self.report({"WARNING"}, f"Lumina: the depth map will not hold exact 8-bit "
                                         f"levels: {problem}")
            try:
                encoder = depth_map.DepthMapEncoder(data.settings, transfer)
            except ValueError as error:
                self.report({"ERROR"}, f"Lumina: {error}")
                return
        self.update_stats("", "Lumina | Building BVH")
        try:
            renderer = TileRenderer(data)
        except (RuntimeError, MemoryError) as error:
            self.report({"ERROR"}, f"Lumina: {error}")
            return
        self._trace(depsgraph, renderer, report, encoder)

    def _render_preview(self, depsgraph):
        """A preview thumbnail: fast (preview_settings) and quiet: the preview scene's
        lights and floor are Blender's, not the user's, so nothing there is worth a
        warning. The floor hides itself from camera rays through its shader's alpha, which
        Lumina does not read: it is left out."""
        report = ExportReport()
        try:
            data = export_scene(depsgraph, report, skip=hidden_from_camera_by_shader)
            data.settings = preview_settings(data.settings)
            renderer = TileRenderer(data)
        except (ValueError, RuntimeError, MemoryError) as error:
            self.report({"ERROR"}, f"Lumina: {error}")
            return
        self._trace(depsgraph, renderer, report)

    # --- the viewport (Rendered shading) -----------------------------------------------

    def view_update(self, context, depsgraph):
        """The scene changed (or the viewport just switched to Rendered): export what the
        depsgraph's updates changed and restart the progressive render."""
        try:
            if self.viewport is None:
                self.viewport = ViewportState(depsgraph.scene)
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

    def _trace(self, depsgraph, renderer, report, encoder=None):
        film = renderer.film
        layer = depsgraph.view_layer.name
        ox, oy = film.region[:2]

        def write(tile):
            pixels = film.band(tile.y0, tile.y1)
            w, h = tile.size
            result = self.begin_result(tile.x0 - ox, tile.y0 - oy, w, h, layer=layer)
            passes = result.layers[0].passes
            # One foreach_set for every pass: assigning each pass's `rect` went through
            # Python sequences under the GIL (25-31 ms a band, 1.15 s of a 7 s showcase).
            passes.foreach_set("rect", result_pixels(film, pixels, encoder, passes))
            self.end_result(result)

        def write_tile(tile):
            if encoder is not None:
                encoder.observe(film.depth[film.band(tile.y0, tile.y1)])
            write(tile)
            self.update_progress(renderer.progress)
            rays = renderer.accel.stats.total
            self.update_stats("", f"Lumina | Band {renderer.finished_tiles}/"
                                  f"{len(renderer.tiles)} | {rays / 1e6:.2f} M rays")

        renderer.run(on_tile=write_tile, should_stop=self.test_break)
        if not renderer.done:
            # Stopped before any band finished: hand Blender an (empty) frame anyway; a
            # render result without pixels crashes its still writer.
            self.end_result(self.begin_result(0, 0, film.width, film.height, layer=layer))
        if encoder is not None and encoder.auto:
            # The automatic range is the whole frame's, known only now: bands shown so far
            # used the range of the bands before them; write every finished band again.
            self.update_stats("", "Lumina | Encoding the depth map")
            for tile in renderer.done:
                write(tile)
        seconds = report.seconds + renderer.build_seconds + renderer.render_seconds
        rays = renderer.accel.stats.total
        self.last_stats = {"export_seconds": report.seconds,
                           "build_seconds": renderer.build_seconds,
                           "render_seconds": renderer.render_seconds,
                           "rays": dict(renderer.accel.stats.rays),
                           "cancelled": renderer.cancelled,
                           "antialiasing": renderer.mode,
                           "refined_pixels": renderer.refined_pixels,
                           "output": renderer.scene.settings.output}
        if encoder is not None:
            self.last_stats["depth_range"] = encoder.range
            self.last_stats["depth_transfer"] = encoder.transfer
        stages = ", ".join(stages_that_ran(renderer.accel.stats.rays, renderer.refined_pixels,
                                           depth_map=encoder is not None))
        self.last_stats["stages"] = stages
        state = "Cancelled" if renderer.cancelled else "Done"
        self.update_stats("", f"Lumina | {state} | {rays / 1e6:.2f} M rays in {seconds:.2f} s"
                              f" | stages: {stages}")
        LAST_RENDER_STATS.clear()
        LAST_RENDER_STATS.update(self.last_stats)


def result_pixels(film, pixels, encoder, passes):
    """Every pass of a band, in the order of `passes`, as one flat float32 buffer (what
    RenderPasses.foreach_set("rect") takes); a pass the film does not hold is zero."""
    n = len(film.count[pixels])
    writers = {"Combined": lambda: (film.rgba(pixels) if encoder is None else
                                    encoder.rgba(film.depth[pixels], film.alpha(pixels))),
               "Depth": lambda: film.depth_pass(pixels),
               SAMPLES_PASS: lambda: film.samples_pass(pixels)}
    if film.normal_sum is not None:
        writers["Normal"] = lambda: film.normal_pass(pixels)
    buffers = [writers[p.name]() if p.name in writers else np.zeros((n, p.channels), np.float32)
               for p in passes]
    return np.concatenate([np.asarray(b, np.float32).reshape(-1) for b in buffers])


# The statistics of the latest render in this process (read by the demo and the tests).
LAST_RENDER_STATS = {}


class ViewportState:
    """What a Rendered viewport keeps: the export cache, the progressive render of the
    current view (engine/viewport.py) and the texture on show (engine/display.py)."""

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


def output_colour_settings(scene):
    """The colour management an 8-bit file of the render is written with: the output's own
    override (Output Properties > Color Management: Override), or the scene's."""
    image_settings = scene.render.image_settings
    if getattr(image_settings, "color_management", "FOLLOW_SCENE") == "OVERRIDE":
        return image_settings.view_settings, image_settings.display_settings
    return scene.view_settings, scene.display_settings


def output_colour_management(scene):
    """(transfer, problems): the display transfer the depth map's greys are written for
    (engine/depth.py), and what keeps the saved 8-bit file from holding the exact levels,
    as (label, sentence) pairs."""
    view, display = output_colour_settings(scene)
    problems = depth_map.exact_output_problems(
        view.view_transform, display.display_device, look=view.look,
        exposure=view.exposure, gamma=view.gamma, use_curve_mapping=view.use_curve_mapping,
        dither=scene.render.dither_intensity)
    return depth_map.display_transfer(view.view_transform, display.display_device), problems


# Ray kinds of Accelerator.stats and the stage that traced them, in pipeline order.
RAY_STAGES = (("shadow", "shadows"), ("reflection", "reflection"),
              ("refraction", "refraction"), ("sphere proxy", "analytic spheres"))


def stages_that_ran(rays, refined_pixels, depth_map=False):
    """The stages a render ran, read from its ray statistics (a stage that traced no ray
    did not run): what the stats line lists."""
    stages = ["camera"] + (["depth map"] if depth_map else ["shading"])
    stages += [stage for kind, stage in RAY_STAGES if rays.get(kind, 0) > 0]
    if refined_pixels:
        stages.append("adaptive refinement")
    return stages
