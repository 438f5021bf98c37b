"""`make demo`: build the showcase scene in code and render it with Lumina through Blender."""

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path[:0] = [str(ROOT / "scripts"), str(ROOT / "tests")]

import bpy  # noqa: E402

from blender_support import register_addon  # noqa: E402
from scenes import build_showcase  # noqa: E402


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--output", default=str(ROOT / "out" / "showcase.png"))
    parser.add_argument("--width", type=int, default=1280)
    parser.add_argument("--height", type=int, default=720)
    args = parser.parse_args()
    addon = register_addon()
    scene = build_showcase(args.width, args.height)
    output = Path(args.output).resolve()
    output.parent.mkdir(parents=True, exist_ok=True)
    scene.render.filepath = str(output)
    scene.render.image_settings.file_format = "PNG"
    start = time.perf_counter()
    bpy.ops.render.render(write_still=True)
    wall = time.perf_counter() - start
    stats = addon.engine.render_engine.LAST_RENDER_STATS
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
