"""The viewport's latencies (issue 8; docs/viewport.md).

On the showcase (tests/support/scenes.py) at a viewport size (default 1280 x 720), exported
through the depsgraph as the viewport's first view_update would:

1. progressive passes: seconds from restart() to the coarse (1/8), full-resolution and
   anti-aliased images, for the first view (BVH built) and for a view change (BVH kept),
   with work items of 2^14 (the viewport's) and 2^16 (F12's) camera rays;
2. cancellation: restarts at random moments of the passes; from restart() to the moment
   the pass in flight returned (cancel latency) and to the new view's coarse image;
3. re-export: a full export_scene against ExportCache.sync after moving one object,
   editing a material, moving the camera, editing a mesh (milliseconds, meshes read), on
   the showcase and with a dense sphere (about 1M triangles) added.

Wall times on a shared machine: the best or the median of a few runs, as labelled.
"""

import argparse
import dataclasses
import random
import statistics
import time
from pathlib import Path

import bpy

from scripts.machine import machine_line
from tests.support import scenes
from tests.support.blender import register_addon

ROOT = Path(__file__).resolve().parent.parent


def passes_table(engine, scene, other_camera, chunks, repeats):
    viewport = engine.tracer.progressive
    rows = []
    for chunk in chunks:
        best = {}
        for _ in range(repeats):
            r = viewport.ProgressiveRenderer(chunk_rays=chunk)
            try:
                for label, view in (("first view (BVH built)", scene),
                                    ("view change (BVH kept)",
                                     viewport.with_camera(scene, other_camera))):
                    number = r.restart(view)
                    assert r.wait(600) and r.error is None, r.error
                    times = {name: s for v, name, s in r.passes if v == number}
                    previous = best.get(label)
                    if previous is None or times["antialiased"] < previous["antialiased"]:
                        best[label] = times
            finally:
                r.close()
        for label, times in best.items():
            rows.append((chunk, label, times))
    print(f"\n### Progressive passes, {scene.camera.width} x {scene.camera.height}, "
          f"{scene.settings.antialiasing} n = {scene.settings.samples} "
          f"(best of {repeats})\n")
    print("| work item (rays) | view | coarse 1/8 (s) | full (s) | anti-aliased (s) |")
    print("|---|---|---|---|---|")
    for chunk, label, t in rows:
        print(f"| 2^{chunk.bit_length() - 1} | {label} | {t['coarse']:.3f} | {t['full']:.3f} "
              f"| {t['antialiased']:.3f} |")


def cancel_table(engine, scene, other_camera, chunks, restarts, seed=1):
    viewport = engine.tracer.progressive
    views = [scene, viewport.with_camera(scene, other_camera)]
    print(f"\n### Cancellation: {restarts} restarts at random moments\n")
    print("| work item (rays) | cancel latency median (s) | max (s) | "
          "new coarse image median (s) | max (s) |")
    print("|---|---|---|---|---|")
    for chunk in chunks:
        rng = random.Random(seed)
        r = viewport.ProgressiveRenderer(chunk_rays=chunk)
        latencies, coarse = [], []
        try:
            r.restart(views[0])
            r.wait(600)  # the BVH is built once, outside the measurement
            for i in range(restarts):
                old = r.restart(views[i % 2])
                time.sleep(rng.uniform(0.05, 2.5))
                at = time.perf_counter()
                new = r.restart(views[(i + 1) % 2])
                while not any(v == new and name == "coarse" for v, name, _ in r.passes):
                    time.sleep(0.001)
                stopped = [h for h in r.history if h[0] == old and h[4]]
                if stopped:
                    latencies.append(stopped[0][5] - at)
                coarse.append(next(s for v, name, s in r.passes
                                   if v == new and name == "coarse"))
                r.wait(600)
        finally:
            r.close()
        print(f"| 2^{chunk.bit_length() - 1} | {statistics.median(latencies):.3f} | "
              f"{max(latencies):.3f} | {statistics.median(coarse):.3f} | "
              f"{max(coarse):.3f} |")


