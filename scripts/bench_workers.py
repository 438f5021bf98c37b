"""Worker processes and the Dask cluster (issue 17, docs/workers.md): the tables of
docs/benchmarks.md's "Worker processes" section.

Each benchmark scene (scripts/bench.py SCENES) is exported from real Blender once, then
rendered by a pool of 1 and a pool of 2 worker processes (both kept alive, renders taken
round robin, best of --repeats, the BVH already built: F12 after F12), and by 1 and 2
threads for comparison. Per scene: the 2 / 1 worker speed-up, one worker's render / floor
(the floor: the same rays in bare EmbreeScene.run calls, scripts/bench.py), this process's
CPU time while the workers trace against theirs, the Amdahl projection for 8 and 16 cores,
and each worker's private memory (RSS minus shared) beside the BVH's size. Then the pool's
start-up, F12 of the showcase with its CPU split, and a distributed.LocalCluster of two
workers: its per-item overhead and the frame size from which a cluster pays off.

    .venv/bin/python -m scripts.bench_workers [--quick] [--repeats N] [--scenes a,b]
"""

import argparse
import contextlib
import gc
import importlib
import json
import statistics
import time

import bpy

from scripts.bench import SCENES, metered_floor, rss_mib
from scripts.machine import machine_line
from tests.support.blender import register_addon

# The scenes of this table (the 1080p and 4K showcases repeat the showcase, larger).
TABLE_SCENES = ("showcase", "diffuse", "suzanne-1M", "spheres-10k", "deep-glass",
                "suzanne-15k")
# Scenes whose one-worker render takes less than SHORT_SECONDS of CPU get SHORT_ROUNDS times
# the rounds: a sub-second frame's 2 / 1 moves with every other process's burst.
SHORT_SECONDS = 1.5
SHORT_ROUNDS = 3
# The scenes whose F12 CPU split is printed (issue 17's serial-part target).
F12_SCENES = ("showcase", "diffuse")


def private_mib(pid):
    """RSS minus shared pages of a process (Linux smaps_rollup), MiB."""
    fields = {}
    with open(f"/proc/{pid}/smaps_rollup") as rollup:
        for line in rollup:
            parts = line.split()
            if len(parts) >= 2 and parts[1].isdigit():
                fields[parts[0].rstrip(":")] = int(parts[1])
    return (fields.get("Private_Clean", 0) + fields.get("Private_Dirty", 0)) / 1024.0


def export(name, scale):
    addon = register_addon()
    spec = SCENES[name]
    width, height = int(spec["size"][0] * scale), int(spec["size"][1] * scale)
    if spec.get("scene_data"):
        data = spec["scene_data"](width, height)
    else:
        spec["build"](width, height)
        data = addon.engine.export.export_scene(bpy.context.evaluated_depsgraph_get(),
                                                addon.engine.export.ExportReport())
    for key, value in spec.get("settings", {}).items():
        setattr(data.settings, key, value)
    return addon, data, f"{width}x{height}"


def pooled_render(tracer, data, pool):
    """(wall seconds of run, this process's CPU seconds for build + run, workers' CPU,
    the pool's Timeline of the render, this process's CPU and wall seconds of the build:
    scene keys, shared segments, the workers' load)."""
    cpu, start = time.process_time(), time.perf_counter()
    renderer = tracer.pooled.PoolRenderer(data, pool)
    build = (time.process_time() - cpu, time.perf_counter() - start)
    start = time.perf_counter()
    renderer.run()
    wall = time.perf_counter() - start
    return (wall, time.process_time() - cpu, renderer.worker_cpu_seconds, pool.timeline,
            build)


