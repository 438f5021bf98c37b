"""`make bench`: the benchmark tables. Each scene is exported from real Blender, its BVH
built, rendered, and the same rays replayed through a bare `EmbreeScene.run` loop (the
floor: the time Embree itself needs for those rays, with the same thread count)."""

import argparse
import os
import platform
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path[:0] = [str(ROOT / "scripts"), str(ROOT / "tests")]

import bpy  # noqa: E402

from blender_support import register_addon  # noqa: E402
from scenes import build_showcase, build_dense_suzanne  # noqa: E402


def replay_floor(accel, threads):
    """Seconds for the recorded rays through bare EmbreeScene.run calls, on `threads`."""
    start = time.perf_counter()
    with ThreadPoolExecutor(max_workers=threads) as pool:
        list(pool.map(accel.replay, accel.recorded))
    return time.perf_counter() - start


REPEATS = 3  # best of three: these machines are shared and noisy


def bench_scene(name, scene, thread_counts=(1, 0)):
    """Export once; per thread count, the best of REPEATS renders and of REPEATS floors."""
    addon = sys.modules["lumina"]
    export, tiles = addon.engine.export, addon.engine.tiles
    depsgraph = bpy.context.evaluated_depsgraph_get()
    report = export.ExportReport()
    data = export.export_scene(depsgraph, report)
    rows = []
    for threads in thread_counts:
        data.settings.threads = threads
        runs = []
        for _ in range(REPEATS):
            renderer = tiles.TileRenderer(data, record_rays=True)
            renderer.run()
            runs.append(renderer)
        best = min(runs, key=lambda r: r.render_seconds)
        count = tiles.thread_count(threads)
        floor = min(replay_floor(best.accel, count) for _ in range(REPEATS))
        rays = best.accel.stats.rays
        total = sum(rays.values())
        rows.append({
            "scene": name, "triangles": len(data.faces),
            "pixels": f"{data.camera.width}x{data.camera.height}", "threads": count,
            "export_s": report.seconds, "bvh_s": min(r.build_seconds for r in runs),
            "render_s": best.render_seconds, "rays": rays, "total_rays": total,
            "mrays_s": total / best.render_seconds / 1e6, "floor_s": floor,
            "ratio": best.render_seconds / floor,
        })
        del runs, best
    return rows


def print_table(rows):
    header = ("| scene | triangles | pixels | threads | export s | BVH s | render s | camera rays "
              "| shadow rays | Mrays/s | floor s | render/floor |")
    lines = [header, "|" + "---|" * (header.count("|") - 1)]
    for r in rows:
        lines.append(
            f"| {r['scene']} | {r['triangles']:,} | {r['pixels']} | {r['threads']} "
            f"| {r['export_s']:.2f} | {r['bvh_s']:.2f} | {r['render_s']:.2f} "
            f"| {r['rays'].get('camera', 0):,} | {r['rays'].get('shadow', 0):,} "
            f"| {r['mrays_s']:.2f} | {r['floor_s']:.2f} | {r['ratio']:.2f} |")
    return "\n".join(lines)


def machine_line():
    cpu = platform.processor() or platform.machine()
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, bpy {bpy.app.version_string}"


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="small resolutions, for a smoke run")
    args = parser.parse_args()
    register_addon()
    scale = 0.25 if args.quick else 1.0
    rows = bench_scene("showcase", build_showcase(int(1280 * scale), int(720 * scale)))
    scene = build_dense_suzanne(int(1920 * scale), int(1080 * scale),
                                levels=3 if args.quick else 5)
    rows += bench_scene("suzanne-1M", scene)
    print(f"Machine: {machine_line()}")
    print(f"Best of {REPEATS} runs each; floor = the same rays through bare EmbreeScene.run "
          "calls on the same number of threads")
    print(print_table(rows))


if __name__ == "__main__":
    main()
