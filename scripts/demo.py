"""`make demo`: build the showcase scene in code and render it with Lumina through Blender."""

import argparse
import time
from pathlib import Path

import bpy

from tests.support.blender import latest_render_stats, register_addon
from tests.support.scenes import build_showcase

ROOT = Path(__file__).resolve().parent.parent


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--output", default=str(ROOT / "out" / "showcase.png"))
    parser.add_argument("--width", type=int, default=1280)
    parser.add_argument("--height", type=int, default=720)
    args = parser.parse_args()
    register_addon()
    scene = build_showcase(args.width, args.height)
    output = Path(args.output).resolve()
    output.parent.mkdir(parents=True, exist_ok=True)
    scene.render.filepath = str(output)
    scene.render.image_settings.file_format = "PNG"
    start = time.perf_counter()
    bpy.ops.render.render(write_still=True)
    wall = time.perf_counter() - start
    stats = latest_render_stats()
    rays = sum(stats["rays"].values())
    by_kind = ", ".join(f"{k} {v:,}" for k, v in stats["rays"].items())
    print(f"Lumina showcase {args.width}x{args.height} -> {output}")
    print(f"  render time {wall:.2f} s (export {stats['export_seconds']:.2f} s, BVH "
          f"{stats['build_seconds']:.2f} s, tracing {stats['render_seconds']:.2f} s)")
    print(f"  rays traced {rays:,} ({by_kind})")
    print(f"  {rays / stats['render_seconds'] / 1e6:.2f} Mrays/s while tracing, "
          f"{rays / wall / 1e6:.2f} Mrays/s over the whole render")


if __name__ == "__main__":
    main()