def serial_measures(timeline, workers, build):
    """The load-independent part of a 2-worker render: items and their worker CPU seconds,
    this process's CPU per item, each worker's idle fraction (1 - its busy seconds over the
    run's wall), each stage's tail (bands, refinements: between the first and the last
    worker's last write), the refinement choice (wall after the last band, the workers'
    CPU), and the share of items whose successor already waited in the worker when it was
    written (pipelining)."""
    items, passes = timeline.items, timeline.passes
    run = passes[-1].end - passes[0].start
    busy = [sum(i.busy for i in items if i.worker == w) for w in range(workers)]
    stages = sorted({i.stage for i in items})
    tails = []
    for stage in stages:
        of_stage = [i for i in items if i.stage == stage]
        first = min(i.sent for i in of_stage)
        last = [max((i.written for i in of_stage if i.worker == w), default=first)
                for w in range(workers)]
        tails.append(max(last) - min(last))
    cpu = [i.cpu for i in items]
    return {"scheduled": scheduled_speedup(timeline, workers),
            "items": [sum(i.stage == s for i in items) for s in stages],
            "item_cpu_mean": sum(cpu) / len(cpu), "item_cpu_max": max(cpu),
            "main_cpu_per_item": sum(p.cpu for p in passes) / len(items),
            "idle": [1.0 - b / run for b in busy], "tails": tails, "run": run,
            "choice": (timeline.choice_wall, timeline.choice_cpu), "build": build,
            "queued": sum(i.queued > 0 for i in items) / len(items),
            "idle_where": idle_where(timeline, workers)}


IDLE_PLACES = ("start", "in first pass", "boundary", "in refinements", "end")


def idle_where(timeline, workers):
    """Each worker's idle seconds by where they fall (IDLE_PLACES): before its first item
    began, between two bands (or a refinement and a band), from a band to a refinement
    (with the barrier: the other worker's tail, the choice, this process's cut of the
    refinements), between refinements, after its last item until the render's end. From
    the worker's own clock (ItemTime.began, busy), so the round trips and this process's
    delays count as idle; so does the choice's CPU, made between items
    (Timeline.choice_cpu)."""
    passes = timeline.passes
    out = []
    for w in range(workers):
        spans = sorted((i.began, i.began + i.busy, i.stage) for i in timeline.items
                       if i.worker == w)
        place = dict.fromkeys(IDLE_PLACES, 0.0)
        if spans:
            place["start"] = spans[0][0] - passes[0].start
            place["end"] = passes[-1].end - spans[-1][1]
        for a, b in zip(spans, spans[1:]):
            where = ("in first pass" if b[2] == 0 else
                     "boundary" if a[2] == 0 else "in refinements")
            place[where] += max(0.0, b[0] - a[1])
        out.append(place)
    return out


def thread_render(tracer, data, threads):
    data.settings.threads = threads
    renderer = tracer.bands.BandRenderer(data)
    renderer.run()
    return renderer.render_seconds


def bench_scene(name, pools, repeats, scale):
    addon, data, pixels = export(name, scale)
    tracer = addon.engine.tracer
    gc.collect()
    before = rss_mib()
    bvh = tracer.accel.Accelerator(data)
    bvh_mib = rss_mib() - before
    del bvh
    row = {"scene": name, "pixels": pixels, "triangles": len(data.faces), "bvh_mib": bvh_mib}
    best = {1: None, 2: None, "barrier": None}
    # The first render of each pool builds its BVH: not timed. Short is judged by the one
    # worker's CPU seconds, which the load changes less than its wall.
    first = [pooled_render(tracer, data, pools[count])[2] for count in (1, 2)]
    rounds = repeats * (SHORT_ROUNDS if first[0] < SHORT_SECONDS else 1)
    walls = {way: [] for way in best}
    for _ in range(rounds):
        for way in best:  # round robin: 1 worker, 2, 2 with the barrier between the passes
            with barrier(tracer, way == "barrier"):
                run = pooled_render(tracer, data, pools[2 if way == "barrier" else way])
            walls[way].append(run[0])
            if best[way] is None or run[0] < best[way][0]:
                best[way] = run
    row["rounds"] = walls
    row["threads"] = {t: min(thread_render(tracer, data, t) for _ in range(repeats))
                      for t in (1, 2)}
    row["workers"] = best
    row["serial"] = serial_measures(best[2][3], 2, best[2][4])
    row["serial_barrier"] = serial_measures(best["barrier"][3], 2, best["barrier"][4])
    with uniform_items(tracer):
        run = pooled_render(tracer, data, pools[2])
    row["serial_uniform"] = serial_measures(run[3], 2, run[4])
    row["floor_1"] = metered_floor(data, 1)
    row["private_mib"] = [private_mib(pid) for pid in pools[2].pids]
    return row


