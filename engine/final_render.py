"""F12 and background renders: export, trace band by band, write the RenderResult.

Bands finish in order of completion and are written with begin_result / end_result, so the
image fills in. Bands and refinements are traced by the session's worker processes
(tracer/workers.py, docs/workers.md; scene.lumina.threads of them), or by threads in this
process when the workers cannot start or one is lost (reported). test_break is polled
while they trace, so Esc stops at once and keeps what is finished.

Passes: Combined always; Blender's Depth and Normal passes when the view layer's Z and
Normal passes are on; Lumina Samples when view_layer.lumina.use_pass_samples is. With
scene.lumina.output == 'DEPTH' the Combined pass is the 8-bit depth map (tracer/depth.py,
docs/depth.md).
"""

import time

import numpy as np

from .colour_management import output_colour_management
from .export import ExportReport, export_scene
from .tracer import depth as depth_map
from .tracer.accel import EmbreeScene
from .tracer.bands import BandRenderer, thread_count
from .tracer.instances import geometry_counts
from .tracer.pooled import PoolRenderer
from .tracer.workers import worker_pool

SAMPLES_PASS = "Lumina Samples"
# Seconds between two RenderResult writes of one band while its refinements arrive (the
# eye needs no more; each write is Blender's CPU): ShownBands.
REFRESH = 0.25


def render_final(engine, depsgraph):
    """Render the depsgraph's frame into `engine`'s RenderResult; the render's statistics
    (trace_into_result), or None when nothing was traced (the problem is reported)."""
    # This process's CPU seconds (every thread) where each phase ends: what F12 costs
    # Blender's process beside the workers (scripts/bench_workers.py's F12 split).
    cpu_marks = {"entry": time.process_time()}
    report = ExportReport()
    engine.update_stats("", "Lumina | Exporting scene")
    try:
        # frame_set evaluates the shutter's ends for motion blur (as Cycles' sync_motion).
        data = export_scene(depsgraph, report, set_time=engine.frame_set)
    except (ValueError, RuntimeError) as error:
        engine.report({"ERROR"}, f"Lumina: {error}")
        return None
    for warning in report.warnings:
        engine.report({"WARNING"}, f"Lumina: {warning}")
    encoder = None
    if data.settings.output == "DEPTH":
        transfer, problems = output_colour_management(depsgraph.scene)
        for _, problem in problems:
            engine.report({"WARNING"}, f"Lumina: the depth map will not hold exact 8-bit "
                                       f"levels: {problem}")
        try:
            encoder = depth_map.DepthMapEncoder(data.settings, transfer)
        except ValueError as error:
            engine.report({"ERROR"}, f"Lumina: {error}")
            return None
    cpu_marks["exported"] = time.process_time()
    engine.update_stats("", "Lumina | Building BVH")
    try:
        renderer = make_renderer(engine, data, getattr(depsgraph.scene.lumina, "cluster", ""))
    except (RuntimeError, MemoryError) as error:
        engine.report({"ERROR"}, f"Lumina: {error}")
        return None
    if renderer.slices is not None and renderer.slices.capped:
        engine.report({"WARNING"}, f"Lumina: motion blur: the scene is large, so the shutter "
                                   f"is sampled at {renderer.slices.count} times (time "
                                   "slices) to bound memory; fewer than asked for")
    cpu_marks["built"] = time.process_time()
    stats = trace_into_result(engine, depsgraph, renderer, report, encoder)
    stats["cpu_marks"] = dict(cpu_marks, traced=time.process_time())
    return stats


def make_renderer(engine, data, cluster=""):
    """A ClusterRenderer on the Dask scheduler at `cluster` (RuntimeError naming what to
    check when it cannot be reached); else a PoolRenderer on the session's worker
    processes (scene.lumina.threads of them), or a BandRenderer on threads when they
    cannot start (reported)."""
    def warn(message):
        engine.report({"WARNING"}, f"Lumina: {message}")
    if cluster.strip():
        from .cluster import ClusterRenderer, cluster_client
        return ClusterRenderer(data, cluster_client(cluster.strip()))
    if EmbreeScene is None:
        # Workers run this Python: without embreex they could not trace either, and the
        # BandRenderer says what to install.
        return BandRenderer(data)
    try:
        pool = worker_pool(thread_count(data.settings.threads))
    except (RuntimeError, OSError) as error:
        warn(f"the worker processes could not start ({error}); rendering on threads")
        return BandRenderer(data)
    return PoolRenderer(data, pool, report=warn)


