"""Work scheduling: the frame is cut into bands of rows, traced by a small pool of threads,
then (adaptive anti-aliasing) the pixels at edges are refined.

Bands bound the memory of a work item (about `chunk_rays` camera rays each), give the
progress bar and `update_result` something to show, and are the unit of cancellation: a stop
request is honoured between bands, so Esc takes at most the time of the bands in flight.
Embree's `run()` and numpy's large array operations release the GIL, so two threads keep
two cores busy.
"""

import heapq
import os
import time
from collections import deque
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from dataclasses import dataclass, replace

import numpy as np

from .accel import Accelerator
from .allocator import retain_freed_memory
from .camera import circle_of_confusion_pixels, region_pixel_centres
from .film import Film, check_film_fits
from .instances import flatten_instances
from .integrate import trace_camera_samples
from .motion import (
    TimeSlices,
    samples_differ,
    scene_at,
    slice_count,
    stratified_times,
    swept_film_mask,
)
from .sampling import dilate, edge_pixels, jittered_positions, lens_positions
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


def guided_bands(region, chunk_rays, workers):
    """Bands of whole rows that shrink towards the end of the frame: each at most a full
    band (about chunk_rays pixels) and at most the rows left over 2 x workers, but at least
    an eighth of a full band (guided self-scheduling: Polychronopoulos and Kuck, IEEE
    Trans. Computers 36(12), 1987). Handed out in order, the last items are small, so the
    workers finish the pass together instead of one tracing the last full band alone."""
    x0, y0, x1, y1 = region
    full = max(1, int(chunk_rays) // max(1, x1 - x0))
    smallest = max(1, full // 8)
    bands, y = [], y0
    while y < y1:
        rows = min(full, max(smallest, -(-(y1 - y) // (2 * max(1, workers)))))
        bands.append(Band(x0, y, x1, min(y + rows, y1)))
        y += rows
    return bands


class GuidedRefinements:
    """Refinements cut as they are handed out, costliest first, each to at most the cost
    left over 2 x workers, but at least `smallest` pixels: the same pixels in smaller items
    towards the end of the pass (guided_bands' reason). pixel_cost(item): the estimated
    cost of one of the item's pixels (the CPU per pixel its band's first pass measured: a
    refined pixel's strata retrace what its centre ray met, n x n times); None: every pixel
    costs the same. unadded(): the estimated cost, in the same units, of refinements still
    to be added (spans not chosen yet). A pixel's strata do not depend on the item it is
    in, so the image is the same."""

    def __init__(self, workers, smallest, pixel_cost=None, unadded=None):
        self.workers, self.smallest = max(1, workers), smallest
        self.rate = pixel_cost if pixel_cost is not None else (lambda item: 1.0)
        self.unadded = unadded if unadded is not None else (lambda: 0.0)
        self.pending = []  # heap of (-cost, order added, cost per pixel, item)
        self.cost = 0.0  # of the pending pixels
        self.total = 0.0  # of every pixel added
        self.added = 0

    def __len__(self):
        return len(self.pending)

    def add(self, items):
        for item in items:
            rate = max(float(self.rate(item)), 1e-12)
            self._push(rate, item)
            self.total += rate * len(item.pixels)

    def items(self):
        """The pending items (uncut), costliest first."""
        return [entry[3] for entry in sorted(self.pending)]

    def _push(self, rate, item):
        heapq.heappush(self.pending, (-rate * len(item.pixels), self.added, rate, item))
        self.added += 1
        self.cost += rate * len(item.pixels)

    def pop(self):
        """The costliest pending item, cut to the guided size (the rest stays pending)."""
        _, _, rate, item = heapq.heappop(self.pending)
        left = self.cost + self.unadded()
        self.cost -= rate * len(item.pixels)
        if self.workers > 1:
            cap = max(self.smallest, int(np.ceil(left / (2 * self.workers) / rate)))
            if len(item.pixels) > cap:
                self._push(rate, replace(item, pixels=item.pixels[cap:]))
                item = replace(item, pixels=item.pixels[:cap])
        return item


def guided_refinements(items, workers, smallest, pixel_cost=None):
    """Every item of GuidedRefinements (all added at once), in the order handed out."""
    queue = GuidedRefinements(workers, smallest, pixel_cost)
    queue.add(items)
    out = []
    while queue:
        out.append(queue.pop())
    return out


def thread_count(requested):
    return max(1, int(requested) if requested and requested > 0 else (os.cpu_count() or 1))


@dataclass
class Refinement:
    """Adaptive refinement of some pixels of a band: film indices of the pixels, and whether
    their strata sample the lens (depth of field) or are pinhole rays."""

    band: Band
    pixels: np.ndarray
    lens: bool = False
    # Whether the strata's pinhole depths join the pixel's (an edge pixel, which the pinhole
    # render refines too); else the pixel keeps its first-pass depth.
    strata_depth: bool = True


# Pixels whose circle of confusion is wider than this (in pixels) sample the lens.
DEFOCUS_PIXELS = 0.5


@dataclass
class Tracing:
    """What tracing a scene's geometry needs and a worker process keeps between renders:
    the BVH, and the time slices of motion blur (None for a still frame)."""

    accel: object
    slices: object = None


class PlannedSlices:
    """The shutter times and placed scenes of motion blur without their BVHs: what the
    scheduling process needs to choose the pixels motion sweeps over (the workers build the
    BVHs)."""

    def __init__(self, scene, samples_per_pixel):
        self.count, self.capped = slice_count(scene, samples_per_pixel)
        self.times = (np.arange(self.count) + 0.5) / self.count
        self.scenes = [scene_at(scene, t) for t in self.times]

    @property
    def middle(self):
        return self.count // 2


def slice_samples(mode, n):
    """Anti-aliasing samples per pixel that motion blur's time slices are counted for."""
    return n * n if mode != "NONE" else 1


def build_tracing(scene, mode, n, record_rays=False, accel=None, plan_only=False):
    """Tracing for `scene`. Motion blur: K time slices, each with its BVH (tracer/motion.py);
    a still scene (no Motion, or nothing in it moves) builds the one BVH it always did, and
    so does the depth map (one centre ray a pixel: a blurred depth would be dithered).
    plan_only: no BVH (the scheduling process of worker processes or a cluster)."""
    settings = scene.settings
    moving = (scene.motion is not None and scene.motion.moves() and accel is None
              and settings.output != "DEPTH")
    if plan_only:
        return Tracing(None, PlannedSlices(scene, slice_samples(mode, n)) if moving else None)
    if moving:
        slices = TimeSlices(scene, slice_samples(mode, n), record_rays,
                            thread_count(settings.threads))
        return Tracing(slices.accels[slices.middle], slices)
    return Tracing(accel if accel is not None else Accelerator(scene, record_rays=record_rays))


def effective_mode(settings):
    """(anti-aliasing mode, n) a render runs: the depth map and one sample are NONE."""
    mode = settings.antialiasing if settings.output != "DEPTH" else "NONE"
    n = max(1, int(settings.samples))
    return ("NONE" if mode != "NONE" and n == 1 else mode), n


class BandRenderer:
    """Renders a SceneData band by band into a Film.

    NONE traces one ray through each pixel centre; UNIFORM n x n jittered strata in every
    pixel; ADAPTIVE a first pass of centre rays over the whole frame, then n x n strata in
    the pixels next to an edge of that pass (engine/tracer/sampling.py), which replace the
    first-pass sample.

    Depth of field (a camera with an aperture, docs/camera.md): the first pass's centre rays
    are pinhole rays (the lens centre), so a pixel that is not refined is the pinhole
    render's; pixels whose circle of confusion exceeds DEFOCUS_PIXELS, grown by half the
    largest one, take n x n strata with a stratified lens sample each (ADAPTIVE and NONE:
    a Blender user who turns depth of field on expects blur whatever the anti-aliasing);
    UNIFORM samples the lens in every stratum.
    """

    def __init__(self, scene, record_rays=False, accel=None, tracing=None, film=None):
        """accel: an Accelerator already built for this scene's geometry (the viewport
        renders many views of one BVH); None builds one. tracing: a Tracing (BVH and time
        slices) a worker process kept from an earlier render of the same geometry, or
        build_tracing(plan_only=True)'s for a process that only schedules. film: the
        Film to accumulate into (a shared-memory one, tracer/workers.py); None allocates."""
        if scene.motion is not None and len(scene.instances) and accel is None:
            # Time slices place meshes by object: instances moving or not are flattened
            # (docs/instancing.md).
            scene = flatten_instances(scene)
        self.scene = scene
        check_film_fits(*scene.camera.region_size)  # before the BVH is built
        retain_freed_memory()  # numpy's temporaries reuse pages (tracer/allocator.py)
        settings = scene.settings
        self.mode, self.n = effective_mode(settings)
        # One sample per pixel cannot show a blur: then the render is the pinhole one.
        self.lens = (scene.camera.depth_of_field and settings.output != "DEPTH"
                     and self.n > 1)
        self.refines = self.mode == "ADAPTIVE" or (self.lens and self.mode == "NONE")
        start = time.perf_counter()
        if tracing is None:
            tracing = build_tracing(scene, self.mode, self.n, record_rays, accel)
        self.tracing = tracing
        self.slices = tracing.slices
        self.accel = tracing.accel
        self.build_seconds = time.perf_counter() - start
        self.plan = ShadingPlan(scene)
        self.film = film if film is not None else Film(scene.camera.region, settings.passes)
        # Adaptive motion blur: pixels whose first pass differs between the shutter's
        # start, middle and end slices (refined like edges, dilated by a pixel).
        self.moving = (np.zeros(self.film.pixel_count, bool)
                       if self.slices is not None and self.mode == "ADAPTIVE" else None)
        if self.mode == "ADAPTIVE" and self.film.object_id is None:
            self.film.allocate_first_pass()
        self.bands = self.first_pass_bands()
        self.render_seconds = 0.0
        self.finished_bands = 0
        self.work_items = len(self.bands)
        self.done = []  # the finished bands, in order of completion
        self.refined_pixels = 0
        # Pixels whose strata sample the lens: all of them under UNIFORM, else the
        # refinement's count.
        self.lens_pixels = self.film.pixel_count if self.lens and self.mode == "UNIFORM" else 0
        self.lens_mask = None  # which pixels those are, once refinement has chosen them
        self.cancelled = False

    def first_pass_bands(self):
        """The first pass's work items: bands of about band_pixels each (PoolRenderer cuts
        guided ones for its workers)."""
        return split_into_bands(self.scene.camera.region, self.band_pixels)

    @property
    def band_pixels(self):
        """Pixels of a full band: about chunk_rays camera rays (n x n a pixel under
        UNIFORM)."""
        per_pixel = self.n * self.n if self.mode == "UNIFORM" else 1
        return max(1, self.scene.settings.chunk_rays // per_pixel)

    @property
    def refinement_pixels(self):
        """Pixels of a full refinement item: about chunk_rays camera rays, n x n a pixel."""
        return max(1, int(self.scene.settings.chunk_rays) // (self.n * self.n))

    def render_band(self, band):
        """First pass of a band: centre rays, or every stratum under UNIFORM."""
        self.trace_band(band)()
        return band

    def trace_band(self, band):
        """Trace the first pass of a band and return the function that writes it into the
        film: a worker process traces, then writes only when the render still wants it."""
        pixels = self.film.band(band.y0, band.y1)
        if self.mode == "UNIFORM":
            return self._trace_strata(self.film.indices(pixels), lens=self.lens)
        px, py = region_pixel_centres(band.x0, band.y0, band.x1, band.y1)
        moving = None
        if self.slices is None:
            samples = trace_camera_samples(self.scene, self.accel, px, py, self.plan)
        else:
            samples, moving = self._trace_moving_centres(pixels, px, py)

        def write():
            self.film.add_stratum(pixels, samples)
            if self.mode == "ADAPTIVE":
                self.film.keep_first_pass(pixels, samples)
            if moving is not None:
                self.moving[pixels] = moving
        return write

    def _trace_moving_centres(self, pixels, px, py):
        """Centre rays of a moving scene, and (ADAPTIVE) which of them motion changes, else
        None. NONE: one sample at a hashed time in each pixel (motion blur as dithering).
        ADAPTIVE: the first pass at the shutter's middle, and the same rays at its start and
        end, which mark the pixels motion changes."""
        slices, film = self.slices, self.film
        if self.mode != "ADAPTIVE":
            times = stratified_times(self.scene.settings.seed, film.frame_pixel_ids(pixels), 1)
            return slices.trace(px, py, times, self.plan), None
        middle = slices.trace_at(slices.middle, px, py, self.plan)
        first = slices.trace_at(0, px, py, self.plan)
        last = slices.trace_at(slices.count - 1, px, py, self.plan)
        threshold = self.scene.settings.adaptive_threshold
        moving = (samples_differ(middle, first, threshold)
                  | samples_differ(middle, last, threshold)
                  | samples_differ(first, last, threshold))
        return middle, moving

    def refine(self, item):
        """Replace the first-pass samples of item.pixels with n x n jittered strata."""
        self.trace_refinement(item)()
        return item.band

    def trace_refinement(self, item):
        """Trace a refinement; return the function that writes it (the strata do not read
        the film, so the reset can wait for the write)."""
        write_strata = self._trace_strata(item.pixels, lens=item.lens,
                                          strata_depth=item.strata_depth)

        def write():
            self.film.reset(item.pixels)
            write_strata()
        return write

    def _trace_strata(self, pixels, lens=False, strata_depth=True):
        """Trace n x n jittered samples in each of `pixels` (film indices); return the
        function that adds them to the film stratum by stratum. With lens, each stratum's
        ray leaves its own stratified point of the aperture (and its depth is the pinhole
        ray's when strata_depth, else none)."""
        n, film = self.n, self.film
        x, y = film.pixel_corners(pixels)
        ids = film.frame_pixel_ids(pixels)
        seed = self.scene.settings.seed
        px, py, _ = jittered_positions(x, y, ids, n, seed)
        lens_rays = dict(lens=lens_positions(ids, n, seed), lens_depth=strata_depth) if lens else {}
        if self.slices is None:
            samples = trace_camera_samples(self.scene, self.accel, px, py, self.plan,
                                           **lens_rays)
        else:  # depth of field and motion blur: each stratum's lens point at its time
            samples = self.slices.trace(px, py, stratified_times(seed, ids, n * n), self.plan,
                                        **lens_rays)
        m = len(pixels)

        def write():
            for s in range(n * n):
                self.film.add_stratum(pixels, samples.take(slice(s * m, (s + 1) * m)))
        return write

    @property
    def local_choice(self):
        """Whether the refinements of a part of the frame can be chosen from that part alone
        (edges: neighbours only); depth of field grows by the widest circle of the frame and
        motion blur projects whole objects."""
        return not self.lens and self.moving is None

    def refinements(self, span=None):
        """Work items of the adaptive pass: the edge pixels of each band, in groups whose
        n x n strata make about chunk_rays rays. span: (first, end) band numbers to choose
        for alone (local_choice: worker processes share the choice), else every band."""
        film = self.film
        bands = self.bands if span is None else self.bands[span[0]:span[1]]
        edges = self.edges(bands)
        if self.moving is not None:
            shape = (film.height, film.width)
            edges |= dilate(self.moving.reshape(shape), 1).reshape(-1)
            edges |= swept_film_mask(self.slices, self.scene, film)
        if self.lens:
            defocus = self.defocused_pixels()
            self.lens_pixels = int(np.count_nonzero(defocus))
            self.lens_mask = defocus
            self.refined_pixels = int(np.count_nonzero(edges | defocus))
        else:
            self.refined_pixels = int(edges.sum())
        group = self.refinement_pixels
        items = []
        for band in bands:
            rows = film.band(band.y0, band.y1)
            for mask, lens, depth in self._refinement_groups(edges[rows], rows):
                flagged = np.flatnonzero(mask) + rows.start
                items += [Refinement(band, flagged[i:i + group], lens, depth)
                          for i in range(0, len(flagged), group)]
        # Largest first, so the threads finish together (a band's last, small group would
        # otherwise run alone at the end).
        items.sort(key=lambda item: -len(item.pixels))
        return items

    def edges(self, bands):
        """The first pass's edge pixels in the rows of `bands` (consecutive), False
        elsewhere. edge_pixels compares neighbours only, so reading one row more on each
        side gives the whole frame's edges there."""
        film = self.film
        edges = np.zeros(film.pixel_count, bool)
        if self.mode != "ADAPTIVE" or not bands:
            return edges
        w, oy = film.width, film.region[1]
        lo, hi = bands[0].y0 - oy, bands[-1].y1 - oy
        a, b = max(0, lo - 1), min(film.height, hi + 1)
        part = slice(a * w, b * w)
        found = edge_pixels(w, b - a, film.rgb_sum[:, part], film.object_id[part],
                            film.depth[part], film.normal[:, part],
                            self.scene.settings.adaptive_threshold,
                            material=None if film.material is None else film.material[part],
                            count=film.count[part])
        edges[lo * w:hi * w] = found[(lo - a) * w:(hi - a) * w]
        return edges

    def _refinement_groups(self, edge, rows):
        """(pixels of a band, lens, strata_depth) of each kind of refinement. In-focus edges
        keep pinhole strata: their pixels stay the pinhole render's. Blurred pixels sample
        the lens; their depth is what the pinhole render's is: the strata's at an edge, the
        centre ray's elsewhere."""
        if not self.lens:
            return ((edge, False, True),)
        blur = self.lens_mask[rows]
        return ((edge & ~blur, False, True), (blur & edge, True, True),
                (blur & ~edge, True, False))

    def defocused_pixels(self):
        """Film pixels whose first-pass (pinhole) depth blurs into a circle of confusion
        wider than DEFOCUS_PIXELS, grown by half the widest circle (rounded up), so the
        in-focus pixels a blurred foreground spreads over are refined too. A miss is the
        background at infinity; a uniform world blurs into itself, so only an environment
        image's background counts there."""
        film, camera = self.film, self.scene.camera
        coc = circle_of_confusion_pixels(camera, film.depth)
        if self.scene.environment is None:
            coc[~np.isfinite(film.depth)] = 0.0
        widest = float(max(film.width, film.height))
        # An orthographic lens blurs the background without bound: the whole frame.
        coc = np.nan_to_num(coc, nan=0.0, posinf=2.0 * widest)
        blurred = coc > DEFOCUS_PIXELS
        if not blurred.any():
            return blurred
        grow = int(np.ceil(0.5 * coc[blurred].max()))
        grow = min(grow, int(widest))
        return dilate(blurred.reshape(film.height, film.width), grow).reshape(-1)

    def run(self, on_band=None, should_stop=None):
        """Trace every band, then (ADAPTIVE) refine the edges; call on_band(band) on the
        calling thread each time a band's pixels change. Stops early, keeping what is done,
        when should_stop() returns True."""
        return self.trace_passes(on_band, should_stop)

    def trace_passes(self, on_band, should_stop):
        """run() on this process's threads; PoolRenderer and ClusterRenderer trace
        elsewhere (a wrapper of run(), as the Esc tests install, serves them all)."""
        threads = thread_count(self.scene.settings.threads)
        with ThreadPoolExecutor(max_workers=threads, thread_name_prefix="lumina") as pool:
            def run_pass(items):
                work = self.render_band if items is self.bands else self.refine
                self._run_pass(pool, threads, work, items, range(len(items)),
                               self.finisher(items, on_band), should_stop)
            return self.run_passes(run_pass)

    def run_passes(self, run_pass):
        """The first pass over every band, then (when refining and not cancelled) the
        refinements chosen from its film; run_pass(items) traces a list of work items
        (threads here, worker processes or a cluster in subclasses)."""
        start = time.perf_counter()
        run_pass(self.bands)
        if self.refines and not self.cancelled:
            items = self.refinements()
            self.work_items += len(items)
            run_pass(items)
        self.render_seconds = time.perf_counter() - start
        return self.film

    def finisher(self, items, on_band):
        """What runs when items[number] (bands, or refinements) is in the film: count it,
        remember a first-pass band, show it."""
        def finished(number):
            item = items[number]
            band = item if isinstance(item, Band) else item.band
            self.finished_bands += 1
            if band is item:
                self.done.append(band)
            if on_band is not None:
                on_band(band)
        return finished

    def _run_pass(self, pool, threads, work, items, numbers, finished, should_stop):
        """work(items[n]) on the thread pool for each n of `numbers`, in order, at most
        `threads` at a time; finished(n) on this thread as each completes."""
        pending = deque(numbers)
        in_flight = {}
        while pending or in_flight:
            if should_stop is not None and should_stop():
                self.cancelled = True
                pending.clear()
            while pending and len(in_flight) < threads:
                number = pending.popleft()
                in_flight[pool.submit(work, items[number])] = number
            if not in_flight:
                break
            done, _ = wait(in_flight, timeout=0.1, return_when=FIRST_COMPLETED)
            for future in done:
                future.result()
                finished(in_flight.pop(future))

    @property
    def progress(self):
        return self.finished_bands / max(1, self.work_items)


def render_scene(scene, **kwargs):
    """Render a SceneData to a Film (what the tests and the benchmark call)."""
    renderer = BandRenderer(scene, **kwargs)
    renderer.run()
    return renderer