def amdahl(serial, cores):
    return 1.0 / (serial + (1.0 - serial) / cores)


def scheduled_speedup(timeline, workers):
    """The 2 / 1 speed-up the items' CPU seconds allow, whatever the load: each dispatch's
    items (one, both passes overlapped, or a pass each) in the order they were sent, each
    to the worker free first, the dispatches one after the other, against one worker
    tracing and choosing everything. No round trips, no memory contention. The choice's
    CPU is shared by the workers but for what no item overlapped with the barrier
    (Timeline.choice_serial, after the last band: refinements overlap it otherwise)."""
    parallel = 0.0
    for p in timeline.passes:
        free = [0.0] * workers
        for item in sorted((i for i in timeline.items if p.start <= i.sent <= p.end),
                           key=lambda i: i.sent):
            free[free.index(min(free))] += item.cpu
        parallel += max(free)
    serial = timeline.choice_serial if len(timeline.passes) > 1 else 0.0
    parallel += (timeline.choice_cpu - serial) / workers + serial
    return (sum(i.cpu for i in timeline.items) + timeline.choice_cpu) / parallel


@contextlib.contextmanager
def barrier(tracer, on):
    """With `on`, the refinements start after the whole first pass (pooled.OVERLAP_PASSES
    off: the A / B of the overlapped passes)."""
    pooled = tracer.pooled
    overlap = pooled.OVERLAP_PASSES
    pooled.OVERLAP_PASSES = overlap and not on
    try:
        yield
    finally:
        pooled.OVERLAP_PASSES = overlap


@contextlib.contextmanager
def uniform_items(tracer):
    """The pool's bands and refinements as before guided scheduling: equal bands, the
    refinements uncut after the whole first pass (the A / B of the serial-part table)."""
    pooled = tracer.pooled
    guided = pooled.guided_bands, pooled.guided_refinements
    pooled.guided_bands = lambda region, pixels, count: tracer.bands.split_into_bands(
        region, pixels)
    pooled.guided_refinements = lambda items, count, smallest, cost=None: items
    try:
        with barrier(tracer, True):  # the overlapped passes cut as they hand out
            yield
    finally:
        pooled.guided_bands, pooled.guided_refinements = guided


@contextlib.contextmanager
def guided_for_two(tracer):
    """One worker's first pass cut into the bands two workers get (bands.guided_bands for
    2): the same items (pixel spans) on 1 and 2 workers, compared band by band."""
    pooled = tracer.pooled
    shipped = pooled.PoolRenderer.first_pass_bands

    def first_pass_bands(renderer):
        return tracer.bands.guided_bands(renderer.scene.camera.region,
                                         renderer.band_pixels, 2)
    pooled.PoolRenderer.first_pass_bands = first_pass_bands
    try:
        yield
    finally:
        pooled.PoolRenderer.first_pass_bands = shipped


def same_items(name, pools, repeats, scale):
    """The first pass's bands (the same pixel spans on both pools) rendered round robin on
    1 and 2 workers: {"bands": {workers: [{band number: CPU s}, one a run]}, "rank":
    [run -> {band: its rank in its worker's sequence}], "refine": {workers: [CPU s of the
    refinements, one a run]}, "choice": {workers: [choice CPU s]}}. Whether two workers'
    extra CPU is uniform or in each worker's first items is read from it (print_same)."""
    addon, data, _ = export(name, scale)
    tracer = addon.engine.tracer
    out = {"bands": {1: [], 2: []}, "rank": [], "refine": {1: [], 2: []},
           "choice": {1: [], 2: []}}
    with guided_for_two(tracer):
        for count in (1, 2):
            pooled_render(tracer, data, pools[count])  # the BVH: not measured
        for _ in range(repeats):
            for count in (1, 2):
                timeline = pooled_render(tracer, data, pools[count])[3]
                bands = [i for i in timeline.items if i.stage == 0]
                out["bands"][count].append({i.number: i.cpu for i in bands})
                out["refine"][count].append(sum(i.cpu for i in timeline.items if i.stage))
                out["choice"][count].append(timeline.choice_cpu)
                if count == 2:
                    rank, seen = {}, [0, 0]
                    for i in sorted(timeline.items, key=lambda i: i.began):
                        if i.stage == 0:
                            rank[i.number] = seen[i.worker]
                        seen[i.worker] += 1
                    out["rank"].append(rank)
    return out


