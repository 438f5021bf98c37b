"""Depth of field: what a defocused render costs against the pinhole one (issue 18;
docs/camera.md).

The showcase built in real Blender and exported through the depsgraph, rendered with the
user default (ADAPTIVE, n = 4) as a pinhole camera and with the camera's depth of field
focused on Suzanne (Camera > Depth of Field > Focus Object) at several F-stops. For each:
wall time of BandRenderer.run() with all cores (best of --repeats rounds, taken round
robin) and the least process CPU time of those runs (what a shared machine's load changes
least), the pixels refined (edges and defocus) and those whose strata sampled the lens,
camera and pinhole-depth rays, all rays, and the widest circle of confusion in the frame.
Prints a markdown table.
"""

import argparse
import pickle
import time
from dataclasses import replace

import bpy
import numpy as np

from scripts.machine import machine_line
from tests.support import scenes
from tests.support.blender import register_addon

FSTOPS = (2.8, 1.4, 0.5)


def export(fstop):
    """The showcase's SceneData with the camera focused on Suzanne at `fstop` (None: DOF
    off)."""
    camera = bpy.context.scene.camera.data
    camera.dof.use_dof = fstop is not None
    if fstop is not None:
        camera.dof.focus_object = bpy.data.objects["Suzanne"]
        camera.dof.aperture_fstop = fstop
    addon = register_addon()
    report = addon.engine.export.ExportReport()
    data = addon.engine.export.export_scene(bpy.context.evaluated_depsgraph_get(), report)
    return data, addon


def render(addon, data):
    renderer = addon.engine.tracer.bands.BandRenderer(data)
    cpu = time.process_time()
    renderer.run()
    cpu = time.process_time() - cpu
    return renderer, cpu


def main():
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--width", type=int, default=1280)
    parser.add_argument("--height", type=int, default=720)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--save-pinhole", metavar="PATH",
                        help="also pickle the pinhole SceneData to PATH (to time other code "
                             "on the same scene)")
    args = parser.parse_args()
    register_addon()
    scenes.build_showcase(args.width, args.height)
    if args.save_pinhole:
        with open(args.save_pinhole, "wb") as out:
            pickle.dump(export(None)[0], out)
    cases = [("pinhole", None)] + [(f"f/{f:g}", f) for f in FSTOPS]
    exported = {name: export(fstop) for name, fstop in cases}
    best = {name: (None, float("inf"), float("inf")) for name, _ in cases}
    for _ in range(args.repeats):
        for name, _ in cases:
            data, addon = exported[name]
            renderer, cpu = render(addon, replace(data))
            if renderer.render_seconds < best[name][1]:
                best[name] = (renderer, renderer.render_seconds, min(cpu, best[name][2]))
    print("## Depth of field on the showcase\n")
    print(f"Machine: {machine_line()}.")
    print(f"{args.width}x{args.height}, ADAPTIVE n = 4, focus object Suzanne; time: "
          f"BandRenderer.run(), all cores, best of {args.repeats}.\n")
    print("| camera | aperture radius | widest CoC (px) | s | CPU s | CPU vs pinhole | "
          "refined px | lens px | camera rays | pinhole-depth rays | all rays |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    base = best["pinhole"][2]
    for name, _ in cases:
        renderer, seconds, cpu = best[name]
        camera = renderer.scene.camera
        tracer_camera = exported[name][1].engine.tracer.camera
        depth = renderer.film.depth
        coc = tracer_camera.circle_of_confusion_pixels(camera, depth[np.isfinite(depth)])
        widest = float(coc.max()) if coc.size else 0.0
        rays = renderer.accel.stats.rays
        print(f"| {name} | {camera.aperture_size:.4g} | {widest:.2f} | {seconds:.2f} | "
              f"{cpu:.2f} | {cpu / base:.2f}x | {renderer.refined_pixels:,} | "
              f"{renderer.lens_pixels:,} | {rays.get('camera', 0):,} | "
              f"{rays.get('pinhole depth', 0):,} | {sum(rays.values()):,} |")


if __name__ == "__main__":
    main()
