"""Worker processes: a persistent pool that traces bands and refinements with no shared GIL.

Threads share one interpreter, so the numpy calls that shade rays queue for its lock; worker
processes do not (docs/workers.md). The pool is started once per session and kept between
renders (WorkerPool, `worker_pool`). Each worker is a fresh Python (sys.executable: inside
Blender its own Python) started with subprocess, never a fork of Blender, that imports only
this package under a name of its own (BOOTSTRAP) and talks over a
multiprocessing.connection with an authentication key.

Per render the scheduling process (Blender's) keeps a BandRenderer without a BVH
(PoolRenderer): the film lives in shared memory, the workers write each finished item into
it and Blender reads it to show the band. The scene's arrays are copied into one shared
segment per export, and only when its content changed (a digest of it); a worker keeps its
BVH while the geometry's digest is the same (F12 after F12, animation frames that only
move the camera or change materials).

Each worker holds two items (the one it traces and the next, queued), so it never waits
for this process between items. A cancel is answered at once by a thread of the worker's
own, under the lock its writes take: a cancelled render never sees a late write, and what
the worker had queued is dropped untraced. A worker that dies or fails ends the pool: the
items it had are traced again by threads in this process, after a report.
"""

import atexit
import copy
import json
import os
import subprocess
import sys
import threading
import time
import weakref
from collections import deque
from dataclasses import dataclass
from multiprocessing.connection import Listener, wait
from pathlib import Path

from .shared import SharedArrays, array_layout, close_when_unused, pack

TRACER_DIR = Path(__file__).resolve().parent
# Seconds every worker gets to start and connect (a cold start under load is slow).
START_TIMEOUT = 30.0
# Seconds between checks of should_stop while items are in flight.
POLL = 0.02
# Items a worker holds at once (the one it traces and the next, queued): it never waits
# for this process between two items (a round trip that idled 5-10 % of small scenes).
DEPTH = 2
# Items whose trace and write take more CPU seconds than this, on average, go one at a
# time: the round trip is then a fraction of a percent, and an item committed to a busy
# worker early could leave the other idle at the end of the pass (deep glass's items take
# 1-5 s).
PIPELINE_SECONDS = 0.25
# Whether a span's refinement choice goes before the items its worker has queued (it
# releases the span's refinements; its rows are written): else after them (measured by
# setting it False: docs/benchmarks.md "Issue 17: where two workers' extra CPU goes").
CHOICE_AHEAD = True
# Name the tracer package is imported under in a worker.
WORKER_PACKAGE = "lumina_tracer"

# A worker's first words: the parent's sys.path (Blender's extension wheels live on it),
# then the tracer package imported from its folder without its parents (no bpy, no add-on).
BOOTSTRAP = f"""
import importlib.util, json, sys
hello = json.loads(sys.stdin.readline())
sys.path[:0] = [p for p in hello["path"] if p and p not in sys.path]
spec = importlib.util.spec_from_file_location(
    {WORKER_PACKAGE!r}, hello["tracer"] + "/__init__.py",
    submodule_search_locations=[hello["tracer"]])
package = importlib.util.module_from_spec(spec)
sys.modules[{WORKER_PACKAGE!r}] = package
spec.loader.exec_module(package)
from {WORKER_PACKAGE}.worker_main import worker_main
worker_main(hello["address"], bytes.fromhex(hello["authkey"]), hello["parent"])
"""

# SceneData fields a BVH does not depend on: a change of only these keeps the workers' BVH.
NOT_GEOMETRY = ("camera", "settings", "materials", "textures", "lights", "world_color",
                "environment", "world_camera", "object_names")


# A worker is one core's worth of work: the BLAS and OpenMP libraries numpy links start a
# thread per core otherwise, and N workers x N spinning threads oversubscribe the cores.
SINGLE_THREADED = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def worker_environment():
    """This process's environment with the numeric libraries held to one thread."""
    env = dict(os.environ)
    env.update({name: "1" for name in SINGLE_THREADED})
    return env


class WorkerLost(RuntimeError):
    """A worker process died or failed during a render; `items` are what it had."""

    def __init__(self, message, items=()):
        super().__init__(message)
        self.items = list(items)


def scene_keys(scene):
    """(packed scene, key of the whole scene, key of what its BVH depends on). A moving
    scene's time slices place geometry and camera at the shutter's times from its
    settings: its BVHs depend on everything."""
    packed, memo = pack(scene), {}
    key = packed.digest(memo)
    if scene.motion is not None and scene.motion.moves():
        return packed, key, key
    geometry = copy.copy(scene)
    for name in NOT_GEOMETRY:
        setattr(geometry, name, None)
    return packed, key, pack(geometry).digest(memo)