def print_same(name, m):
    """One row: the bands' CPU 2 / 1 over all runs (each band's median over the runs), by
    the band's rank in its worker's sequence (first, second, later), the spread of the
    per-band ratios, the refinements' and the choice's CPU 2 / 1."""
    import statistics as st

    one = {b: st.median(run[b] for run in m["bands"][1]) for b in m["bands"][1][0]}
    ratios, by_rank = [], {0: [0.0, 0.0], 1: [0.0, 0.0], 2: [0.0, 0.0]}
    for run, rank in zip(m["bands"][2], m["rank"]):
        for b, cpu in run.items():
            ratios.append(cpu / one[b])
            slot = by_rank[min(2, rank[b])]
            slot[0] += cpu
            slot[1] += one[b]
    total2 = sum(st.median(run[b] for run in m["bands"][2]) for b in one)
    quart = st.quantiles(ratios, n=4)
    ranks = " / ".join(f"{a / max(b, 1e-9):.3f}" for a, b in by_rank.values())
    refine = st.median(m["refine"][2]) / max(st.median(m["refine"][1]), 1e-9)
    choice = st.median(m["choice"][2]) / max(st.median(m["choice"][1]), 1e-9)
    print(f"| {name} | {len(one)} | {sum(one.values()):.3f} | {total2 / sum(one.values()):.3f} "
          f"| {ranks} | {quart[0]:.3f} / {quart[1]:.3f} / {quart[2]:.3f} | {refine:.3f} | "
          f"{choice:.3f} |", flush=True)


def print_same_head():
    print_head(("scene", "bands", "bands' CPU 1 worker s", "bands' CPU 2 / 1",
                "2 / 1 by rank in its worker (1st / 2nd / later)",
                "per-band 2 / 1 quartiles", "refinements' CPU 2 / 1", "choice CPU 2 / 1"))


def print_head(columns):
    """A markdown table's head of `columns`."""
    print("| " + " | ".join(columns) + " |")
    print("|" + "---|" * len(columns), flush=True)


def print_table_head():
    print_head(("scene", "pixels", "1 worker s", "2 workers s", "2 / 1",
                "2 / 1 per round: median (min-max, rounds)", "2 / 1 with the barrier",
                "threads 2 / 1",
                "1 worker render / floor", "workers' CPU 2 / 1",
                "Blender CPU / workers' CPU (2)",
                "Amdahl 8 / 16 cores", "worker private MiB (idle)", "BVH MiB"))


def round_ratios(walls):
    """The 2 / 1 of each round robin round (1 worker's wall over 2 workers' in the same
    round): its median, spread and count, as a cell."""
    ratios = sorted(a / b for a, b in zip(walls[1], walls[2]))
    median = statistics.median(ratios)
    return f"{median:.2f}x ({ratios[0]:.2f}-{ratios[-1]:.2f}, {len(ratios)})"


