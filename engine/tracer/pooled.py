"""PoolRenderer: a BandRenderer whose bands and refinements worker processes trace
(tracer/workers.py), into a film in shared memory.

This process only schedules: it holds no BVH (build_tracing's plan_only), chooses the
refinements from the shared film, and shows each band as a worker finishes writing it. The
items are the BandRenderer's own, traced by the same functions and written in the same
order per pixel, so the image is the threads' bit for bit, for any worker count or band
size. When a worker is lost the render goes on with threads here (BandRenderer's pass
loop), after a report.
"""

import time
import traceback
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from .accel import RayStats
from .bands import (
    Band,
    BandRenderer,
    Refinement,
    build_tracing,
    effective_mode,
    guided_bands,
    guided_refinements,
    thread_count,
)
from .overlapped import BandCosts, OverlappedWork
from .shared import pack
from .workers import EarlyChoice, WorkerLost, WorkNumbers, chosen

# Spans of rows per worker whose refinements are chosen as the first pass goes
# (EarlyChoice): the last span's choice is all that waits for the pass's end.
CHOICE_SPANS = 4
# Whether a span's refinements start as soon as it and its neighbours are chosen (one
# dispatch, tracer/overlapped.py) when the choice is local; False: after the whole first
# pass (the A / B of scripts/bench_workers.py).
OVERLAP_PASSES = True


def corners(band):
    """A band as the (x0, y0, x1, y1) a message carries (dataclasses.astuple deep-copies
    each field: 15 us a band against 0.1 us, for every item sent)."""
    return band.x0, band.y0, band.x1, band.y1


def row_spans(bands, count):
    """(first, end) band numbers cutting `bands` into `count` runs of about equal rows:
    each worker chooses the refinements of one (BandRenderer.refinements' span)."""
    rows = np.cumsum([band.y1 - band.y0 for band in bands])
    ends = [int(np.searchsorted(rows, rows[-1] * (i + 1) / count)) + 1 for i in range(count)]
    ends[-1] = len(bands)
    starts = [0] + ends[:-1]
    return [(a, max(a, b)) for a, b in zip(starts, ends)]


class PooledRays:
    """Where a renderer's statistics are read (renderer.accel.stats): the rays each worker
    counted in this render, and those of this process's threads after a fall back. No
    reference back to the renderer: a cycle would keep it, its report function and the
    RenderEngine that function reports to alive past Blender's render."""

    def __init__(self, pool):
        self.pool = pool
        self.local = None  # the fall back's BandRenderer

    @property
    def stats(self):
        stats = RayStats()
        counts = [w.rays for w in self.pool.workers]
        if self.local is not None:
            counts.append(self.local.accel.stats.rays)
        for rays in counts:
            for kind, count in rays.items():
                stats.add(kind, count, 0.0)
        return stats