@dataclass
class ItemTime:
    """One item as the pool saw it: its stage (0 a band, 1 a refinement), the worker
    (index in the pool), when this process sent it and heard it written (perf_counter), and
    the worker's CPU and busy (trace + write) seconds for it, and how many messages were
    queued in the worker when it wrote it (the next item, when the pipeline is full)."""

    stage: int
    worker: int
    number: int
    sent: float
    depth: int  # the items its worker held once it was sent (2: queued behind one)
    written: float
    cpu: float
    busy: float
    queued: int = 0
    began: float = 0.0  # when the worker began tracing it (perf_counter: one clock a machine)


@dataclass
class PassTime:
    """One dispatch: when it started and ended (perf_counter) and the CPU seconds of this
    process's dispatching thread (sends, receives, finished(): the film's on_band)."""

    start: float
    end: float = 0.0
    cpu: float = 0.0


class Timeline:
    """What a render's dispatches measured (scripts/bench_workers.py's serial-part table):
    items, passes, and the refinement choice's wall and workers' CPU seconds."""

    def __init__(self):
        self.items, self.passes = [], []
        self.choice_wall = self.choice_cpu = 0.0
        self.choice_serial = 0.0  # the choice's CPU seconds no item overlapped
        self.choosers = 0  # how many workers (or spans) shared the choice
        self.choices_early = 0  # spans chosen before the first pass ended (EarlyChoice)
        self.held = 0  # the most items one worker held at once (sent, not yet written)
        self.cpu_sums = {}  # stage -> [CPU seconds of its written items, how many]
        # Items of the last cancelled render the workers dropped: (traced, untraced).
        self.dropped = (0, 0)


def chosen(replies):
    """The workers' "refinements" replies as one choice: ([(band number, pixels, lens,
    strata_depth)], refined pixels, lens pixels)."""
    return ([item for reply in replies for item in reply[1]],
            sum(reply[2] for reply in replies), sum(reply[3] for reply in replies))


class EarlyChoice:
    """The refinement choice overlapped with the first pass, when a part of the frame's
    choice reads that part alone (BandRenderer.local_choice): the bands are cut into spans
    ((first, end) band numbers), and a span goes to a worker as soon as its bands and the
    band on each side are written (edges read one row across each border). The
    refinements still start after the whole first pass (they change the rows a
    neighbouring span's choice reads), but wait only for the last spans' choice."""

    def __init__(self, bands, spans):
        self.bands = bands  # (x0, y0, x1, y1) each
        self.spans = [span for span in spans if span[1] > span[0]]
        self.written = [False] * len(bands)
        self.unsent = list(range(len(self.spans)))
        self.replies = {}  # span index -> the worker's "refinements" reply
        self.sent = {}  # conn -> deque of span indices it was sent, in order
        self.last_band = None  # when the pass's last band was written (perf_counter)
        # release(span, reply): a span's "refinements" reply, called once the span and its
        # neighbours are chosen (their choices read no pixel it refines any longer); None:
        # the refinements wait for the whole first pass.
        self.release = None
        self.released = [False] * len(self.spans)

    def ready(self):
        """Span indices whose bands and neighbours are written, now marked sent."""
        out = [s for s in self.unsent
               if all(self.written[max(0, self.spans[s][0] - 1):self.spans[s][1] + 1])]
        self.unsent = [s for s in self.unsent if s not in out]
        return out

    def releasable(self):
        """Span indices chosen with both neighbours chosen, not released yet (now marked):
        a refinement resets its pixels, and the choice of the span next to it reads the
        row along their border."""
        chosen = [s in self.replies for s in range(len(self.spans))]
        out = [s for s in range(len(self.spans)) if not self.released[s]
               and all(chosen[max(0, s - 1):s + 2])]
        for s in out:
            self.released[s] = True
        return out

    def result(self, timeline):
        """chosen() of every span in frame order; the timeline's choice figures: its wall
        and serial CPU are what ran after the last band was written."""
        replies = [self.replies[s] for s in range(len(self.spans))]
        late = [reply for reply in replies if reply[5] > self.last_band]
        timeline.choice_cpu = sum(reply[4] for reply in replies)
        timeline.choice_serial = sum(reply[4] for reply in late)
        timeline.choice_wall = max([reply[5] for reply in late], default=self.last_band) \
            - self.last_band
        timeline.choosers = len(replies)
        timeline.choices_early = len(replies) - len(late)
        return chosen(replies)