def print_scene_rows(rows, idle_mib):
    for r in rows:
        one, two = r["workers"][1], r["workers"][2]
        speedup = one[0] / two[0]
        serial = max(0.0, 2.0 / speedup - 1.0)  # from S2 = 1 / (f + (1 - f) / 2)
        print(f"| {r['scene']} | {r['pixels']} | {one[0]:.3f} | {two[0]:.3f} | "
              f"{speedup:.2f}x | {round_ratios(r['rounds'])} | "
              f"{one[0] / r['workers']['barrier'][0]:.2f}x | "
              f"{r['threads'][1] / r['threads'][2]:.2f}x | "
              f"{one[0] / r['floor_1']:.2f} | {two[2] / max(one[2], 1e-9):.3f} | "
              f"{two[1] / max(two[2], 1e-9):.1%} | "
              f"{amdahl(serial, 8):.1f}x / {amdahl(serial, 16):.1f}x | "
              f"{max(r['private_mib']):.0f} ({idle_mib:.0f}) | {r['bvh_mib']:.0f} |",
              flush=True)


def print_serial_head():
    print_head(("scene", "scheduled 2 / 1 from CPU", "items (bands + refinements)",
                "item CPU mean / max s",
                "Blender CPU per item ms", "idle per worker", "next item queued",
                "tail s (bands, refinements)",
                "refinement choice s (wall / workers' CPU)", "build s (CPU / wall)", "run s"))


def print_serial_row(name, m):
    items = " + ".join(str(n) for n in m["items"])
    idle = " / ".join(f"{f:.0%}" for f in m["idle"])
    tails = ", ".join(f"{t:.3f}" for t in m["tails"])
    print(f"| {name} | {m['scheduled']:.2f}x | {items} | {m['item_cpu_mean']:.3f} / "
          f"{m['item_cpu_max']:.3f} | "
          f"{m['main_cpu_per_item'] * 1e3:.2f} | {idle} | {m['queued']:.0%} | {tails} | "
          f"{m['choice'][0]:.3f} / "
          f"{m['choice'][1]:.3f} | {m['build'][0]:.3f} / {m['build'][1]:.3f} | "
          f"{m['run']:.3f} |", flush=True)


def f12_share(name, scale, repeats):
    """F12 of a benchmark scene on the session's 2-worker pool (export and RenderResult
    writes included, the pool and BVH warm), with each band's RenderResult written again
    for every refinement (REFRESH 0, as before ShownBands) and as shipped, taken in turn:
    {refresh: (wall s, Blender's CPU s, the workers' CPU s, export s)}, the run with the
    smallest CPU share of each."""
    addon = register_addon()
    final_render = importlib.import_module(f"{addon.__name__}.engine.final_render")
    from tests.support.blender import latest_render_stats

    spec = SCENES[name]
    spec["build"](int(spec["size"][0] * scale), int(spec["size"][1] * scale))
    bpy.context.scene.lumina.threads = 2
    bpy.ops.render.render()  # starts the pool, builds the BVH
    shipped, best = final_render.REFRESH, {}
    try:
        for _ in range(repeats):
            for refresh in (0.0, shipped):
                final_render.REFRESH = refresh
                start_cpu, start = time.process_time(), time.perf_counter()
                bpy.ops.render.render()
                wall, cpu = time.perf_counter() - start, time.process_time() - start_cpu
                pool = addon.engine.tracer.workers.worker_pool(2)
                stats = latest_render_stats()
                run = (wall, cpu, sum(w.cpu for w in pool.workers), stats["export_seconds"],
                       cpu_phases(start_cpu, stats["cpu_marks"], time.process_time()))
                if refresh not in best or run[1] / run[2] < best[refresh][1] / best[refresh][2]:
                    best[refresh] = run
    finally:
        final_render.REFRESH = shipped
    return best


# The 2-worker schedules of a scene's row: as shipped, with the barrier between the
# passes, and equal bands with uncut refinements after the barrier.
WAYS = (("serial", ""), ("serial_barrier", " (barrier)"), ("serial_uniform", " (equal bands)"))


def print_ways(rows, print_row):
    for row in rows:
        for key, suffix in WAYS:
            print_row(row["scene"] + suffix, row[key])


def print_idle_head():
    print_head(("scene", "run s") + tuple(f"idle {place} ms" for place in IDLE_PLACES))


def print_idle_row(name, m):
    cells = [" / ".join(f"{w[place] * 1e3:.0f}" for w in m["idle_where"])
             for place in IDLE_PLACES]
    print(f"| {name} | {m['run']:.3f} | " + " | ".join(cells) + " |", flush=True)


