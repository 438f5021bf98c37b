"""Work scheduling: the frame is cut into bands of rows, traced by a small pool of threads,
then (adaptive anti-aliasing) the pixels at edges are refined.

Bands bound the memory of a work item (about `chunk_rays` camera rays each), give the
progress bar and `update_result` something to show, and are the unit of cancellation: a stop
request is honoured between bands, so Esc takes at most the time of the bands in flight.
Embree's `run()` and numpy's large array operations release the GIL, so two threads keep
two cores busy.
"""

import os
import time
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from dataclasses import dataclass

import numpy as np

from .accel import Accelerator
from .camera import region_pixel_centres
from .film import Film, check_film_fits
from .integrate import trace_camera_samples
from .motion import TimeSlices, dilate, samples_differ, stratified_times, swept_film_mask
from .sampling import edge_pixels, jittered_positions
from .shading import ShadingPlan


@dataclass
class Band:
    x0: int
    y0: int
    x1: int
    y1: int

    @property
    def size(self):
        return self.x1 - self.x0, self.y1 - self.y0


def split_into_bands(region, chunk_rays):
    """Bands of whole rows of the region, each about chunk_rays pixels."""
    x0, y0, x1, y1 = region
    rows = max(1, int(chunk_rays) // max(1, x1 - x0))
    return [Band(x0, y, x1, min(y + rows, y1)) for y in range(y0, y1, rows)]


def thread_count(requested):
    return max(1, int(requested) if requested and requested > 0 else (os.cpu_count() or 1))


@dataclass
class Refinement:
    """Adaptive refinement of some pixels of a band: film indices of the pixels."""

    band: Band
    pixels: np.ndarray


class BandRenderer:
    """Renders a SceneData band by band into a Film.

    NONE traces one ray through each pixel centre; UNIFORM n x n jittered strata in every
    pixel; ADAPTIVE a first pass of centre rays over the whole frame, then n x n strata in
    the pixels next to an edge of that pass (engine/tracer/sampling.py), which replace the
    first-pass sample.
    """

    def __init__(self, scene, record_rays=False, accel=None):
        """accel: an Accelerator already built for this scene's geometry (the viewport
        renders many views of one BVH); None builds one."""
        self.scene = scene
        check_film_fits(*scene.camera.region_size)  # before the BVH is built
        settings = scene.settings
        self.mode = settings.antialiasing if settings.output != "DEPTH" else "NONE"
        self.n = max(1, int(settings.samples))
        if self.mode != "NONE" and self.n == 1:
            self.mode = "NONE"
        start = time.perf_counter()
        # Motion blur: K time slices, each with its BVH (tracer/motion.py); a still scene
        # (no Motion, or nothing in it moves) builds the one BVH it always did, and so does
        # the depth map (one centre ray a pixel: a blurred depth would be dithered).
        moving = (scene.motion is not None and scene.motion.moves() and accel is None
                  and settings.output != "DEPTH")
        self.slices = (TimeSlices(scene, self.n * self.n if self.mode != "NONE" else 1,
                                  record_rays, thread_count(settings.threads))
                       if moving else None)
        if self.slices is not None:
            accel = self.slices.accels[self.slices.middle]
        self.accel = accel if accel is not None else Accelerator(scene, record_rays=record_rays)
        self.build_seconds = time.perf_counter() - start
        self.plan = ShadingPlan(scene)
        self.film = Film(scene.camera.region, scene.settings.passes)
        # Adaptive motion blur: pixels whose first pass differs between the shutter's
        # start, middle and end slices (refined like edges, dilated by a pixel).
        self.moving = (np.zeros(self.film.pixel_count, bool)
                       if self.slices is not None and self.mode == "ADAPTIVE" else None)
        if self.mode == "ADAPTIVE":
            self.film.allocate_first_pass()
        # A band is about chunk_rays camera rays: under UNIFORM each pixel takes n x n.
        per_pixel = self.n * self.n if self.mode == "UNIFORM" else 1
        self.bands = split_into_bands(scene.camera.region,
                                      max(1, settings.chunk_rays // per_pixel))
        self.render_seconds = 0.0
        self.finished_bands = 0
        self.work_items = len(self.bands)
        self.done = []  # the finished bands, in order of completion
        self.refined_pixels = 0
        self.cancelled = False

    def render_band(self, band):
        """First pass of a band: centre rays, or every stratum under UNIFORM."""
        pixels = self.film.band(band.y0, band.y1)
        if self.mode == "UNIFORM":
            self._trace_strata(self.film.indices(pixels))
            return band
        px, py = region_pixel_centres(band.x0, band.y0, band.x1, band.y1)
        if self.slices is None:
            samples = trace_camera_samples(self.scene, self.accel, px, py, self.plan)
        else:
            samples = self._trace_moving_centres(pixels, px, py)
        self.film.add_stratum(pixels, samples)
        if self.mode == "ADAPTIVE":
            self.film.keep_first_pass(pixels, samples)
        return band

    def _trace_moving_centres(self, pixels, px, py):
        """Centre rays of a moving scene. NONE: one sample at a hashed time in each pixel
        (motion blur as dithering). ADAPTIVE: the first pass at the shutter's middle, and
        the same rays at its start and end, which mark the pixels motion changes."""
        slices, film = self.slices, self.film
        if self.mode != "ADAPTIVE":
            times = stratified_times(self.scene.settings.seed, film.frame_pixel_ids(pixels), 1)
            return slices.trace(px, py, times, self.plan)
        middle = slices.trace_at(slices.middle, px, py, self.plan)
        first = slices.trace_at(0, px, py, self.plan)
        last = slices.trace_at(slices.count - 1, px, py, self.plan)
        threshold = self.scene.settings.adaptive_threshold
        self.moving[pixels] = (samples_differ(middle, first, threshold)
                               | samples_differ(middle, last, threshold)
                               | samples_differ(first, last, threshold))
        return middle

    def refine(self, item):
        """Replace the first-pass samples of item.pixels with n x n jittered strata."""
        self.film.reset(item.pixels)
        self._trace_strata(item.pixels)
        return item.band

    def _trace_strata(self, pixels):
        """n x n jittered samples in each of `pixels` (film indices), stratum by stratum."""
        n, film = self.n, self.film
        x, y = film.pixel_corners(pixels)
        px, py, _ = jittered_positions(x, y, film.frame_pixel_ids(pixels), n,
                                       self.scene.settings.seed)
        if self.slices is None:
            samples = trace_camera_samples(self.scene, self.accel, px, py, self.plan)
        else:
            times = stratified_times(self.scene.settings.seed, film.frame_pixel_ids(pixels),
                                     n * n)
            samples = self.slices.trace(px, py, times, self.plan)
        m = len(pixels)
        for s in range(n * n):
            film.add_stratum(pixels, samples.take(slice(s * m, (s + 1) * m)))

    def refinements(self):
        """Work items of the adaptive pass: the edge pixels of each band, in groups whose
        n x n strata make about chunk_rays rays."""
        film, settings = self.film, self.scene.settings
        edges = edge_pixels(film.width, film.height, film.rgb_sum, film.object_id,
                            film.depth, film.normal, settings.adaptive_threshold,
                            material=film.material, count=film.count)
        if self.moving is not None:
            edges |= dilate(self.moving, film.width, film.height)
            edges |= swept_film_mask(self.slices, self.scene, film)
        self.refined_pixels = int(edges.sum())
        group = max(1, int(settings.chunk_rays) // (self.n * self.n))
        items = []
        for band in self.bands:
            rows = film.band(band.y0, band.y1)
            flagged = np.flatnonzero(edges[rows]) + rows.start
            items += [Refinement(band, flagged[i:i + group])
                      for i in range(0, len(flagged), group)]
        # Largest first, so the threads finish together (a band's last, small group would
        # otherwise run alone at the end).
        items.sort(key=lambda item: -len(item.pixels))
        return items

    def run(self, on_band=None, should_stop=None):
        """Trace every band, then (ADAPTIVE) refine the edges; call on_band(band) on the
        calling thread each time a band's pixels change. Stops early, keeping what is done,
        when should_stop() returns True."""
        start = time.perf_counter()
        threads = thread_count(self.scene.settings.threads)
        with ThreadPoolExecutor(max_workers=threads, thread_name_prefix="lumina") as pool:
            self._run_pass(pool, threads, self.render_band, self.bands, on_band, should_stop)
            if self.mode == "ADAPTIVE" and not self.cancelled:
                items = self.refinements()
                self.work_items += len(items)
                self._run_pass(pool, threads, self.refine, items, on_band, should_stop)
        self.render_seconds = time.perf_counter() - start
        return self.film

    def _run_pass(self, pool, threads, work, items, on_band, should_stop):
        pending = list(reversed(items))
        in_flight = set()
        while pending or in_flight:
            if should_stop is not None and should_stop():
                self.cancelled = True
                pending.clear()
            while pending and len(in_flight) < threads:
                in_flight.add(pool.submit(work, pending.pop()))
            if not in_flight:
                break
            done, in_flight = wait(in_flight, timeout=0.1, return_when=FIRST_COMPLETED)
            for future in done:
                band = future.result()
                self.finished_bands += 1
                if work == self.render_band:
                    self.done.append(band)
                if on_band is not None:
                    on_band(band)

    @property
    def progress(self):
        return self.finished_bands / max(1, self.work_items)


def render_scene(scene, **kwargs):
    """Render a SceneData to a Film (what the tests and the benchmark call)."""
    renderer = BandRenderer(scene, **kwargs)
    renderer.run()
    return renderer
