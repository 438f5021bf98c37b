"""Worker processes (engine/tracer/workers.py, pooled.py, shared.py): the same image as the
threads for any worker count and band size, the BVH kept while the geometry is unchanged,
Esc within 0.5 s, a killed worker reported and the frame finished on threads, no orphan
after the parent dies, and the scene's arrays reaching the workers through shared memory
whatever fields the scene has."""

import dataclasses
import os
import signal
import textwrap
import threading
import time

import numpy as np
import pytest

from engine.tracer import pooled as pooled_module
from engine.tracer import worker_main, workers
from engine.tracer.attributes import prototype_corner_attributes
from engine.tracer.bands import (
    Band,
    BandRenderer,
    Refinement,
    guided_bands,
    guided_refinements,
    render_scene,
)
from engine.tracer.instances import prototype_table
from engine.tracer.pooled import PoolRenderer, row_spans
from engine.tracer.shared import SharedArrays, open_shared, pack, unpack
from engine.tracer.workers import (
    SINGLE_THREADED,
    WorkerPool,
    scene_keys,
    shutdown_pool,
    worker_pool,
)
from tests.pure.test_motion_blur import moving_square_scene
from tests.support import scenes_pure
from tests.support.processes import run_python
from tests.support.scenes_pure import random_instance_scene


def film_arrays(film):
    """Every numpy buffer of a film, by name."""
    return {k: v for k, v in vars(film).items() if isinstance(v, np.ndarray)}


def assert_same_film(a, b):
    arrays = film_arrays(a.film)
    assert arrays.keys() == film_arrays(b.film).keys()
    for name, value in arrays.items():
        assert np.array_equal(value, getattr(b.film, name)), name


def adaptive_boxes(chunk_rays=4096, size=None):
    scene = scenes_pure.boxes_point_lights()
    if size is not None:
        scene.camera = scenes_pure.perspective_camera((3.9, -4.6, 3.1), (0.0, 0.2, 0.4),
                                                      lens=32.0, size=(size, size))
    scene.settings.antialiasing = "ADAPTIVE"
    scene.settings.chunk_rays = chunk_rays
    return scene


@pytest.fixture(scope="module")
def pool():
    yield worker_pool(2)
    shutdown_pool()


def pooled(scene, pool, **kwargs):
    renderer = PoolRenderer(scene, pool, **kwargs)
    renderer.run()
    return renderer


@pytest.mark.parametrize("workers, chunk_rays", [(1, 1500), (2, 4096), (2, 700)])
def test_workers_render_the_threads_image_bit_for_bit(workers, chunk_rays):
    scene = adaptive_boxes(chunk_rays)
    reference = render_scene(adaptive_boxes(100_000))
    renderer = pooled(scene, worker_pool(workers))
    assert renderer.refined_pixels == reference.refined_pixels > 0
    assert_same_film(renderer, reference)
    assert renderer.accel.stats.rays == reference.accel.stats.rays
    assert len(renderer.done) == len(renderer.bands) and not renderer.cancelled


def test_a_moving_scene_through_workers_is_the_threads_image(pool):
    scene = moving_square_scene(antialiasing="ADAPTIVE", chunk_rays=900)
    reference = render_scene(moving_square_scene(antialiasing="ADAPTIVE"))
    assert_same_film(pooled(scene, pool), reference)


def test_workers_keep_their_bvh_while_the_geometry_is_unchanged(pool):
    pooled(adaptive_boxes(), pool)
    # A fresh export of the same scene (F12 after F12), then a new camera and materials.
    again = adaptive_boxes()
    pooled(again, pool)
    assert pool.built == [False, False]
    moved = adaptive_boxes()
    moved.camera.cam_to_world[:3, 3] += 0.1
    moved.materials.diffuse[0] = (0.1, 0.2, 0.3)
    renderer = pooled(moved, pool)
    assert pool.built == [False, False]
    reference = render_scene(moved)
    assert_same_film(renderer, reference)
    changed = adaptive_boxes()
    changed.vertices[0] += 0.25
    pooled(changed, pool)
    assert pool.built == [True, True]