# Where Blender's CPU of an F12 goes: before engine.render is called (the depsgraph's
# evaluation: modifiers, Subdivision), Lumina's export, the renderer's set-up (scene keys,
# shared memory, the workers' load), the render (scheduling, RenderResult writes), after
# it (Blender's own: the image editor, freeing the render's depsgraph).
F12_PHASES = ("depsgraph", "export", "set-up", "render", "after")


def cpu_phases(start, marks, end):
    """Blender's CPU seconds of one F12 by F12_PHASES, from final_render's cpu_marks."""
    points = (start, marks["entry"], marks["exported"], marks["built"], marks["traced"], end)
    return dict(zip(F12_PHASES, (b - a for a, b in zip(points, points[1:]))))


def print_f12(name, best):
    for refresh, (wall, cpu, workers_cpu, export, phases) in best.items():
        how = "every refinement written" if refresh == 0 else f"REFRESH {refresh} s"
        split = ", ".join(f"{phase} {seconds:.3f} s ({seconds / max(workers_cpu, 1e-9):.1%})"
                          for phase, seconds in phases.items())
        print(f"- F12 of {name}, 2 workers, {how}: {wall:.2f} s (export {export:.2f} s); "
              f"Blender's CPU {cpu:.2f} s against the workers' {workers_cpu:.2f} s "
              f"(**{cpu / max(workers_cpu, 1e-9):.1%}**): {split}", flush=True)


def bench_cluster(scale, repeats):
    """Per-item overhead of a LocalCluster (2 workers) against the 2-worker pool, on the
    showcase, and the setup (connect, upload, scatter, BVH) of a first render."""
    from distributed import LocalCluster

    addon, data, pixels = export("showcase", scale)
    tracer = addon.engine.tracer
    cluster_module = importlib.import_module(f"{addon.__name__}.engine.cluster")
    data.settings.threads = 2
    pool = tracer.workers.worker_pool(2)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        start = time.perf_counter()
        client = cluster_module.connect(cluster.scheduler_address)
        first = cluster_module.ClusterRenderer(data, client)
        first.run()
        setup = time.perf_counter() - start - first.render_seconds
        cluster_s, pool_s = [], []
        for _ in range(repeats):
            renderer = cluster_module.ClusterRenderer(data, client)
            renderer.run()
            cluster_s.append(renderer.render_seconds)
            pool_s.append(pooled_render(tracer, data, pool)[0])
        items = renderer.work_items
        client.close()
    return {"pixels": pixels, "items": items, "cluster_s": min(cluster_s),
            "pool_s": min(pool_s), "setup_s": setup,
            "chunk_rays": data.settings.chunk_rays}


CLUSTER_CHILD = """
import json, sys
from scripts.bench_workers import bench_cluster
print(json.dumps(bench_cluster(float(sys.argv[1]), int(sys.argv[2]))))
"""


def cluster_in_subprocess(scale, repeats):
    """bench_cluster in a `python -c` child: distributed's nannies spawn their workers,
    and spawn imports the parent's __main__ again (this script, which imports bpy); a -c
    main has no file to import."""
    from tests.support.processes import run_python

    run = run_python(["-c", CLUSTER_CHILD, str(scale), str(repeats)], timeout=3600)
    lines = [line for line in run.stdout.splitlines() if line.startswith("{")]
    if run.returncode != 0 or not lines:
        raise RuntimeError(f"the cluster benchmark failed:\n{run.stderr[-3000:]}")
    return json.loads(lines[-1])


