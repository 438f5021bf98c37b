"""`python -m scripts.bench_motion`: what motion blur costs (docs/motion-blur.md).

The showcase (tests/support/scenes.py) exported from real Blender and rendered on two
threads, best of N, with Lumina's defaults (ADAPTIVE, 4 x 4): as a still; with Render
Properties > Motion Blur on and nothing animated (it must be the still, bit for bit); with
Suzanne moving; with the mirror ball (an analytic sphere) moving; with the camera moving.
For each: export, BVH build (all time slices) and render seconds (and the render's CPU
seconds, steadier than wall time on a shared machine), the time slices, refined
pixels, the memory the renderer holds (resident set growth while it lives) and a digest of
the image.

--still-only runs the first case alone, so the same file run from an older checkout
measures the still before motion blur existed.
"""

import argparse
import hashlib
import time

import bpy

from scripts.machine import machine_line
from tests.support.blender import register_addon
from tests.support.scenes import build_showcase, set_linear


def resident_mib():
    with open("/proc/self/status") as status:
        for line in status:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return 0.0


def render_case(addon, name, runs, motion):
    scene = bpy.context.scene
    set_time = (lambda frame, subframe: scene.frame_set(frame, subframe=subframe)) \
        if motion else None
    report = addon.engine.export.ExportReport()
    start = time.perf_counter()
    kwargs = {"set_time": set_time} if motion else {}
    data = addon.engine.export.export_scene(bpy.context.evaluated_depsgraph_get(), report,
                                            **kwargs)
    export = time.perf_counter() - start
    data.settings.threads = 2
    best = None
    for _ in range(runs):
        before = resident_mib()
        renderer = addon.engine.tracer.bands.BandRenderer(data)
        held = resident_mib() - before
        cpu = time.process_time()
        renderer.run()
        cpu = time.process_time() - cpu
        seconds = (renderer.build_seconds, renderer.render_seconds)
        if best is None or sum(seconds) < sum(best[0]):
            best = (seconds, renderer, held, cpu)
        del renderer
    (build, render), renderer, held, cpu = best
    film = renderer.film
    digest = hashlib.sha256(film.rgba().tobytes()).hexdigest()[:12]
    slices = getattr(renderer, "slices", None)
    count = 1 if slices is None else slices.count
    print(f"{name:28s} export {export:6.3f} s  build {build:6.3f} s  render {render:6.3f} s  "
          f"(cpu {cpu:6.3f} s)  slices {count:2d}  refined {renderer.refined_pixels:7d}  "
          f"held {held:7.1f} MiB  triangles {len(data.faces)}  image {digest}")
    return digest


def keyframe_x(obj, start_frame, distance):
    """obj moves `distance` in x per frame around start_frame (linear keys)."""
    x = obj.location.x
    for frame, value in ((start_frame - 1, x - distance), (start_frame + 1, x + distance)):
        obj.location.x = value
        obj.keyframe_insert(data_path="location", index=0, frame=frame)
    set_linear(obj)


def render_image(scene, path):
    """F12 of the showcase with Suzanne moving 1 unit in x and the mirror ball 0.3 units
    the other way during a 1-frame shutter, into a PNG."""
    keyframe_x(bpy.data.objects["Suzanne"], 10, 1.0)
    keyframe_x(bpy.data.objects["Mirror Ball"], 10, -0.3)
    scene.frame_set(10)
    scene.render.use_motion_blur = True
    scene.render.motion_blur_shutter = 1.0
    scene.render.image_settings.file_format = "PNG"
    scene.render.filepath = str(path)
    scene.render.use_file_extension = False
    bpy.ops.render.render(write_still=True)


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=360)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--still-only", action="store_true")
    parser.add_argument("--image", help="render Suzanne and the mirror ball moving through "
                                        "F12 to this PNG (docs/motion-blur.png) and stop")
    args = parser.parse_args()
    addon = register_addon()
    print(machine_line())
    build_showcase(args.width, args.height)
    scene = bpy.context.scene
    scene.frame_set(10)
    if args.image:
        render_image(scene, args.image)
        return
    still = render_case(addon, "still", args.runs, motion=False)
    if args.still_only:
        return
    scene.render.use_motion_blur = True
    scene.render.motion_blur_shutter = 0.5
    on = render_case(addon, "motion blur on, still", args.runs, motion=True)
    print(f"  motion blur on, nothing moving: {'bit-identical' if on == still else 'DIFFERS'}")
    keyframe_x(bpy.data.objects["Suzanne"], 10, 1.0)
    scene.frame_set(10)
    render_case(addon, "Suzanne moving 0.5 / shutter", args.runs, motion=True)
    bpy.data.objects["Suzanne"].animation_data_clear()
    keyframe_x(bpy.data.objects["Mirror Ball"], 10, 1.0)
    scene.frame_set(10)
    render_case(addon, "Mirror Ball moving 0.5", args.runs, motion=True)
    bpy.data.objects["Mirror Ball"].animation_data_clear()
    keyframe_x(scene.camera, 10, 0.4)
    scene.frame_set(10)
    render_case(addon, "camera moving 0.2 / shutter", args.runs, motion=True)


if __name__ == "__main__":
    main()