def slow_scene(size=512, chunk_rays=1 << 22):
    """UNIFORM 4 x 4 samples: by default one work item of about a million camera rays,
    seconds of tracing."""
    scene = scenes_pure.boxes_point_lights()
    scene.camera = scenes_pure.perspective_camera((3.9, -4.6, 3.1), (0.0, 0.2, 0.4),
                                                  lens=32.0, size=(size, size))
    scene.settings.antialiasing = "UNIFORM"
    scene.settings.samples = 4
    scene.settings.chunk_rays = chunk_rays
    return scene


def stopped_run(renderer, after):
    """Run `renderer` with Esc pressed `after` seconds in; the seconds from Esc until run()
    returned."""
    asked = []

    def should_stop():
        if not asked and time.perf_counter() - start > after:
            asked.append(time.perf_counter())
        return bool(asked)
    start = time.perf_counter()
    renderer.run(should_stop=should_stop)
    assert renderer.cancelled and asked
    return time.perf_counter() - asked[0]


def test_esc_stops_within_half_a_second_and_the_next_render_is_whole(pool):
    renderer = PoolRenderer(slow_scene(), pool)
    assert stopped_run(renderer, 0.3) < 0.5
    assert renderer.done == [] and renderer.film.count.max() == 0  # the late item is dropped
    assert_same_film(pooled(adaptive_boxes(), pool), render_scene(adaptive_boxes()))


def test_esc_drops_the_queued_items_untraced_and_never_writes_late(pool, monkeypatch):
    monkeypatch.setattr(workers, "PIPELINE_SECONDS", np.inf)  # queue even items of seconds
    scene = slow_scene()
    scene.settings.chunk_rays = 1 << 20  # guided bands of 0.25-1M rays: several a worker
    renderer = PoolRenderer(scene, pool)
    assert stopped_run(renderer, 0.2) < 0.5
    assert pool.timeline.held == 2 and len(renderer.bands) > 4  # each held its next
    assert renderer.done == [] and renderer.film.count.max() == 0
    again = pooled(adaptive_boxes(), pool)  # answered once the cancelled traces end
    # Each worker traced one item to the end and dropped it, and dropped the queued one
    # without tracing it; neither wrote into the cancelled film since.
    assert pool.timeline.dropped == (2, 2)
    assert renderer.film.count.max() == 0
    assert_same_film(again, render_scene(adaptive_boxes()))


def test_each_worker_holds_its_next_item_while_it_traces(pool):
    # 24 bands of 16k-32k camera rays (tens of milliseconds each, the small scenes' size).
    renderer = pooled(slow_scene(192, 1 << 15), pool)
    timeline = pool.timeline
    assert len(renderer.bands) > 8 and timeline.held == 2
    # The next item was already waiting in the worker when it wrote most of them (all
    # but the last of each worker and pass, when nothing is left to queue).
    waited = sum(item.queued > 0 for item in timeline.items)
    assert waited >= len(timeline.items) // 2, [i.queued for i in timeline.items]
    assert sum(item.depth == 2 for item in timeline.items) >= len(timeline.items) // 2
    assert_same_film(renderer, render_scene(slow_scene(192, 1 << 20)))


def test_items_of_seconds_go_one_at_a_time(pool, monkeypatch):
    monkeypatch.setattr(workers, "PIPELINE_SECONDS", 0.0)  # every item counts as long
    renderer = pooled(slow_scene(192, 1 << 15), pool)
    # Two each at the start (nothing measured yet), then one at a time.
    depths = [item.depth for item in sorted(pool.timeline.items, key=lambda i: i.sent)]
    assert depths[:4] == [1, 1, 2, 2] and set(depths[4:]) == {1}
    assert_same_film(renderer, render_scene(slow_scene(192, 1 << 20)))


