"""The cost of image textures (issue 14's speed target): the showcase as it is, and with
every material textured (its own 2048 x 2048 8-bit RGBA image on Base Color through the
compiled node program), traced on two threads, alternated, best of N; the ratio beside the
target of 1.3, of wall seconds and of this process's CPU seconds (which other jobs on the
machine disturb less than the wall clock: docs/materials.md "Speed"). Also the export
time of the textured scene (first export, then a second whose textures come from the
cache) and the bytes the textures hold.

    .venv/bin/python -m scripts.bench_shader_graph [--quick]
"""

import argparse
import time

import bpy
import numpy as np

from scripts.machine import machine_line
from tests.support import scenes
from tests.support.cycles import ensure_lumina
from tests.support.shader_graphs import link, node, packed_image, smooth_rgba

TARGET = 1.3


def texture_every_material(size):
    """An Image Texture of its own on each material's Base Color (Principled) or Color."""
    for i, material in enumerate(bpy.data.materials):
        tree = material.node_tree
        shader = next((n for n in tree.nodes if n.bl_idname.startswith("ShaderNodeBsdf")), None)
        if shader is None:
            continue
        socket = shader.inputs.get("Base Color") or shader.inputs.get("Color")
        image = packed_image(f"Texture {i}", smooth_rgba(size, size, seed=i))
        link(tree, node(tree, "ShaderNodeTexImage", image=image).outputs["Color"], socket)


def export(addon):
    start = time.perf_counter()
    data = addon.engine.export.export_scene(bpy.context.evaluated_depsgraph_get())
    return data, time.perf_counter() - start


def trace_seconds(data, threads=2):
    """(wall, CPU) seconds of one render."""
    from engine.tracer.bands import render_scene
    data.settings.threads = threads
    cpu = time.process_time()
    wall = render_scene(data).render_seconds
    return wall, time.process_time() - cpu


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="320 x 180, 256^2, 1 round")
    args = parser.parse_args()
    width, height, size, rounds = (320, 180, 256, 1) if args.quick else (1280, 720, 2048, 5)
    addon = ensure_lumina()
    scenes.build_showcase(width, height)
    plain, _ = export(addon)
    texture_every_material(size)
    textured, first_export = export(addon)
    _, cached_export = export(addon)
    times = {"untextured": [], "textured": []}
    for _ in range(rounds):  # alternated, so load changes hit both alike
        times["untextured"].append(trace_seconds(plain))
        times["textured"].append(trace_seconds(textured))
    best = {k: min(w for w, _ in v) for k, v in times.items()}
    cpu = {k: min(c for _, c in v) for k, v in times.items()}
    ratio = best["textured"] / best["untextured"]
    textures = textured.textures
    print(machine_line())
    print(f"showcase {width} x {height}, {len(textures)} textures of {size}^2 (8-bit RGBA), "
          f"two threads, best of {rounds}")
    print("| scene | trace s | CPU s |\n|---|---|---|")
    for name, seconds in best.items():
        print(f"| {name} | {seconds:.3f} | {cpu[name]:.3f} |")
    verdict = "met" if ratio <= TARGET else "NOT met"
    print(f"textured / untextured: {ratio:.2f} (target <= {TARGET}: {verdict}); CPU seconds "
          f"{cpu['textured'] / cpu['untextured']:.2f}")
    print(f"export of the textured scene: {first_export:.2f} s first, {cached_export:.2f} s "
          f"with the textures cached; textures hold "
          f"{sum(t.nbytes for t in textures) / 2**20:.0f} MiB")
    return 0  # a missed target is printed; `make bench` runs every benchmark


if __name__ == "__main__":
    np.seterr(all="ignore")
    raise SystemExit(main())