class Updates:
    """ExportCache.sync in a depsgraph_update_post handler, timed."""

    def __init__(self, engine, camera):
        self.cache = engine.export.ExportCache()
        self.camera = camera
        self.depsgraph = bpy.context.evaluated_depsgraph_get()
        self.cache.sync(self.depsgraph, camera)
        self.seconds = None
        bpy.app.handlers.depsgraph_update_post.append(self.handler)

    def handler(self, scene, depsgraph):
        start = time.perf_counter()
        self.cache.sync(depsgraph, self.camera, depsgraph.updates)
        self.seconds = time.perf_counter() - start

    def step(self, change):
        reads = self.cache.mesh_reads
        change()
        self.depsgraph.update()
        return self.seconds, self.cache.mesh_reads - reads

    def close(self):
        bpy.app.handlers.depsgraph_update_post.remove(self.handler)


def add_dense_sphere(rings):
    """A UV sphere of about 4 x rings^2 triangles beside the showcase (export cost)."""
    bpy.ops.mesh.primitive_uv_sphere_add(segments=2 * rings, ring_count=rings, radius=0.8,
                                         location=(4.0, -2.0, 0.8))
    bpy.context.active_object.name = "Dense"
    bpy.context.view_layer.update()


def export_table(engine):
    export = engine.export
    depsgraph = bpy.context.evaluated_depsgraph_get()
    camera = export.export_camera(bpy.context.scene, depsgraph)
    full = []
    for _ in range(3):
        report = export.ExportReport()
        data = export.export_scene(depsgraph, report)
        full.append(report.seconds)
    updates = Updates(engine, camera)
    try:
        rows = [("export_scene (F12, everything)", min(full), "all")]
        def move(name):  # every call a new place, so each step is a real change
            obj = bpy.data.objects[name]
            obj.location = (obj.location[0] + 0.1, obj.location[1], obj.location[2])

        rows.append(("move one object", *updates.step(lambda: move("Box"))))

        def recolour():
            colour = bpy.data.materials["Box"].node_tree.nodes["Principled BSDF"].inputs[0]
            colour.default_value = (colour.default_value[0] * 0.9, 0.2, 0.1, 1.0)

        rows.append(("edit a material", *updates.step(recolour)))
        rows.append(("move the camera", *updates.step(lambda: move("Camera"))))

        def edit_mesh():
            mesh = bpy.data.objects["Box"].data
            mesh.vertices[0].co.z += 0.1
            mesh.update()

        rows.append(("edit one mesh", *updates.step(edit_mesh)))
    finally:
        updates.close()
    print(f"\n### Re-export ({len(data.faces)} triangles, {len(data.object_names)} "
          "objects)\n")
    print("| change | export (ms) | meshes read |")
    print("|---|---|---|")
    for label, seconds, reads in rows:
        print(f"| {label} | {seconds * 1e3:.1f} | {reads} |")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, nargs=2, default=(1280, 720))
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--restarts", type=int, default=12)
    parser.add_argument("--chunks", type=int, nargs="+", default=(14, 16),
                        help="work item sizes to compare, as powers of two")
    parser.add_argument("--dense-rings", type=int, default=512,
                        help="rings of the dense sphere added for the re-export table")
    parser.add_argument("--only-export", action="store_true")
    args = parser.parse_args()
    # engine.tracer.progressive and engine.export, as Blender has them
    engine = register_addon().engine
    scenes.build_showcase(*args.size)
    scene = engine.export.export_scene(bpy.context.evaluated_depsgraph_get())
    camera = scene.camera
    turned = camera.cam_to_world.copy()
    turned[:3, 3] += (0.4, 0.3, 0.1)  # a small orbit: what a drag in the viewport does
    other = dataclasses.replace(camera, cam_to_world=turned)
    print(machine_line())
    chunks = [1 << c for c in args.chunks]
    if not args.only_export:
        passes_table(engine, scene, other, chunks, args.repeats)
        cancel_table(engine, scene, other, chunks, args.restarts)
    export_table(engine)
    if args.dense_rings:
        add_dense_sphere(args.dense_rings)
        export_table(engine)


if __name__ == "__main__":
    main()