@pytest.mark.parametrize("late", [False, True])
def test_a_killed_worker_is_reported_and_the_frame_finishes_on_threads(late):
    scene = adaptive_boxes(1000)
    pool = WorkerPool(2)
    reports = []
    renderer = PoolRenderer(scene, pool, report=reports.append)
    victim = pool.pids[0]
    # After the first band, or after as many items as there are bands: refinements are
    # in flight and spans chosen, some not yet (the overlapped passes' fall back).
    after = len(renderer.bands) if late else 1

    def kill_once(band):
        if not reports and renderer.finished_bands == after:
            os.kill(victim, signal.SIGKILL)
            time.sleep(0.2)
    renderer.run(on_band=kill_once)
    assert len(reports) == 1 and "worker process stopped" in reports[0]
    assert "threads" in reports[0]
    assert_same_film(renderer, render_scene(adaptive_boxes()))
    assert all(w.process.poll() is not None for w in pool.workers)


ORPHAN = textwrap.dedent("""
    import os
    from engine.tracer.workers import worker_pool
    print(" ".join(map(str, worker_pool(2).pids)), flush=True)
    os._exit(1)  # a crash: no atexit, no unregister
""")


def alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f"/proc/{pid}/stat") as stat:  # a zombie has exited
        return stat.read().split(") ")[1][0] != "Z"