class WorkNumbers(deque):
    """The item numbers a dispatch sends, in order, and their stage (0 bands, 1
    refinements: what the pipelining depth is judged by)."""

    def __init__(self, numbers, stage):
        super().__init__(numbers)
        self.stage = stage


class Worker:
    def __init__(self, index, process, conn):
        self.index, self.process, self.conn = index, process, conn
        self.rays = {}  # rays of the current render, as the worker last counted them
        self.cpu_start = self.cpu = 0.0


def in_flight(held):
    """The item numbers a dispatch's workers hold (sent, not yet written)."""
    return [n for numbers in held.values() for n in numbers]


def accept_workers(listener, count, processes, timeout):
    """The connections of `count` started workers, keyed by pid; RuntimeError naming what
    went wrong when one exits or they take longer than timeout."""
    conns, errors = {}, []

    def accept():
        try:
            while len(conns) < count:
                conn = listener.accept()
                conns[conn.recv()[1]] = conn
        except Exception as error:  # reported below
            errors.append(error)
    thread = threading.Thread(target=accept, name="lumina-accept", daemon=True)
    thread.start()
    deadline = time.monotonic() + timeout
    while thread.is_alive() and time.monotonic() < deadline:
        exited = [p for p in processes if p.poll() is not None]
        if exited:
            raise RuntimeError(f"a worker process exited with code {exited[0].returncode} "
                               "while starting (its error is in the console)")
        thread.join(0.02)
    if thread.is_alive() or errors:
        raise RuntimeError(f"{count - len(conns)} worker process(es) did not connect within "
                           f"{timeout:.0f} s" + (f" ({errors[0]})" if errors else ""))
    return conns


