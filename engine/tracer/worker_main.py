"""The inside of a worker process (tracer/workers.py starts them): a loop that maps the
scene and the film from shared memory, keeps the BVH while the geometry is unchanged, and
traces the work items it is sent.

A worker imports only this tracer package (under the name the bootstrap gives it), numpy
and embreex. It exits when its connection closes or its parent process goes away.

Messages in (tuples): ("load", scene spec, scene key, tracing key, film spec);
("band", number, band) and ("refine", number, band, pixels, lens, strata_depth), a band
as (x0, y0, x1, y1); ("refinements", bands, span or None); ("write", next item or None) /
("drop", next item or None), the answer to "traced"; ("stop",). Messages out: ("ready",
build seconds, built, slices, cpu seconds at the start), ("refinements", items, refined
pixels, lens pixels, cpu seconds), ("traced", number), ("written", number, rays, cpu
seconds, the item's cpu seconds, its busy wall seconds), ("error", text).
"""

import os
import threading
import time
import traceback

from .bands import Band, BandRenderer, Refinement, build_tracing, effective_mode
from .shared import close_when_unused, open_shared

# How often a worker checks that its parent still runs (seconds).
PARENT_POLL = 0.25


def watch_parent(parent):
    """Exit the process when the parent that started it is gone (it was killed or
    crashed): the worker is then an orphan whose ppid changed."""
    def watch():
        while os.getppid() == parent:
            time.sleep(PARENT_POLL)
        os._exit(0)
    threading.Thread(target=watch, name="lumina-parent-watch", daemon=True).start()


class WorkerState:
    """What a worker keeps between messages: the scene (and its segment), the Tracing
    (BVH) and the key of the geometry it was built for, the render's BandRenderer."""

    def __init__(self):
        self.scene = self.scene_key = None
        self.tracing = self.tracing_key = None
        self.renderer = None
        self.segments = []  # segments to unmap once nothing views them
        self.scene_segment = self.film_segment = None

    def load(self, scene_spec, scene_key, tracing_key, film_spec):
        cpu = time.process_time()
        self.renderer = None
        if scene_key != self.scene_key:
            self.segments.append(self.scene_segment)
            self.scene_segment, self.scene = open_shared(scene_spec)
            self.scene_key = scene_key
        start = time.perf_counter()
        built = tracing_key != self.tracing_key
        scene = self.scene
        mode, n = effective_mode(scene.settings)
        if built:
            self.tracing = None  # free the old BVH before building the next
            self.tracing = build_tracing(scene, mode, n)
            self.tracing_key = tracing_key
        film, moving = self.film(film_spec)
        self.renderer = BandRenderer(scene, tracing=self.tracing, film=film)
        self.renderer.moving = moving
        self.renderer.accel.stats.rays.clear()
        self.segments = close_when_unused([s for s in self.segments if s is not None])
        slices = self.tracing.slices
        return ("ready", time.perf_counter() - start, built,
                None if slices is None else (slices.count, slices.capped), cpu)

    def film(self, spec):
        """The render's Film and mask from their segment: the one this worker maps when
        the scheduler reused it (its name is gone once every worker mapped it)."""
        segment = self.film_segment
        if segment is not None and segment.name == spec[0]:
            return open_shared(spec, writable=True, segment=segment)[1]
        self.segments.append(segment)
        self.film_segment, film = open_shared(spec, writable=True)
        return film

    def refinements(self, bands, span=None):
        """The adaptive pass's items, chosen from the shared film here rather than in
        Blender's process (edge detection is the scheduler's largest serial step), grouped
        by the scheduler's bands (those of `span` alone: every worker chooses for its part),
        as (band number, pixels, lens, strata_depth) and the renderer's pixel counts."""
        cpu = time.process_time()
        renderer = self.renderer
        renderer.bands = [Band(*band) for band in bands]
        number = {id(band): n for n, band in enumerate(renderer.bands)}
        items = [(number[id(i.band)], i.pixels, i.lens, i.strata_depth)
                 for i in renderer.refinements(span)]
        return ("refinements", items, renderer.refined_pixels, renderer.lens_pixels,
                time.process_time() - cpu)

    def trace(self, kind, number, *item):
        renderer = self.renderer
        if kind == "band":
            return renderer.trace_band(Band(*item[0]))
        band, pixels, lens, strata_depth = item
        return renderer.trace_refinement(Refinement(Band(*band), pixels, lens, strata_depth))


def serve(conn):
    """Answer messages until the connection closes or "stop" comes."""
    state = WorkerState()
    following = None
    while True:
        try:
            message = following if following is not None else conn.recv()
            following = None
            if message[0] == "stop":
                return
            if message[0] == "load":
                conn.send(state.load(*message[1:]))
            elif message[0] == "refinements":
                conn.send(state.refinements(*message[1:]))
            else:
                following = work(conn, state, message)
        except (EOFError, OSError):
            return
        except Exception:  # the scheduler reports it and renders the rest itself
            try:
                conn.send(("error", traceback.format_exc()))
            except OSError:
                return


def work(conn, state, message):
    """Trace one item, ask whether to write it (a cancelled render says drop), write it;
    return the next item the answer carried, or None."""
    kind, number, *item = message
    cpu, start = time.process_time(), time.perf_counter()
    write = state.trace(kind, number, *item)
    traced = time.perf_counter() - start
    conn.send(("traced", number))
    decision, following = conn.recv()
    if decision == "write":
        start = time.perf_counter()
        write()
        busy = traced + time.perf_counter() - start  # the round trip is not the item's
        now = time.process_time()
        conn.send(("written", number, dict(state.renderer.accel.stats.rays), now,
                   now - cpu, busy))
    return following


def worker_main(address, authkey, parent):
    """The worker's entry point (tracer/workers.py BOOTSTRAP calls it)."""
    from multiprocessing.connection import Client

    watch_parent(parent)
    conn = Client(address, authkey=authkey)
    conn.send(("hello", os.getpid()))
    serve(conn)