def test_workers_exit_when_their_parent_crashes():
    run = run_python(["-c", ORPHAN], timeout=60)
    pids = [int(p) for p in run.stdout.split()]
    assert len(pids) == 2, run.stderr
    deadline = time.monotonic() + 3.0
    while any(alive(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not any(alive(p) for p in pids)


def test_shutdown_stops_every_worker():
    pool = worker_pool(1)
    processes = [w.process for w in pool.workers]
    shutdown_pool()
    assert all(p.poll() is not None for p in processes)


@dataclasses.dataclass
class NewField:
    """A field another module might add to SceneData: nested arrays and plain values."""

    table: np.ndarray
    parts: list
    name: str = "new"


def test_any_array_of_any_field_rides_in_shared_memory():
    value = NewField(np.arange(12, dtype=np.float32).reshape(3, 4),
                     [{"ids": np.array([3, 1], np.int64)}, np.asfortranarray(np.eye(3))])
    packed = pack(value)
    assert len(packed.arrays) == 3 and b"arange" not in packed.skeleton
    share = SharedArrays(packed)
    segment, back = open_shared(share.spec())
    assert back.name == "new" and np.array_equal(back.table, value.table)
    assert np.array_equal(back.parts[0]["ids"], [3, 1])
    assert back.parts[1].flags.f_contiguous and np.array_equal(back.parts[1], np.eye(3))
    assert not back.table.flags.writeable
    assert np.shares_memory(back.table, np.frombuffer(segment.buf, np.uint8))
    del back
    segment.close()
    share.unlink()
    share.segment.close()


def test_guided_bands_cover_the_frame_and_shrink_towards_its_end():
    region = (3, 10, 643, 730)  # 640 wide: a full band of 6400 pixels is 10 rows
    bands = guided_bands(region, 6400, 2)
    rows = [b.y1 - b.y0 for b in bands]
    assert bands[0].y0 == 10 and bands[-1].y1 == 730 and sum(rows) == 720
    assert all(a.y1 == b.y0 for a, b in zip(bands, bands[1:]))
    assert all((b.x0, b.x1) == (3, 643) for b in bands)
    assert rows[0] == 10 and max(rows) == 10 and rows[-2] == 1 and min(rows) >= 1
    assert rows == sorted(rows, reverse=True)
    left = [730 - b.y0 for b in bands]
    assert all(r <= max(1, -(-n // 4)) for r, n in zip(rows, left))  # <= left / (2 x 2)


def test_guided_refinements_keep_every_pixel_in_smaller_items_at_the_end():
    band = Band(0, 0, 8, 8)
    items = [Refinement(band, np.arange(n, dtype=np.int64) + 100 * n, lens=bool(n % 2))
             for n in (40, 30, 5)]
    out = guided_refinements(items, 2, smallest=3)
    assert np.array_equal(np.sort(np.concatenate([i.pixels for i in out])),
                          np.sort(np.concatenate([i.pixels for i in items])))
    # Each piece at most a quarter (2 workers) of the pixels left, at least 3 but for the
    # rest of an item.
    assert [len(i.pixels) for i in out] == [19, 14, 11, 8, 6, 5, 3, 3, 3, 2, 1]
    assert {(i.pixels[0] // 100, i.lens) for i in out} == {(40, False), (30, False),
                                                           (5, True)}


def list_schedule_tail(costs, workers):
    """Seconds the last worker traces alone when `costs` go, in order, each to the worker
    free first (the pool's dispatch without round trips)."""
    free = [0.0] * workers
    for cost in costs:
        free[free.index(min(free))] += cost
    return max(free) - min(free)


def test_guided_refinements_size_items_by_their_bands_measured_cost():
    # Glass in one band: its pixels cost 20 times the others' (its first pass measured it).
    hot, cold = Band(0, 0, 8, 8), Band(0, 8, 8, 16)
    rate = {id(hot): 20.0, id(cold): 1.0}
    items = [Refinement(cold, np.arange(2000, dtype=np.int64)),
             Refinement(hot, np.arange(200, dtype=np.int64) + 5000)]

    def cost(item):
        return rate[id(item.band)]

    def tail(out):
        return list_schedule_tail([cost(i) * len(i.pixels) for i in out], 2)
    aware, blind = guided_refinements(items, 2, 10, cost), guided_refinements(items, 2, 10)
    for out in (aware, blind):
        assert np.array_equal(np.sort(np.concatenate([i.pixels for i in out])),
                              np.sort(np.concatenate([i.pixels for i in items])))
    total = sum(cost(i) * len(i.pixels) for i in items)
    # Costliest first and cut by cost: the last items are cheap, the workers end together;
    # cut by pixels, the glass's last pieces run alone.
    assert aware[0].band is hot and tail(aware) <= 0.02 * total
    assert tail(blind) > 5 * tail(aware)


def test_two_workers_hand_out_guided_bands_and_time_every_item():
    pool = worker_pool(2)  # the session's (test_shutdown_stops_every_worker ended the fixture's)
    renderer = pooled(adaptive_boxes(1500), pool)
    rows = [b.y1 - b.y0 for b in renderer.bands]
    assert rows[-1] < rows[0] and len(renderer.bands) > len(render_scene(
        adaptive_boxes(1500)).bands)
    timeline = pool.timeline
    assert len(timeline.items) == renderer.work_items and len(timeline.passes) == 1
    assert {i.stage for i in timeline.items} == {0, 1}  # bands, refinements: one dispatch
    assert {i.worker for i in timeline.items} == {0, 1}
    assert all(i.cpu > 0 and 0 < i.busy and i.sent <= i.written for i in timeline.items)
    assert timeline.choice_wall > 0 and timeline.passes[0].cpu > 0
    # The refinements were chosen span by span, the first ones while bands were traced.
    assert timeline.choosers > 2 and timeline.choices_early > 0
    assert timeline.choice_serial < timeline.choice_cpu


@pytest.mark.parametrize("overlap", [True, False])
def test_refinements_start_before_the_first_pass_ends_when_the_choice_is_local(
        monkeypatch, overlap):
    monkeypatch.setattr(pooled_module, "OVERLAP_PASSES", overlap)
    pool = worker_pool(2)  # the session's (test_shutdown_stops_every_worker ended the fixture's)
    # 38 guided bands of 256-2048 pixels: the workers hold two each while the last go out,
    # and the top spans were chosen long before.
    renderer = pooled(adaptive_boxes(2048, 256), pool)
    items = pool.timeline.items
    bands_end = max(i.written for i in items if i.stage == 0)
    refinements_start = min(i.sent for i in items if i.stage == 1)
    # Overlapped, the top spans' refinements go out while the last bands are traced;
    # with the barrier, after the last band is written.
    assert (refinements_start < bands_end) == overlap
    reference = render_scene(adaptive_boxes(1 << 16, 256))
    assert renderer.refined_pixels == reference.refined_pixels > 0
    assert_same_film(renderer, reference)


def test_workers_run_their_numeric_libraries_on_one_thread():
    for pid in worker_pool(2).pids:
        with open(f"/proc/{pid}/environ", "rb") as environ:
            names = dict(v.split(b"=", 1) for v in environ.read().split(b"\0") if b"=" in v)
        assert all(names[name.encode()] == b"1" for name in SINGLE_THREADED)


def test_caches_a_render_leaves_in_the_scene_do_not_ride_to_the_workers():
    scene = random_instance_scene(1)
    _, key, tracing_key = scene_keys(scene)
    # What shading fills in scene.__dict__ at instanced hits (the main process's own
    # renderer, or a fall back to threads, may have run them before the pool pickles it).
    prototype_table(scene)
    prototype_corner_attributes(scene, "uv:UVMap")
    caches = {k: v for k, v in vars(scene).items()
              if k not in {f.name for f in dataclasses.fields(scene)}}
    assert {"_prototype_table", "_prototype_attributes"} <= set(caches)
    cached = [id(caches["_prototype_table"].corners)]
    packed, key_after, tracing_after = scene_keys(scene)
    assert (key_after, tracing_after) == (key, tracing_key)  # F12 again sends nothing
    assert not set(cached) & {id(a) for a in packed.arrays}
    back = unpack(packed)
    assert not set(caches) & set(vars(back))
    assert_same_film(pooled(scene, worker_pool(2)), render_scene(random_instance_scene(1)))


def test_refinements_chosen_part_by_part_are_the_whole_frames():
    renderer = BandRenderer(adaptive_boxes(700))
    for band in renderer.bands:
        renderer.render_band(band)
    whole = renderer.refinements()
    refined = renderer.refined_pixels
    spans = row_spans(renderer.bands, 3)
    parts = [item for span in spans for item in renderer.refinements(span)]

    def grouped(items):
        return sorted((item.band.y0, tuple(item.pixels)) for item in items)
    assert len(spans) == 3 and spans[0][0] == 0 and spans[-1][1] == len(renderer.bands)
    assert grouped(parts) == grouped(whole) and refined > 0


def test_the_film_segment_is_reused_once_no_film_views_it():
    pool = worker_pool(2)
    kept = pooled(adaptive_boxes(), pool)
    first = pool.film_share
    reference = render_scene(adaptive_boxes())
    moved = adaptive_boxes()
    moved.camera.cam_to_world[:3, 3] += 0.1
    second = pooled(moved, pool)  # `kept` still views the first segment: a new one
    assert pool.film_share is not first
    assert_same_film(kept, reference)
    assert_same_film(second, render_scene(moved))
    segment = pool.film_share
    del kept, second
    third = pooled(adaptive_boxes(), pool)  # nothing views the second: filled again
    assert pool.film_share is segment
    assert_same_film(third, reference)


class ScriptedConnection:
    """A worker's connection that delivers `messages`, then waits (a closed one would end
    the process: Inbox exits on EOF)."""

    def __init__(self, messages):
        self.messages, self.sent = list(messages), []

    def recv(self):
        if not self.messages:
            threading.Event().wait()
        return self.messages.pop(0)

    def send(self, message):
        self.sent.append(message)


def test_a_choice_sent_ahead_goes_before_the_queued_items_but_never_past_a_cancel():
    bands = [(0, 0, 4, 2), (0, 2, 4, 4)]
    messages = [("band", 0, bands[0]), ("band", 1, bands[1]),
                ("refinements", bands, (0, 1), True), ("cancel",), ("band", 2, bands[0]),
                ("refinements", bands, (1, 2), True), ("refinements", bands, None, False)]
    conn = ScriptedConnection(messages)
    inbox = worker_main.Inbox(conn)
    deadline = time.monotonic() + 5.0
    while inbox.queued() < len(messages) and time.monotonic() < deadline:
        time.sleep(0.005)
    order = [inbox.get() for _ in messages]
    # The choice jumps the work queued since the last control message, and no further: a
    # cancel (and a load) order one render's messages from the next.
    assert order == [messages[i] for i in (2, 0, 1, 3, 5, 4, 6)]
    assert conn.sent == [("cancelled",)]
