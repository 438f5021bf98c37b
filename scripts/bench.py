"""`make bench`: the benchmark tables. Each scene is exported from real Blender, its BVH
built, rendered, and the same rays replayed through a bare `EmbreeScene.run` loop (the
floor: the time Embree itself needs for those rays, with the same thread count).

Then the depth-map table (docs/depth.md): the showcase and a 1..1000 corridor rendered with
the 'DEPTH' output, every covered pixel's depth encoded to 8 bits and decoded again, LINEAR
and INVERSE, the measured error beside the theoretical bound; and the showcase's depth map
rendered through Blender (F12) to a PNG whose levels are checked against the encoder."""

import argparse
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path[:0] = [str(ROOT / "scripts"), str(ROOT / "tests")]

import bpy  # noqa: E402

from blender_support import register_addon  # noqa: E402
from scenes import build_corridor, build_showcase, build_dense_suzanne  # noqa: E402
from machine import machine_line  # noqa: E402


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
        # Mrays/s counts rays, not the proxy queries that find spheres for them.
        total = sum(v for k, v in rays.items() if k != "sphere proxy")
        rows.append({
            "scene": name, "triangles": len(data.faces), "spheres": len(data.spheres),
            "pixels": f"{data.camera.width}x{data.camera.height}", "threads": count,
            "export_s": report.seconds, "bvh_s": min(r.build_seconds for r in runs),
            "render_s": best.render_seconds, "rays": rays, "total_rays": total,
            "mrays_s": total / best.render_seconds / 1e6, "floor_s": floor,
            "ratio": best.render_seconds / floor,
        })
        del runs, best
    return rows


def print_table(rows):
    header = ("| scene | triangles | spheres | pixels | threads | export s | BVH s | render s "
              "| camera rays | shadow rays | reflection rays | refraction rays "
              "| sphere proxy queries | Mrays/s | floor s | render/floor |")
    lines = [header, "|" + "---|" * (header.count("|") - 1)]
    for r in rows:
        rays = r["rays"]
        lines.append(
            f"| {r['scene']} | {r['triangles']:,} | {r['spheres']:,} | {r['pixels']} "
            f"| {r['threads']} | {r['export_s']:.2f} | {r['bvh_s']:.2f} | {r['render_s']:.2f} "
            + "".join(f"| {rays.get(k, 0):,} " for k in RAY_KINDS)
            + f"| {r['mrays_s']:.2f} | {r['floor_s']:.2f} | {r['ratio']:.2f} |")
    return "\n".join(lines)


RAY_KINDS = ("camera", "shadow", "reflection", "refraction", "sphere proxy")



# --- the depth map ------------------------------------------------------------------------

def depth_errors(name, scene):
    """Render the scene's depth with the 'DEPTH' output (camera rays only) and measure the
    8-bit encode / decode error of every covered pixel, for both encodings, with the
    automatic range (the visible geometry's nearest and farthest depth)."""
    addon = sys.modules["lumina"]
    export, tiles, depth = addon.engine.export, addon.engine.tiles, addon.engine.depth
    scene.lumina.output = "DEPTH"
    data = export.export_scene(bpy.context.evaluated_depsgraph_get())
    renderer = tiles.render_scene(data)
    # Camera rays only ('sphere proxy' counts the broad phase of those same camera rays
    # against analytic spheres, not rays of their own).
    assert set(renderer.accel.stats.rays) <= {"camera", "sphere proxy"}, renderer.accel.stats.rays
    z = renderer.film.depth
    z = z[~depth.is_miss(z)].astype(np.float64)
    near, far = depth.auto_depth_range(z)
    rows = []
    for encoding in depth.ENCODINGS:
        levels = depth.encode_depth(z, near, far, encoding)
        error = np.abs(depth.decode_depth(levels, near, far, encoding) - z)
        relative = error / z
        bound = depth.error_bound(z, near, far, encoding)
        sup_abs, sup_rel = depth.sup_error_bound(near, far, encoding)
        rows.append({
            "scene": name, "pixels": f"{data.camera.width}x{data.camera.height}",
            "covered": len(z), "near": near, "far": far, "encoding": encoding,
            "levels": len(np.unique(levels)), "max": error.max(),
            "rms": float(np.sqrt(np.mean(error ** 2))), "bound": sup_abs,
            "max_rel": relative.max(), "rms_rel": float(np.sqrt(np.mean(relative ** 2))),
            "bound_rel": sup_rel, "worst_over_bound": float((error / np.maximum(
                bound, 1e-300)).max()),
            "median_z": float(np.median(z)),
        })
    return rows