class PoolRenderer(BandRenderer):
    """Renders a SceneData with the workers of `pool`; report(message) is told of a worker
    lost (the render then finishes on threads)."""

    def __init__(self, scene, pool, report=None):
        start = time.perf_counter()
        mode, n = effective_mode(scene.settings)
        self.pool = pool  # before the BandRenderer's first_pass_bands
        super().__init__(scene, tracing=build_tracing(scene, mode, n, plan_only=True))
        self.report = report if report is not None else print
        self.local = None  # the BandRenderer of this process's threads, after a fall back
        self.choice = None  # the first pass's EarlyChoice, complete, when it had one
        self.accel = PooledRays(pool)
        share, self.film, self.moving = pool.share_film(pack((self.film, self.moving)))
        try:
            pool.load(scene, share)
        except WorkerLost as lost:
            self._fall_back(lost)
        finally:
            share.unlink()  # the workers map it (or are gone): no name left behind
        self.build_seconds = time.perf_counter() - start

    def first_pass_bands(self):
        """Guided bands for 2+ workers (one worker has no tail to share)."""
        if self.pool.count == 1:
            return super().first_pass_bands()
        return guided_bands(self.scene.camera.region, self.band_pixels, self.pool.count)

    @property
    def worker_cpu_seconds(self):
        """CPU seconds the workers spent on this render (for the serial-fraction bench)."""
        return sum(w.cpu for w in self.pool.workers)

    def trace_passes(self, on_band, should_stop):
        try:
            choice = self.early_choice() if OVERLAP_PASSES and self.local is None else None
            if choice is not None:
                start = time.perf_counter()
                self._overlapped(choice, on_band, should_stop)
                self.render_seconds = time.perf_counter() - start
                return self.film
            return self.run_passes(lambda items: self._pass(items, on_band, should_stop))
        finally:
            # The report function holds the RenderEngine: a renderer kept after its render
            # (statistics, tests) must not keep Blender's engine alive past its RNA.
            self.report = print

    def refinements(self):
        """The refinements a worker chooses from the shared film (the same function on the
        same film: the same items); this process's own choice after a fall back."""
        if self.local is not None:
            return super().refinements()
        if self.choice is not None:  # chosen while the first pass was traced
            items, self.refined_pixels, self.lens_pixels = self.choice.result(
                self.pool.timeline)
        else:
            try:
                items, self.refined_pixels, self.lens_pixels = self.pool.refinements(
                    [corners(band) for band in self.bands])
            except WorkerLost as lost:
                self._fall_back(lost)
                return super().refinements()
        items = [Refinement(self.bands[n], pixels, lens, depth)
                 for n, pixels, lens, depth in items]
        items.sort(key=lambda item: -len(item.pixels))  # largest first, over every span
        if self.pool.count == 1:
            return items
        return guided_refinements(items, self.pool.count, max(1, self.refinement_pixels // 8),
                                  BandCosts(self.bands, self.pool.timeline).pixel)

    def early_choice(self):
        """An EarlyChoice for the first pass when the refinements' choice is local: spans
        of CHOICE_SPANS x workers parts of the rows, so the last, chosen after the pass,
        is a small share of the choice; else None (one chooser after the pass)."""
        if not (self.refines and self.local_choice):
            return None
        spans = row_spans(self.bands, CHOICE_SPANS * self.pool.count)
        return EarlyChoice([corners(band) for band in self.bands], spans)

    def _overlapped(self, choice, on_band, should_stop):
        """Both passes in one dispatch (tracer/overlapped.py): a span's refinements start
        once it and its neighbours are chosen."""
        work = OverlappedWork(self.bands, choice.spans, self.pool.count,
                              max(1, self.refinement_pixels // 8), self.pool.timeline)
        choice.release = work.release
        shown = self.finisher(work.items, on_band)

        def finished(number):
            work.shown.add(number)
            self.work_items = work.planned(choice)
            shown(number)
        try:
            self.cancelled = self.pool.dispatch(work, self._messages(work.items), finished,
                                                should_stop, choice)
            self.choice = choice
            if not self.cancelled:
                _, self.refined_pixels, self.lens_pixels = choice.result(self.pool.timeline)
            else:  # the spans chosen before Esc
                _, self.refined_pixels, self.lens_pixels = chosen(choice.replies.values())
                self.work_items = work.planned(choice)
        except WorkerLost as lost:
            self._fall_back(lost)
            for number in work.unshown(lost.items):
                finished(number)
            self._finish_overlapped(work, choice, lost.items, on_band, should_stop)

    def _finish_overlapped(self, work, choice, lost, on_band, should_stop):
        """The rest of an overlapped render on threads, after the items `lost` (numbers)
        were lost with a worker: the bands not written, then every refinement not written
        (those no worker chose chosen here)."""
        self._redo(self.bands, [n for n in lost if n < work.band_count])
        threads = thread_count(self.scene.settings.threads)
        self.local.bands = self.bands  # the spans' band numbers are the pool's

        def choose(span):
            items = self.local.refinements(span)
            return items, self.local.refined_pixels, self.local.lens_pixels
        with ThreadPoolExecutor(max_workers=threads, thread_name_prefix="lumina") as pool:
            self._run_pass(pool, threads, self.local.render_band, work.items,
                           work.missing_bands(lost), self.finisher(work.items, on_band),
                           should_stop)
            if self.cancelled:
                return
            items, self.refined_pixels, self.lens_pixels = work.missing_refinements(
                lost, choice, choose)
            self.work_items = len(work.items) + len(items)
            self._run_pass(pool, threads, self.local.refine, items, range(len(items)),
                           self.finisher(items, on_band), should_stop)

    def _pass(self, items, on_band, should_stop):
        finished = self.finisher(items, on_band)
        numbers = WorkNumbers(range(len(items)), int(items is not self.bands))
        if self.local is None:
            choice = self.early_choice() if items is self.bands else None
            try:
                self.cancelled = self.pool.dispatch(numbers, self._messages(items), finished,
                                                    should_stop, choice)
                self.choice = choice
                return
            except WorkerLost as lost:
                self._fall_back(lost)
                numbers.extendleft(reversed(self._redo(items, lost.items)))
        work = self.local.render_band if items is self.bands else self.local.refine
        threads = thread_count(self.scene.settings.threads)
        with ThreadPoolExecutor(max_workers=threads, thread_name_prefix="lumina") as pool:
            self._run_pass(pool, threads, work, items, numbers, finished, should_stop)

    def _messages(self, items):
        """number -> the message that sends items[number] (a Band or a Refinement)."""
        def message(number):
            item = items[number]
            if isinstance(item, Band):
                return ("band", number, corners(item))
            return ("refine", number, corners(item.band), item.pixels, item.lens,
                    item.strata_depth)
        return message

    def _redo(self, items, numbers):
        """The items a lost worker held, unwritten again: a first-pass band it may have
        half added is cleared (its nearest depth is the same sample's: kept), a refinement
        clears its pixels itself."""
        numbers = sorted(set(numbers))
        if items is self.bands:
            for number in numbers:
                band = items[number]
                self.film.reset(self.film.band(band.y0, band.y1))
        return numbers

    def _fall_back(self, lost):
        """Report the lost worker, end the pool and build this process's BVH."""
        print(f"Lumina: {lost}")
        self.report(f"{str(lost).splitlines()[0]}; the render goes on with threads in this "
                    "process")
        self.pool.close()
        try:
            self.local = BandRenderer(self.scene, film=self.film)
        except Exception:
            traceback.print_exc()
            raise
        self.local.moving = self.moving
        self.accel.local = self.local