def trace_into_result(engine, depsgraph, renderer, report, encoder=None):
    """Run `renderer`, writing each finished band into the engine's RenderResult and the
    progress bar; return the render's statistics (render_stats)."""
    film = renderer.film
    layer = depsgraph.view_layer.name
    ox, oy = film.region[:2]

    def write(band):
        pixels = film.band(band.y0, band.y1)
        w, h = band.size
        result = engine.begin_result(band.x0 - ox, band.y0 - oy, w, h, layer=layer)
        passes = result.layers[0].passes
        # One foreach_set for every pass: assigning each pass's `rect` went through
        # Python sequences under the GIL (25-31 ms a band, 1.15 s of a 7 s showcase).
        passes.foreach_set("rect", result_pixels(film, pixels, encoder, passes))
        engine.end_result(result)

    shown = ShownBands(write)

    def write_band(band):
        if encoder is not None:
            encoder.observe(film.depth[film.band(band.y0, band.y1)])
        shown.changed(band)
        engine.update_progress(renderer.progress)
        rays = renderer.accel.stats.total
        engine.update_stats("", f"Lumina | Band {renderer.finished_bands}/"
                                f"{len(renderer.bands)} | {rays / 1e6:.2f} M rays")

    renderer.run(on_band=write_band, should_stop=engine.test_break)
    shown.flush()
    if not renderer.done:
        # Stopped before any band finished: hand Blender an (empty) frame anyway; a
        # render result without pixels crashes its still writer.
        engine.end_result(engine.begin_result(0, 0, film.width, film.height, layer=layer))
    if encoder is not None and encoder.auto:
        # The automatic range is the whole frame's, known only now: bands shown so far
        # used the range of the bands before them; write every finished band again.
        engine.update_stats("", "Lumina | Encoding the depth map")
        for band in renderer.done:
            write(band)
    stats = render_stats(renderer, report, encoder)
    seconds = report.seconds + renderer.build_seconds + renderer.render_seconds
    state = "Cancelled" if renderer.cancelled else "Done"
    engine.update_stats("", f"Lumina | {state} | {renderer.accel.stats.total / 1e6:.2f} M rays"
                            f" in {seconds:.2f} s | {geometry_line(stats)}"
                            f" | stages: {stats['stages']}")
    return stats


class ShownBands:
    """The RenderResult writes of a render's bands: a band is written when it first
    arrives, then at most every REFRESH seconds while refinements change it, and once more
    at the end (flush) if it changed since. Each write copies every pass of the whole band
    in Blender's process (the serial part of a render on workers): the adaptive pass's
    refinements, several a band, wrote it again each."""

    def __init__(self, write):
        self.write = write
        self.last = {}  # (y0, y1) -> perf_counter of the band's last write
        self.dirty = {}  # (y0, y1) -> band changed since its last write
        self.writes = 0

    def changed(self, band):
        now = time.perf_counter()
        self.dirty[(band.y0, band.y1)] = band
        for key, dirty in list(self.dirty.items()):
            if now - self.last.get(key, -np.inf) >= REFRESH:
                self._write(key, dirty, now)

    def flush(self):
        for key, band in list(self.dirty.items()):
            self._write(key, band, time.perf_counter())

    def _write(self, key, band, now):
        self.write(band)
        self.writes += 1
        self.last[key] = now
        del self.dirty[key]


def render_stats(renderer, report, encoder=None):
    """What a finished (or cancelled) render measured: export, BVH build and tracing time,
    rays per kind, the anti-aliasing mode and refined pixels, the stages that ran, the time
    slices of motion blur (1: none), the depth map's range, and the geometry the frame
    holds (instances.geometry_counts: prototypes, instances, unique and instanced
    triangles)."""
    stats = {"export_seconds": report.seconds,
             "build_seconds": renderer.build_seconds,
             "render_seconds": renderer.render_seconds,
             "rays": dict(renderer.accel.stats.rays),
             "cancelled": renderer.cancelled,
             "antialiasing": renderer.mode,
             "refined_pixels": renderer.refined_pixels,
             "lens_pixels": renderer.lens_pixels,
             "output": renderer.scene.settings.output}
    stats.update(geometry_counts(renderer.scene))
    stats["instancing"] = instancing_used(stats["rays"])
    if encoder is not None:
        stats["depth_range"] = encoder.range
        stats["depth_transfer"] = encoder.transfer
    stages = stages_that_ran(renderer.accel.stats.rays, renderer.refined_pixels,
                             depth_map=encoder is not None, lens_pixels=renderer.lens_pixels)
    slices = getattr(renderer, "slices", None)
    stats["time_slices"] = 1 if slices is None else slices.count
    if slices is not None:
        stages.append(f"motion blur ({slices.count} time slices)")
    stats["stages"] = ", ".join(stages)
    return stats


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


# Ray kinds of Accelerator.stats and the stage that traced them, in pipeline order.
RAY_STAGES = (("shadow", "shadows"), ("shadow through glass", "shadows through glass"),
              ("reflection", "reflection"), ("refraction", "refraction"),
              ("glossy reflection", "glossy reflection"),
              ("glossy refraction", "glossy refraction"),
              ("sphere proxy", "analytic spheres"), ("instance proxy", "instances"),
              ("instance (Embree)", "instances"),
              ("transparent camera", "alpha"), ("transparent", "alpha"))


def instancing_used(rays):
    """How a render traced its instances, read from its ray statistics (workers' rays are
    counted there too): Embree's own instancing, Lumina's walk (the fallback), or none."""
    if rays.get("instance (Embree)", 0) > 0:
        return "Embree instances"
    return "Lumina walk" if rays.get("instance proxy", 0) > 0 else "none"


def stages_that_ran(rays, refined_pixels, depth_map=False, lens_pixels=0):
    """The stages a render ran, read from its ray statistics (a stage that traced no ray
    did not run): what the stats line lists. lens_pixels: pixels whose camera rays sampled
    the lens (depth of field)."""
    stages = ["camera"] + (["depth map"] if depth_map else ["shading"])
    for kind, stage in RAY_STAGES:
        if rays.get(kind, 0) > 0 and stage not in stages:
            stages.append(stage)
    if refined_pixels:
        stages.append("adaptive refinement")
    if lens_pixels:
        stages.append("depth of field")
    return stages


def geometry_line(stats):
    """The stats line's geometry: triangles traced, and the instancing that saved copies."""
    line = f"{stats['unique_triangles']:,} triangles"
    if stats["instances"]:
        line += (f" ({stats['prototypes']} prototypes, {stats['instances']:,} instances of "
                 f"{stats['instanced_triangles']:,} triangles, {stats['instancing']})")
    return line