def print_cluster(c):
    overhead = (c["cluster_s"] - c["pool_s"]) / c["items"]
    print(f"\nDask LocalCluster (2 workers, 127.0.0.1) on the showcase {c['pixels']}: "
          f"{c['cluster_s']:.3f} s against {c['pool_s']:.3f} s on the 2-worker pool, "
          f"{c['items']} items: {overhead * 1e3:.1f} ms overhead per item (2 in flight); "
          f"first render's setup (connect, upload, scatter, BVH) {c['setup_s']:.2f} s.")
    width, height = map(int, c["pixels"].split("x"))
    pixels = width * height
    per_pixel = c["pool_s"] / pixels  # seconds per pixel on this machine's 2 cores
    for cores in (8, 16, 64):
        # The cluster wins when this machine's time exceeds the cluster's: setup, the
        # items' overhead, and the work spread over `cores` instead of 2.
        gain = per_pixel * (1.0 - 2.0 / cores) - overhead * 2.0 / cores / c["chunk_rays"]
        size = c["setup_s"] / gain if gain > 0 else float("inf")
        print(f"- a cluster of {cores} cores of this speed pays off from about "
              f"{size / 1e6:.1f} M pixels of showcase-like work (first render, setup "
              f"included); from the second F12 the setup is only the BVH.")


def print_f12_table(scale, repeats):
    print(f"\nF12, best CPU share of {repeats}, the two ways taken in turn:")
    for name in F12_SCENES:
        print_f12(name, f12_share(name, scale, repeats))


def print_load(when):
    with open("/proc/loadavg") as load:
        print(f"Load average {when}: {load.read().split()[:3]}", flush=True)


def main():
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="quarter size, one repeat")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--scenes", default=",".join(TABLE_SCENES))
    parser.add_argument("--cluster-only", action="store_true", help="the Dask part alone")
    parser.add_argument("--f12-only", action="store_true", help="the F12 CPU split alone")
    parser.add_argument("--same-items", action="store_true",
                        help="each band's CPU on 1 and 2 workers, the same bands")
    parser.add_argument("--workers-only", action="store_true",
                        help="the scenes' tables alone (no F12, no cluster)")
    args = parser.parse_args()
    scale, repeats = (0.25, 1) if args.quick else (1.0, args.repeats)
    if args.cluster_only:
        print_cluster(cluster_in_subprocess(scale, repeats))
        return
    if args.f12_only:
        print_load("before")
        print_f12_table(scale, repeats)
        print_load("after")
        return
    addon = register_addon()
    workers = addon.engine.tracer.workers
    with open("/proc/loadavg") as load:
        print(f"Machine: {machine_line()}; load average before: {load.read().split()[:3]}")
    start = time.perf_counter()
    pools = {1: workers.WorkerPool(1), 2: workers.WorkerPool(2)}
    print(f"Pool start-up: 1 worker {pools[1].start_seconds:.2f} s, 2 workers "
          f"{pools[2].start_seconds:.2f} s (started one after the other, "
          f"{time.perf_counter() - start:.2f} s in all)")
    idle = max(private_mib(pid) for pid in pools[2].pids)
    if args.same_items:
        print(f"\nThe same bands on 1 and 2 workers, {repeats} runs round robin:\n")
        print_same_head()
        for name in args.scenes.split(","):
            print_same(name, same_items(name, pools, repeats, scale))
        for pool in pools.values():
            pool.close()
        print_load("after")
        return
    print(f"\nBest of {repeats} ({repeats * SHORT_ROUNDS} where one worker takes under "
          f"{SHORT_SECONDS} s of CPU), round robin; BVH built before timing (F12 after F12).\n")
    print_table_head()
    rows = []
    for name in args.scenes.split(","):
        rows.append(bench_scene(name, pools, repeats, scale))
        print_scene_rows(rows[-1:], idle)
    print("\nWhere two workers wait (the best 2-worker run of each scene; CPU seconds do not "
          "depend on the load, walls do):\n")
    print_serial_head()
    print_ways(rows, print_serial_row)
    print("\nWhere each worker's idle seconds fall (worker 0 / worker 1, the best 2-worker "
          "run):\n")
    print_idle_head()
    print_ways(rows, print_idle_row)
    for pool in pools.values():
        pool.close()
    if args.workers_only:
        return
    print_f12_table(scale, repeats)
    print_cluster(cluster_in_subprocess(scale, repeats))
    with open("/proc/loadavg") as load:
        print(f"\nLoad average after: {load.read().split()[:3]}")


if __name__ == "__main__":
    main()
