"""The showcase and its Cycles twin, rendered in one process (issue 9's comparison).

The twin is the same Blender scene (tests/support/scenes.py build_showcase: the same geometry,
lights, camera, resolution and Principled materials, the glass and metal included) with the
render engine switched to Cycles on the CPU with the same fixed thread count. Lumina's
analytic spheres are UV-sphere meshes (48 x 24, smooth) to Cycles. Cycles keeps its default
light paths (a path tracer: up to 12 bounces, indirect light included); denoising and
adaptive sampling are off so that "16 samples" means 16 samples in every pixel.

Every render is F12 through Blender (bpy.ops.render.render, wall time: export or sync, BVH,
render, the result written back): Lumina with its user default (ADAPTIVE, n = 4), Cycles at
16 samples and at 1 sample, then Lumina again (the best of its two is kept), so machine
load hits both engines alike.

    .venv/bin/python -m scripts.cycles_twin [--threads 2] [--quick] [--json]
"""

import argparse
import json
import time
from pathlib import Path

import bpy

from scripts.machine import machine_line
from tests.support.blender import latest_render_stats, register_addon
from tests.support.scenes import build_showcase

ROOT = Path(__file__).resolve().parent.parent


def build_twin(width, height, threads):
    """The showcase, set up for either engine: Lumina's settings and Cycles' both."""
    scene = build_showcase(width, height)
    scene.render.threads_mode = "FIXED"
    scene.render.threads = threads
    scene.lumina.threads = threads
    scene.lumina.antialiasing = "ADAPTIVE"
    scene.lumina.samples = 4
    cycles = scene.cycles
    cycles.device = "CPU"
    cycles.use_adaptive_sampling = False
    cycles.use_denoising = False
    return scene


def timed_render(scene, engine, samples=None):
    scene.render.engine = engine
    if samples is not None:
        scene.cycles.samples = samples
    start = time.perf_counter()
    bpy.ops.render.render()
    return time.perf_counter() - start


def compare(width=1280, height=720, threads=2):
    register_addon()
    scene = build_twin(width, height, threads)
    lumina = [timed_render(scene, "LUMINA")]
    lumina_stats = dict(latest_render_stats())
    cycles_16 = timed_render(scene, "CYCLES", 16)
    cycles_1 = timed_render(scene, "CYCLES", 1)
    lumina.append(timed_render(scene, "LUMINA"))
    return {"pixels": f"{width}x{height}", "threads": threads, "lumina_s": min(lumina),
            "lumina_runs_s": lumina, "cycles_16_s": cycles_16, "cycles_1_s": cycles_1,
            "lumina_render_s": lumina_stats.get("render_seconds"),
            "lumina_stages": lumina_stats.get("stages"),
            "cycles_max_bounces": scene.cycles.max_bounces}


def main():
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--quick", action="store_true", help="320x180")
    parser.add_argument("--json", action="store_true", help="one JSON line (scripts/bench.py)")
    args = parser.parse_args()
    size = (320, 180) if args.quick else (1280, 720)
    result = compare(*size, threads=args.threads)
    if args.json:
        print(json.dumps(result))
        return
    print(f"Machine: {machine_line()}")
    print(f"Showcase {result['pixels']}, {args.threads} threads, F12 wall time: Lumina "
          f"ADAPTIVE n=4 {result['lumina_s']:.2f} s (runs {result['lumina_runs_s']}), "
          f"Cycles 16 samples {result['cycles_16_s']:.2f} s, 1 sample "
          f"{result['cycles_1_s']:.2f} s; Lumina / Cycles 16 = "
          f"{result['lumina_s'] / result['cycles_16_s']:.3f}, / Cycles 1 = "
          f"{result['lumina_s'] / result['cycles_1_s']:.2f}; Lumina's stages: "
          f"{result['lumina_stages']}")


if __name__ == "__main__":
    main()