def print_depth_table(rows):
    header = ("| scene | covered px | near..far | encoding | levels used | max error | RMS "
              "error | bound (half a step) | max rel. | RMS rel. | rel. bound | worst "
              "pixel / its bound |")
    lines = [header, "|" + "---|" * (header.count("|") - 1)]
    for r in rows:
        lines.append(
            f"| {r['scene']} {r['pixels']} | {r['covered']:,} | {r['near']:.4g}..{r['far']:.4g} "
            f"| {r['encoding']} | {r['levels']} | {r['max']:.4g} | {r['rms']:.4g} "
            f"| {r['bound']:.4g} | {r['max_rel']:.3%} | {r['rms_rel']:.3%} "
            f"| {r['bound_rel']:.3%} | {r['worst_over_bound']:.6f} |")
    return "\n".join(lines)


def render_depth_png(path, width=640, height=360):
    """The showcase's depth map through Blender (F12, write_still) with the defaults (LINEAR,
    automatic range, near white), Standard view and no dither; returns how many pixels of
    the saved PNG differ from the encoder's levels (0: the file holds them exactly)."""
    import lumina.engine.render_engine as render_engine
    from blender_support import read_image

    addon = sys.modules["lumina"]
    depth = addon.engine.depth
    scene = build_showcase(width, height)
    scene.lumina.output = "DEPTH"
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    scene.render.dither_intensity = 0.0
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_mode = "RGB"
    scene.render.image_settings.color_depth = "8"
    scene.view_layers[0].use_pass_z = True
    path = Path(path).resolve()
    path.parent.mkdir(parents=True, exist_ok=True)
    captured = {}
    original = render_engine.LuminaRenderEngine._trace

    def keep_film(self, depsgraph, renderer, report, encoder=None):
        captured["film"] = renderer.film
        return original(self, depsgraph, renderer, report, encoder)

    render_engine.LuminaRenderEngine._trace = keep_film
    try:
        scene.render.filepath = str(path)
        scene.render.use_file_extension = False
        bpy.ops.render.render(write_still=True)
    finally:
        render_engine.LuminaRenderEngine._trace = original
    near, far = render_engine.LAST_RENDER_STATS["depth_range"]
    expected = depth.encode_depth(captured["film"].depth, near, far).reshape(height, width)
    stored = np.rint(read_image(path)[::-1, :, 0] * 255).astype(np.int64)
    return int((stored != expected).sum()), (near, far), path


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="small resolutions, for a smoke run")
    parser.add_argument("--only", choices=("speed", "depth"), help="one section only")
    parser.add_argument("--depth-image", default=str(ROOT / "out" / "showcase_depth.png"),
                        help="where the showcase's 640x360 depth map is written "
                             "(docs/showcase_depth.png in the README)")
    args = parser.parse_args()
    register_addon()
    scale = 0.25 if args.quick else 1.0
    print(f"Machine: {machine_line()}")
    if args.only != "depth":
        rows = bench_scene("showcase", build_showcase(int(1280 * scale), int(720 * scale)))
        scene = build_dense_suzanne(int(1920 * scale), int(1080 * scale),
                                    levels=3 if args.quick else 5)
        rows += bench_scene("suzanne-1M", scene)
        print(f"Best of {REPEATS} runs each; floor = the same rays through bare "
              "EmbreeScene.run calls on the same number of threads")
        print(print_table(rows))
    if args.only != "speed":
        w, h = int(1280 * scale), int(720 * scale)
        rows = depth_errors("showcase", build_showcase(w, h))
        rows += depth_errors("corridor", build_corridor(w, h))
        print()
        print("Depth map: 8-bit encode + decode of every covered pixel, automatic range; "
              "errors in scene units; bound = sup over [near, far] of the half-step bound")
        print(print_depth_table(rows))
        differing, (near, far), path = render_depth_png(args.depth_image)
        print(f"Showcase depth map 640x360 (LINEAR, near {near:.4g} white, far {far:.4g} "
              f"black) -> {path}: {differing} pixels of the PNG differ from the encoded "
              "levels")


if __name__ == "__main__":
    main()
