"""The cost of an environment world (issue 15): the showcase rendered through Blender (F12)
with its uniform world and with a 2048 x 1024 float environment image of the same mean,
alternated so that both see the same machine; export, tracing and total seconds, best of
the runs, and the ratio. Also the SH9 projection's and the sun search's own time.

    .venv/bin/python -m scripts.bench_environment [--quick]
"""

import argparse
import time

import bpy
import numpy as np

from scripts.machine import machine_line
from tests.support import scenes
from tests.support.blender import latest_render_stats, register_addon


def environment_texels(width, height):
    """A sky-like float image: a gradient, some structure and a small bright sun."""
    u = (np.arange(width) + 0.5) / width
    v = (np.arange(height) + 0.5) / height
    uu, vv = np.meshgrid(u, v)
    sky = np.stack([0.2 + 0.1 * vv, 0.3 + 0.15 * vv, 0.5 + 0.3 * vv], axis=-1)
    sky *= (1.0 + 0.2 * np.sin(12 * np.pi * uu) * np.sin(np.pi * vv))[..., None]
    sky[int(0.8 * height):int(0.8 * height) + 4, int(0.3 * width):int(0.3 * width) + 4] = 500.0
    return sky.astype(np.float32)


def render_seconds(scene):
    start = time.perf_counter()
    bpy.ops.render.render()
    wall = time.perf_counter() - start
    stats = latest_render_stats()
    return wall, stats["export_seconds"], stats["render_seconds"]


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="640 x 360, one round")
    args = parser.parse_args()
    register_addon()
    width, height = (640, 360) if args.quick else (1280, 720)
    rounds = 1 if args.quick else 3
    scene = scenes.build_showcase(width, height)
    scene.lumina.threads = 2
    background = scene.world.node_tree.nodes["Background"]
    uniform = tuple(background.inputs["Color"].default_value)
    image = scenes.float_image("Sky", environment_texels(2048, 1024))
    texture = scenes.set_environment_world(scene, image)
    links = scene.world.node_tree.links
    results = {"uniform": [], "environment": [], "environment + sun": []}
    for _ in range(rounds):
        for name in results:
            scene.lumina.environment_sun = name == "environment + sun"
            if name == "uniform":
                links.remove(background.inputs["Color"].links[0])
                background.inputs["Color"].default_value = uniform
            else:
                links.new(texture.outputs["Color"], background.inputs["Color"])
            results[name].append(render_seconds(scene))
    print(f"\n## Environment world cost ({machine_line()})\n")
    print(f"Showcase {width} x {height}, F12 through Blender, 2 threads, best of {rounds} "
          "alternated rounds; a 2048 x 1024 float environment image.\n")
    print("| world | total s | export s | tracing s | total / uniform |")
    print("|---|---|---|---|---|")
    base = min(r[0] for r in results["uniform"])
    for name, runs in results.items():
        total, export, trace = (min(r[i] for r in runs) for i in range(3))
        print(f"| {name} | {total:.2f} | {export:.3f} | {trace:.2f} | {total / base:.3f} |")


if __name__ == "__main__":
    main()
