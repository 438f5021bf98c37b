"""The inside of a worker process (tracer/workers.py starts them): a loop that maps the
scene and the film from shared memory, keeps the BVH while the geometry is unchanged, and
traces the work items it is sent.

A worker imports only this tracer package (under the name the bootstrap gives it), numpy
and embreex. It exits when its connection closes or its parent process goes away.

Messages in (tuples): ("load", scene spec, scene key, tracing key, film spec);
("band", number, band) and ("refine", number, band, pixels, lens, strata_depth), a band
as (x0, y0, x1, y1), queued: the scheduler keeps two in each worker so the next is there
when one is written; ("refinements", bands, span or None, ahead): ahead, taken before the
work items queued behind the last other message (the choice is what releases the next
refinements; its rows are written already); ("cancel",): drop every item
not yet written; ("stop",). Messages out: ("ready", build seconds, built, slices, cpu
seconds at the start, (items traced and dropped, items dropped untraced) since the last
load), ("refinements", items, refined pixels, lens pixels, cpu seconds), ("written",
number, rays, cpu seconds, the item's cpu seconds, its busy wall seconds, items queued
behind it, when its trace began: perf_counter, one clock for the machine), ("cancelled",)
once no item of the render will be written, ("error", text).
"""

import os
import threading
import time
import traceback
from collections import deque

from .bands import Band, BandRenderer, Refinement, build_tracing, effective_mode
from .shared import close_when_unused, open_shared

# How often a worker checks that its parent still runs (seconds).
PARENT_POLL = 0.25
# The messages that are work items (a choice sent ahead goes before those queued).
WORK = ("band", "refine")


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
        # Items of cancelled renders since the last load: traced and dropped, and
        # dropped untraced (queued behind the cancel).
        self.dropped = self.skipped = 0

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
        dropped, self.dropped, self.skipped = (self.dropped, self.skipped), 0, 0
        return ("ready", time.perf_counter() - start, built,
                None if slices is None else (slices.count, slices.capped), cpu, dropped)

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


class Inbox:
    """The connection's messages, received on a thread of their own so that a cancel is
    answered while an item traces (the scheduler keeps two items queued per worker and
    must know at once which of them were written). `lock` orders every write into the film
    and every send: a cancel answered under it comes after the last "written" and before
    any write it stops."""

    def __init__(self, conn):
        self.conn = conn
        self.lock = threading.Lock()
        self.cancelled = False  # set by a cancel, cleared where its marker is taken
        self.messages = deque()
        self.arrived = threading.Condition()
        threading.Thread(target=self.listen, name="lumina-inbox", daemon=True).start()

    def put(self, message):
        """Queue a message; a choice sent `ahead` goes before the work items queued after
        the last other message (never before a cancel or a load: those order renders)."""
        with self.arrived:
            at = len(self.messages)
            if message[0] == "refinements" and message[-1]:
                while at and self.messages[at - 1][0] in WORK:
                    at -= 1
            self.messages.insert(at, message)
            self.arrived.notify()

    def get(self):
        with self.arrived:
            while not self.messages:
                self.arrived.wait()
            return self.messages.popleft()

    def queued(self):
        """Work items queued (choices and control messages are not items)."""
        return sum(1 for message in self.messages if message[0] in WORK)

    def listen(self):
        while True:
            try:
                message = self.conn.recv()
            except (EOFError, OSError):  # the pool closed the connection
                os._exit(0)
            if message[0] == "stop":  # nothing to finish: the film is the scheduler's
                os._exit(0)
            if message[0] == "cancel":
                with self.lock:
                    self.cancelled = True
                    self.conn.send(("cancelled",))
            self.put(message)

    def send(self, message, unless_cancelled=False):
        """Send under the lock; unless_cancelled: not if a cancel came meanwhile (it was
        answered: the scheduler no longer reads this render's replies)."""
        with self.lock:
            if not (unless_cancelled and self.cancelled):
                self.conn.send(message)


def serve(conn):
    """Answer messages until the connection closes or "stop" comes."""
    inbox, state = Inbox(conn), WorkerState()
    while True:
        message = inbox.get()
        try:
            if message[0] == "cancel":  # what follows is the next render's
                with inbox.lock:
                    inbox.cancelled = False
            elif message[0] == "load":
                inbox.send(state.load(*message[1:]))
            elif inbox.cancelled:
                state.skipped += message[0] != "refinements"  # queued behind a cancel
            elif message[0] == "refinements":
                inbox.send(state.refinements(*message[1:3]), unless_cancelled=True)
            else:
                work(inbox, state, message)
        except Exception:  # the scheduler reports it and renders the rest itself
            inbox.send(("error", traceback.format_exc()))


def work(inbox, state, message):
    """Trace one item, then write it unless the render was cancelled meanwhile (the write
    and the cancel's answer take the same lock: a cancelled render never sees a late
    write)."""
    kind, number, *item = message
    cpu, start = time.process_time(), time.perf_counter()
    write = state.trace(kind, number, *item)
    with inbox.lock:
        if inbox.cancelled:
            state.dropped += 1
            return
        write()
        now = time.process_time()
        inbox.conn.send(("written", number, dict(state.renderer.accel.stats.rays), now,
                         now - cpu, time.perf_counter() - start, inbox.queued(),
                         start))


def worker_main(address, authkey, parent):
    """The worker's entry point (tracer/workers.py BOOTSTRAP calls it)."""
    from multiprocessing.connection import Client

    watch_parent(parent)
    conn = Client(address, authkey=authkey)
    conn.send(("hello", os.getpid()))
    serve(conn)