class WorkerPool:
    """`count` worker processes, the scene they hold and the shared films still mapped."""

    def __init__(self, count, timeout=START_TIMEOUT):
        start = time.perf_counter()
        self.count = int(count)
        authkey = os.urandom(32)
        self.listener = Listener(authkey=authkey)
        hello = json.dumps({"path": sys.path, "tracer": str(TRACER_DIR), "parent": os.getpid(),
                            "address": self.listener.address, "authkey": authkey.hex()})
        # Their own session: Ctrl+C in Blender's terminal is Blender's, not the workers'.
        detach = ({"creationflags": subprocess.CREATE_NEW_PROCESS_GROUP} if os.name == "nt"
                  else {"start_new_session": True})
        processes = []
        try:
            for _ in range(self.count):
                process = subprocess.Popen([sys.executable, "-c", BOOTSTRAP],
                                           stdin=subprocess.PIPE, text=True,
                                           env=worker_environment(), **detach)
                process.stdin.write(hello + "\n")
                process.stdin.close()
                processes.append(process)
            conns = accept_workers(self.listener, self.count, processes, timeout)
        except BaseException:
            for process in processes:
                process.kill()
            self.listener.close()
            raise
        self.workers = [Worker(i, p, conns[p.pid]) for i, p in enumerate(processes)]
        self.scene_key = None
        self.built = []
        self.films = []  # segments this process still maps (films; closed when unused)
        # The latest render's film segment, and weak references to the arrays its Film
        # viewed: share_film hands it to the next render once none is alive.
        self.film_share, self.film_views = None, []
        self.broken = False
        self.timeline = Timeline()  # the latest render's
        self.start_seconds = time.perf_counter() - start

    @property
    def pids(self):
        return [w.process.pid for w in self.workers]

    def healthy(self):
        return not self.broken and all(w.process.poll() is None for w in self.workers)

    def load(self, scene, film_share):
        """Send the scene (copied to shared memory only when its key changed) and the
        render's film; wait until every worker has its BVH. Returns the longest build."""
        try:
            return self._load(scene, film_share)
        except OSError as error:  # a send to a worker that is gone
            raise WorkerLost(f"a worker process stopped ({error})") from None

    def _load(self, scene, film_share):
        self._settle()
        packed, key, tracing_key = scene_keys(scene)
        share = SharedArrays(packed) if key != self.scene_key else None
        try:
            for w in self.workers:
                w.conn.send(("load", share.spec() if share else None, key, tracing_key,
                             film_share.spec()))
            replies = [self._receive(w) for w in self.workers]
        finally:
            if share is not None:  # every worker maps it now (or failed): drop the name
                share.unlink()
                self.films = close_when_unused(self.films + [share.segment])
        self.scene_key = key
        self.timeline = Timeline()
        self.built = [reply[2] for reply in replies]  # which workers built a BVH
        self.timeline.dropped = tuple(sum(r[5][i] for r in replies) for i in (0, 1))
        for w, reply in zip(self.workers, replies):
            w.rays, w.cpu, w.cpu_start = {}, 0.0, reply[4]
        return max(reply[1] for reply in replies)

    def share_film(self, packed):
        """(SharedArrays holding the packed film, its Film and mask as views): the latest
        render's segment again when the layout is the same and nothing views its arrays
        any longer (a Film kept past its render keeps its own segment), else a new one.
        A fresh segment costs this process its page faults and a copy (0.06-0.17 s for a
        1280x720 adaptive film); the workers keep their mapping of a reused one."""
        last = self.film_share
        if (last is not None and last.layout == array_layout(packed.arrays)[0]
                and all(view() is None for view in self.film_views)):
            last.fill(packed)
            share = last
        else:
            if last is not None:
                self.films.append(last.segment)
            share = self.film_share = SharedArrays(packed)
        film, moving = share.views()
        self.film_views = [weakref.ref(a) for a in pack((film, moving)).arrays]
        return share, film, moving

    def refinements(self, bands):
        """The adaptive pass's items as one worker chooses them from the shared film (depth
        of field and motion blur read the whole frame), grouped by `bands` ((x0, y0, x1,
        y1) each): ([(band number, pixels, lens, strata_depth)], refined, lens pixels)."""
        start, worker = time.perf_counter(), self.workers[0]
        try:
            worker.conn.send(("refinements", bands, None, False))
        except OSError as error:
            raise WorkerLost(f"a worker process stopped ({error})") from None
        reply = self._receive(worker)
        timeline = self.timeline
        timeline.choice_wall = time.perf_counter() - start
        timeline.choice_cpu = timeline.choice_serial = reply[4]
        timeline.choosers = 1
        return chosen([reply])

    def _receive(self, worker, items=()):
        try:
            reply = worker.conn.recv()
        except (EOFError, OSError):
            code = worker.process.poll()
            raise WorkerLost(f"a worker process stopped (exit code {code})", items) from None
        if reply[0] == "error":
            raise WorkerLost(f"a worker process failed: {reply[1].strip().splitlines()[-1]}"
                             f"\n{reply[1]}", items)
        return reply

    def _settle(self):
        """Unmap what no render views any longer. A worker that was still tracing a
        cancelled render's item answers the next message once that trace is done (and
        dropped): nothing to wait for here."""
        self.films = close_when_unused(self.films)

    def dispatch(self, items, message, finished, should_stop, choice=None):
        """Trace the item of each number `items` hands out (a WorkNumbers, or anything with
        its popleft, len, truth and `stage`; `message(number)` is what a worker is sent),
        each worker holding up to DEPTH of them so it traces the next while this process
        takes the last one's "written"; finished(number) runs when a worker has written
        one. choice: an EarlyChoice of a first pass, sent out span by span as the bands are
        written and complete when this returns (with its release, the spans' refinements
        join `items` while bands are traced). Returns True when should_stop() cut it short;
        raises WorkerLost."""
        # conn -> {number: (stage, when sent, depth)}
        held = {w.conn: {} for w in self.workers}
        timing = PassTime(time.perf_counter())
        self.timeline.passes.append(timing)
        cpu = time.thread_time()
        try:
            return self._dispatch(items, message, finished, should_stop, held, choice)
        except OSError as error:  # a send to a worker that is gone
            codes = [w.process.poll() for w in self.workers]
            raise WorkerLost(f"a worker process stopped (exit codes {codes}: {error})",
                             in_flight(held)) from None
        finally:
            timing.end, timing.cpu = time.perf_counter(), time.thread_time() - cpu

    def _dispatch(self, items, message, finished, should_stop, held, choice):
        workers = {w.conn: w for w in self.workers}
        choosing = choice.sent if choice is not None else {}
        while items or in_flight(held) or any(choosing.values()):
            if should_stop is not None and should_stop():
                self._cancel(held, finished, choosing)
                return True
            self._top_up(items, message, held)
            for conn in wait([c for c in held if held[c] or choosing.get(c)], timeout=POLL):
                reply = self._receive(workers[conn], in_flight(held))
                if reply[0] == "refinements":
                    choice.replies[choosing[conn].popleft()] = reply + (time.perf_counter(),)
                    if choice.release is not None:
                        for span in choice.releasable():
                            choice.release(span, choice.replies[span])
                    continue
                self._written(workers[conn], reply, held[conn].pop(reply[1]))
                self._top_up(items, message, held)  # before finished(): Blender's writes
                finished(reply[1])
                if choice is not None and reply[1] < len(choice.written):  # a band
                    choice.written[reply[1]] = True
            if choice is not None:
                self._send_choices(choice, held, items)
        return False

    def _send_choices(self, choice, held, items):
        """The spans whose bands are written, each to the worker holding fewest items."""
        if choice.last_band is None and all(choice.written):
            choice.last_band = time.perf_counter()
        for span in choice.ready():
            conn = min(held, key=lambda c: len(held[c]) + len(choice.sent.get(c, ())))
            conn.send(("refinements", choice.bands, choice.spans[span], CHOICE_AHEAD))
            choice.sent.setdefault(conn, deque()).append(span)

    def _top_up(self, items, message, held):
        """Send the next items: one to each worker with none, then (while at least a
        second round is left, so the pass's last items still go to whoever is free
        first) a second to each worker holding one."""
        for depth in range(1, self._depth(items.stage) + 1):
            if depth > 1 and len(items) < len(held):
                break
            for conn, numbers in held.items():
                if items and len(numbers) < depth:
                    number = items.popleft()
                    sent = message(number)
                    numbers[number] = (int(sent[0] != "band"), time.perf_counter(),
                                       len(numbers) + 1)
                    conn.send(sent)
        timeline = self.timeline
        timeline.held = max(timeline.held, max(len(n) for n in held.values()))

    def _depth(self, stage):
        """DEPTH while the render's items are short (the mean CPU seconds, which the load
        does not change, of the written items of the next one's stage, 0 bands or 1
        refinements, or of the other stage's before one is, under PIPELINE_SECONDS), else
        one item at a time."""
        sums = self.timeline.cpu_sums
        cpu, count = sums.get(stage) or sums.get(1 - stage) or (0.0, 0)
        return DEPTH if not count or cpu / count < PIPELINE_SECONDS else 1

    def _written(self, worker, reply, sent):
        worker.rays, worker.cpu = reply[2], reply[3] - worker.cpu_start
        timeline, stage = self.timeline, sent[0]
        timeline.items.append(ItemTime(stage, worker.index, reply[1],
                                       *sent[1:], time.perf_counter(), *reply[4:8]))
        sums = timeline.cpu_sums.setdefault(stage, [0.0, 0])
        sums[0] += reply[4]
        sums[1] += 1

    def _cancel(self, held, finished, choosing):
        """Stop: each worker holding items drops them (one it is tracing when that trace
        ends, those queued untraced) and answers at once; an item it wrote before the
        cancel reached it is shown, a choice it sent is ignored."""
        workers = {w.conn: w for w in self.workers}
        waiting = [conn for conn in held if held[conn] or choosing.get(conn)]
        for conn in waiting:
            conn.send(("cancel",))
        for conn in waiting:
            while (reply := self._receive(workers[conn], in_flight(held)))[0] != "cancelled":
                if reply[0] == "written":
                    self._written(workers[conn], reply, held[conn].pop(reply[1]))
                    finished(reply[1])
            held[conn].clear()
            choosing.pop(conn, None)

    def close(self):
        """Stop the workers (killing any that does not exit at once) and unmap the films."""
        self.broken = True
        for w in self.workers:
            try:
                w.conn.send(("stop",))
                w.conn.close()
            except OSError:
                pass
        deadline = time.monotonic() + 0.5
        for w in self.workers:
            try:
                w.process.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                w.process.kill()
                w.process.wait()
        self.listener.close()
        if self.film_share is not None:
            self.films.append(self.film_share.segment)
            self.film_share = None
        self.films = close_when_unused(self.films)


_POOL = None
_POOL_LOCK = threading.Lock()


def worker_pool(count):
    """The session's pool of `count` workers: kept between renders, started again when the
    count changes or a worker is gone."""
    global _POOL
    with _POOL_LOCK:
        if _POOL is not None and (_POOL.count != count or not _POOL.healthy()):
            _POOL.close()
            _POOL = None
        if _POOL is None:
            _POOL = WorkerPool(count)
        return _POOL


def shutdown_pool():
    """Stop the session's workers (unregister, and interpreter exit through atexit)."""
    global _POOL
    with _POOL_LOCK:
        if _POOL is not None:
            _POOL.close()
            _POOL = None


atexit.register(shutdown_pool)
