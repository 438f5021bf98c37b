"""Anti-aliasing: speed against error (issue 5; docs/antialiasing.md).

Three scenes built in real Blender and exported through the depsgraph: the showcase, a
fence of thin wires (thin geometry: where adaptive sampling is weakest) and a checkerboard
seen at a grazing angle. Each is rendered with UNIFORM n = 16 (256 jittered samples per
pixel) as the reference, then with NONE, UNIFORM n = 2, 4, 8 and ADAPTIVE n = 2, 4, 8 at
several edge thresholds, all at the same reduced resolution (the reference is expensive).

Error: both images through a view transform, the sRGB OETF on linear values clipped to
[0, 1] (what Blender's Standard view does to in-range values), in 8-bit units (0..255):
RMSE over every pixel and channel, and the largest single error. Time: wall time of
BandRenderer.run() with all cores, the best of several runs taken round robin
(repeats_of), and the least process CPU time (all threads) of the same runs. Prints
markdown tables; with --figures DIR also writes the plot (time on x,
RMSE on y, one curve per mode and scene) and side-by-side crops (NONE / ADAPTIVE /
reference) as antialiasing.png and antialiasing_crops.png (matplotlib, a benchmark-only
dependency in requirements-dev.txt).
"""

import argparse
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

import bpy
import numpy as np

from scripts.machine import machine_line
from tests.support import scenes
from tests.support.blender import register_addon

ROOT = Path(__file__).resolve().parent.parent

REPEATS = 2
THRESHOLDS = (0.02, 0.05, 0.15)
SWEEP = (0.01, 0.02, 0.03, 0.05, 0.08, 0.1, 0.15, 0.3)  # ADAPTIVE n = 4, showcase only
DEFAULT = 0.05  # scene.lumina.adaptive_threshold's default
REFERENCE_N = 16


# --- scenes ---------------------------------------------------------------------------------

def beam(p0, p1, thickness, up=(0.0, 0.0, 1.0)):
    """A square-section bar from p0 to p1 (8 vertices, 6 quads), offset by the given index."""
    p0, p1 = np.asarray(p0, np.float64), np.asarray(p1, np.float64)
    axis = p1 - p0
    axis /= np.linalg.norm(axis)
    helper = np.asarray(up, np.float64)
    if abs(axis @ helper) > 0.9:
        helper = np.array([1.0, 0.0, 0.0])
    u = np.cross(axis, helper)
    u *= 0.5 * thickness / np.linalg.norm(u)
    v = np.cross(axis, u)
    v *= 0.5 * thickness / np.linalg.norm(v)
    ring = [u + v, -u + v, -u - v, u - v]
    vertices = [tuple(p0 + r) for r in ring] + [tuple(p1 + r) for r in ring]
    faces = [(0, 1, 2, 3), (7, 6, 5, 4), (0, 4, 5, 1), (1, 5, 6, 2), (2, 6, 7, 3), (3, 7, 4, 0)]
    return vertices, faces


def merged(parts):
    vertices, faces = [], []
    for v, f in parts:
        base = len(vertices)
        vertices += v
        faces += [tuple(i + base for i in face) for face in f]
    return vertices, faces


def build_fence(width=480, height=270):
    """Thin geometry against a bright sky: a wire fence (posts 0.08 wide, four sagging
    wires 0.004 to 0.012 thick, about 0.3 to 1 pixel at 480 px across), a chain-link panel
    of 0.005 diagonal wires 0.1 apart, and two power lines 0.02 thick about 30 units away
    (0.3 pixel); a low sun throws the wires' thin shadows on the ground."""
    scene = scenes.reset_scene()
    scene.render.engine = "LUMINA"
    scene.render.resolution_x, scene.render.resolution_y = width, height
    scene.render.resolution_percentage = 100
    scenes.set_world_color(scene, (0.55, 0.65, 0.8))
    scenes.mesh_object("Ground", [(-40, -10, 0), (40, -10, 0), (40, 80, 0), (-40, 80, 0)],
                       [(0, 1, 2, 3)], scenes.diffuse_material("Grass", (0.3, 0.42, 0.18)))
    metal = scenes.diffuse_material("Wire", (0.12, 0.12, 0.12), 0.4)
    wood = scenes.diffuse_material("Post", (0.35, 0.22, 0.12), 0.8)
    posts = [beam((x, 0.0, 0.0), (x, 0.0, 1.7), 0.08) for x in np.arange(-6.0, 6.01, 1.5)]
    scenes.mesh_object("Posts", *merged(posts), wood)
    wires = []
    for height_m, thickness in ((0.45, 0.012), (0.85, 0.008), (1.25, 0.006), (1.6, 0.004)):
        xs = np.linspace(-6.0, 6.0, 25)
        sag = 0.05 * (1.0 - ((xs % 1.5) / 0.75 - 1.0) ** 2) + 0.012 * xs  # sag + a tilt
        points = [(x, 0.02, height_m - s) for x, s in zip(xs, sag)]
        wires += [beam(a, b, thickness) for a, b in zip(points[:-1], points[1:])]
    scenes.mesh_object("Wires", *merged(wires), metal)
    # Chain link between x = -6 and -1.5, 0.1 to 1.5 up, 0.3 in front of the fence line.
    links = []
    x0, x1, z0, z1 = -6.0, -1.5, 0.1, 1.5
    for c in np.arange(x0 - (z1 - z0), x1, 0.1):
        for sign in (1.0, -1.0):
            # Lines x - sign (z - z0) = c clipped to the panel.
            t0, t1 = z0, z1
            if sign > 0:
                t0, t1 = max(z0, z0 + (x0 - c)), min(z1, z0 + (x1 - c))
            else:
                t0, t1 = max(z0, z0 + (c - x1)), min(z1, z0 + (c - x0))
            if t1 - t0 < 0.02:
                continue
            xa, xb = c + sign * (t0 - z0), c + sign * (t1 - z0)
            links.append(beam((xa, -0.3, t0), (xb, -0.3, t1), 0.005))
    scenes.mesh_object("ChainLink", *merged(links), metal)
    lines, poles = [], []
    for x in (-30.0, 0.0, 30.0):
        poles.append(beam((x, 30.0, 0.0), (x, 30.0, 6.0), 0.25))
    for z in (5.2, 5.8):
        xs = np.linspace(-30.0, 30.0, 41)
        sag = 0.5 * (1.0 - ((xs % 30.0) / 15.0 - 1.0) ** 2)
        points = [(x, 30.0, z - s) for x, s in zip(xs, sag)]
        lines += [beam(a, b, 0.02) for a, b in zip(points[:-1], points[1:])]
    scenes.mesh_object("Poles", *merged(poles), wood)
    scenes.mesh_object("PowerLines", *merged(lines), metal)
    scenes.add_light("SUN", "Sun", (0, 0, 10), 3.0, (1.0, 0.95, 0.85),
                     rotation=(math.radians(62), 0.0, math.radians(200)))
    scenes.add_camera((0.6, -5.5, 1.1), (0.0, 6.0, 1.6), lens=35.0)
    return scene


def build_checker(width=480, height=270, squares=(80, 200)):
    """A checkerboard of 1-unit squares (80 x 200, black 0.03 and white 0.85, one mesh with
    two materials) turned by 30 degrees, seen from 1.2 units up looking towards the horizon:
    near squares are large, far ones much smaller than a pixel; a sun and a dim sky."""
    scene = scenes.reset_scene()
    scene.render.engine = "LUMINA"
    scene.render.resolution_x, scene.render.resolution_y = width, height
    scene.render.resolution_percentage = 100
    scenes.set_world_color(scene, (0.35, 0.45, 0.6))
    nx, ny = squares
    xs = np.arange(nx + 1, dtype=np.float64) - nx / 2.0
    ys = np.arange(ny + 1, dtype=np.float64) - 5.0
    gx, gy = np.meshgrid(xs, ys)
    vertices = np.column_stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)])
    i, j = np.meshgrid(np.arange(nx), np.arange(ny))
    a = (j * (nx + 1) + i).ravel()
    faces = np.column_stack([a, a + 1, a + nx + 2, a + nx + 1])
    obj = scenes.mesh_object("Checker", [tuple(v) for v in vertices],
                             [tuple(f) for f in faces],
                             scenes.diffuse_material("Black", (0.03, 0.03, 0.03), 0.9))
    obj.data.materials.append(scenes.diffuse_material("White", (0.85, 0.85, 0.85), 0.9))
    obj.data.polygons.foreach_set("material_index", ((i + j) % 2).ravel().astype(np.int32))
    obj.data.update()
    obj.rotation_euler = (0.0, 0.0, math.radians(30))
    scenes.add_light("SUN", "Sun", (0, 0, 10), 2.5, (1.0, 0.97, 0.92),
                     rotation=(math.radians(35), 0.0, math.radians(20)))
    scenes.add_camera((0.0, -4.0, 1.2), (0.0, 30.0, 0.0), lens=35.0)
    return scene


SCENES = {"showcase": scenes.build_showcase, "fence": build_fence, "checker": build_checker}


# --- rendering and errors -------------------------------------------------------------------

def yes_no(ok):
    return "yes" if ok else "no"


def srgb_levels(linear):
    """The view transform of the error measure: sRGB OETF of clipped linear values, in
    8-bit units (float, 0..255)."""
    x = np.clip(np.asarray(linear, np.float64), 0.0, 1.0)
    return 255.0 * np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)


def render(data, mode, n=1, threshold=DEFAULT):
    """Render `data` with the given anti-aliasing once: the image, the counts, the time."""
    bands = sys.modules["lumina"].engine.tracer.bands
    settings = replace(data.settings, antialiasing=mode, samples=n,
                       adaptive_threshold=threshold)
    renderer = bands.BandRenderer(replace(data, settings=settings))
    cpu = time.process_time()
    renderer.run()
    cpu = time.process_time() - cpu
    film = renderer.film
    rays = renderer.accel.stats.rays
    return {"mode": mode, "n": n, "threshold": threshold if mode == "ADAPTIVE" else None,
            "seconds": renderer.render_seconds, "cpu": cpu, "camera": rays.get("camera", 0),
            "rays": sum(rays.values()), "pixels": film.pixel_count,
            "refined": (renderer.refined_pixels / film.pixel_count if mode == "ADAPTIVE"
                        else float(mode == "UNIFORM")),
            "rgb": film.rgba()[:, :3].reshape(film.height, film.width, 3),
            "count": film.count.reshape(film.height, film.width)}


def add_errors(row, reference_levels):
    difference = srgb_levels(row["rgb"]) - reference_levels
    row["rmse"] = float(np.sqrt(np.mean(difference ** 2)))
    row["max"] = float(np.abs(difference).max())
    return row


def label(row):
    if row["mode"] == "NONE":
        return "NONE"
    if row["mode"] == "UNIFORM":
        return f"UNIFORM n={row['n']}"
    return f"ADAPTIVE n={row['n']} t={row['threshold']:g}"


def repeats_of(mode, n, threshold):
    """Timed runs of a mode: 1 for n >= 8 (tens of seconds each), 5 for the pair the
    target compares (UNIFORM n = 4, ADAPTIVE n = 4 at the default threshold), else 2."""
    if n >= 8:
        return 1
    if n == 4 and (mode == "UNIFORM" or (mode == "ADAPTIVE" and threshold == DEFAULT)):
        return 5
    return REPEATS


def first_pass_criteria(data, threshold):
    """Which criterion flags the refined pixels: the first pass of ADAPTIVE (centre rays),
    then engine.tracer.sampling.edge_pixels with the other criteria switched off. Fractions of the
    frame: all criteria, geometry only (object, material, depth, normal), colour contrast
    only, and contrast alone (flagged by contrast, by no geometric criterion)."""
    engine = sys.modules["lumina"].engine
    settings = replace(data.settings, antialiasing="ADAPTIVE", samples=2,
                       adaptive_threshold=threshold)
    renderer = engine.tracer.bands.BandRenderer(replace(data, settings=settings))
    for band in renderer.bands:
        renderer.render_band(band)
    film = renderer.film
    args = (film.width, film.height, film.mean_rgb())
    edges = engine.tracer.sampling.edge_pixels(*args, film.object_id, film.depth, film.normal,
                                        threshold, material=film.material)
    geometry = engine.tracer.sampling.edge_pixels(*args, film.object_id, film.depth, film.normal,
                                           2.0, material=film.material)
    flat = np.zeros_like(film.normal)
    flat[2] = 1.0
    contrast = engine.tracer.sampling.edge_pixels(*args, np.zeros_like(film.object_id),
                                           np.ones_like(film.depth), flat, threshold)
    return {"all": edges.mean(), "geometry": geometry.mean(), "contrast": contrast.mean(),
            "contrast alone": (contrast & ~geometry).mean()}


def bench_scene(name, width, height, thresholds, sizes, sweep=()):
    """Export the scene once; render the reference, then every mode. Timing: rounds over
    all modes (round robin, so a busy moment of a shared machine falls on several modes,
    not on every run of one), the best time of each (repeats_of)."""
    SCENES[name](width, height)
    export = sys.modules["lumina"].engine.export
    data = export.export_scene(bpy.context.evaluated_depsgraph_get())
    data.settings.threads = 0
    start = time.perf_counter()
    reference = render(data, "UNIFORM", REFERENCE_N)
    reference_levels = srgb_levels(reference["rgb"])
    configs = [("NONE", 1, DEFAULT)] + [("UNIFORM", n, DEFAULT) for n in sizes]
    configs += [("ADAPTIVE", n, t) for t in thresholds for n in sizes]
    configs += [("ADAPTIVE", 4, t) for t in sweep if t not in thresholds]
    rows = [None] * len(configs)
    for round_ in range(max(repeats_of(*c) for c in configs)):
        for k, config in enumerate(configs):
            if round_ >= repeats_of(*config):
                continue
            row = render(data, *config)
            if rows[k] is None:
                row["scene"] = name
                row["sweep_only"] = config[2] not in thresholds and config[0] == "ADAPTIVE"
                rows[k] = add_errors(row, reference_levels)
                del row["count"]
            else:
                rows[k]["seconds"] = min(rows[k]["seconds"], row["seconds"])
                rows[k]["cpu"] = min(rows[k]["cpu"], row["cpu"])
    info = {"scene": name, "size": f"{width}x{height}", "triangles": len(data.faces),
            "reference": reference, "reference_levels": reference_levels,
            "criteria": first_pass_criteria(data, DEFAULT),
            "seconds": time.perf_counter() - start}
    return info, rows


# --- tables ---------------------------------------------------------------------------------

def print_table(info, rows):
    ref = info["reference"]
    print(f"\n### {info['scene']} ({info['size']}, {info['triangles']:,} triangles)\n")
    print(f"Reference: UNIFORM n={REFERENCE_N} ({REFERENCE_N ** 2} spp), "
          f"{ref['seconds']:.1f} s, {ref['rays']:,} rays.\n")
    print("| mode | time s | CPU s | camera samples | samples / px | rays | RMSE (8-bit) | "
          "max error (8-bit) | pixels refined |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        if r["sweep_only"]:
            continue
        print(f"| {label(r)} | {r['seconds']:.2f} | {r['cpu']:.2f} | {r['camera']:,} "
              f"| {r['camera'] / r['pixels']:.2f} | {r['rays']:,} | {r['rmse']:.2f} "
              f"| {r['max']:.0f} | {100.0 * r['refined']:.1f} % |")


def find(rows, mode, n, threshold=None):
    for r in rows:
        if r["mode"] == mode and r["n"] == n and (threshold is None or
                                                 r["threshold"] == threshold):
            return r
    return None


def print_target(all_rows, scene_names, threshold=DEFAULT):
    """ADAPTIVE n = 4 against UNIFORM n = 4: RMSE within 10 % in at most 35 % of the time
    (wall time; CPU time beside it, which a shared machine disturbs less)."""
    print("\n### Target: ADAPTIVE n=4 against UNIFORM n=4\n")
    print("| scene | threshold | RMSE adaptive / uniform | wall time adaptive / uniform | "
          "CPU time adaptive / uniform | RMSE within 10 % | time at most 35 % (wall, CPU) |")
    print("|---|---|---|---|---|---|---|")
    for name in scene_names:
        rows = [r for r in all_rows if r["scene"] == name]
        uniform = find(rows, "UNIFORM", 4)
        for r in sorted((r for r in rows if r["mode"] == "ADAPTIVE" and r["n"] == 4
                         and not r["sweep_only"]), key=lambda r: r["threshold"]):
            rmse = r["rmse"] / uniform["rmse"]
            wall = r["seconds"] / uniform["seconds"]
            cpu = r["cpu"] / uniform["cpu"]
            mark = " (default)" if r["threshold"] == threshold else ""
            print(f"| {name} | {r['threshold']:g}{mark} | {rmse:.3f} | {wall:.3f} | {cpu:.3f} "
                  f"| {yes_no(rmse <= 1.1)} | {yes_no(wall <= 0.35)}, {yes_no(cpu <= 0.35)} |")


def print_sweep(all_rows, name):
    rows = sorted((r for r in all_rows if r["scene"] == name and r["mode"] == "ADAPTIVE"
                   and r["n"] == 4), key=lambda r: r["threshold"])
    uniform = find([r for r in all_rows if r["scene"] == name], "UNIFORM", 4)
    print(f"\n### Edge threshold, ADAPTIVE n=4, {name}\n")
    print("| threshold | pixels refined | camera samples / px | time s | time / UNIFORM n=4 "
          "| CPU time / UNIFORM n=4 | RMSE (8-bit) | RMSE / UNIFORM n=4 | max error |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['threshold']:g} | {100 * r['refined']:.1f} % "
              f"| {r['camera'] / r['pixels']:.2f} | {r['seconds']:.2f} "
              f"| {r['seconds'] / uniform['seconds']:.3f} | {r['cpu'] / uniform['cpu']:.3f} "
              f"| {r['rmse']:.2f} "
              f"| {r['rmse'] / uniform['rmse']:.3f} | {r['max']:.0f} |")


def print_criteria(infos):
    print(f"\n### What the first pass flags (threshold {DEFAULT:g}), fraction of the frame\n")
    print("| scene | refined | by geometry (object, material, depth, normal) | by colour "
          "contrast | by contrast alone |")
    print("|---|---|---|---|---|")
    for info in infos:
        c = info["criteria"]
        print(f"| {info['scene']} | {100 * c['all']:.1f} % | {100 * c['geometry']:.1f} % "
              f"| {100 * c['contrast']:.1f} % | {100 * c['contrast alone']:.1f} % |")


# --- figures --------------------------------------------------------------------------------

COLOURS = {"NONE": "black", "UNIFORM": "tab:blue"}
ADAPTIVE_COLOURS = ("tab:green", "tab:orange", "tab:red", "tab:purple")


def plot(all_rows, infos, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib import ticker

    names = [i["scene"] for i in infos]
    fig, axes = plt.subplots(1, len(names), figsize=(4.2 * len(names), 3.6), dpi=80)
    axes = np.atleast_1d(axes)
    thresholds = sorted({r["threshold"] for r in all_rows
                         if r["mode"] == "ADAPTIVE" and not r["sweep_only"]})
    for ax, info in zip(axes, infos):
        rows = [r for r in all_rows if r["scene"] == info["scene"]]
        none = find(rows, "NONE", 1)
        ax.plot([none["seconds"]], [none["rmse"]], "s", color="black", label="NONE")
        curves = [("UNIFORM", None, "tab:blue", "o-")]
        curves += [("ADAPTIVE", t, c, "^--") for t, c in zip(thresholds, ADAPTIVE_COLOURS)]
        for mode, threshold, colour, style in curves:
            points = [r for r in rows if r["mode"] == mode and r["threshold"] == threshold
                      and not r["sweep_only"]]
            points.sort(key=lambda r: r["n"])
            name = "UNIFORM" if mode == "UNIFORM" else f"ADAPTIVE t={threshold:g}"
            ax.plot([r["seconds"] for r in points], [r["rmse"] for r in points], style,
                    color=colour, label=name, markersize=5)
            for r in points:
                ax.annotate(f"{r['n']}", (r["seconds"], r["rmse"]), fontsize=7,
                            xytext=(3, 3), textcoords="offset points", color=colour)
        ax.set_xscale("log")
        ax.set_yscale("log")
        for axis in (ax.xaxis, ax.yaxis):
            axis.set_major_formatter(ticker.FormatStrFormatter("%g"))
            axis.set_minor_locator(ticker.LogLocator(subs=(2.0, 5.0)))
            axis.set_minor_formatter(ticker.FormatStrFormatter("%g"))
        ax.tick_params(which="minor", labelsize=6)
        ax.set_title(f"{info['scene']} {info['size']}", fontsize=10)
        ax.set_xlabel("wall time, s (2 threads)", fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
        ax.tick_params(labelsize=8)
    axes[0].set_ylabel("RMSE vs UNIFORM n=16, 8-bit sRGB", fontsize=9)
    axes[-1].legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def crop_panel(images, box, scale):
    y0, y1, x0, x1 = box
    tiles = []
    for img in images:
        levels = np.rint(srgb_levels(img[::-1][y0:y1, x0:x1])).astype(np.uint8)
        tiles.append(np.repeat(np.repeat(levels, scale, axis=0), scale, axis=1))
    gap = np.full((tiles[0].shape[0], 6, 3), 255, np.uint8)
    row = [tiles[0]]
    for t in tiles[1:]:
        row += [gap, t]
    return np.concatenate(row, axis=1)


CROPS = {  # (rows top to bottom, columns) of the 480 x 270 frames
    "showcase": (118, 178, 150, 240),
    "fence": (70, 130, 10, 100),
    "checker": (100, 160, 150, 240),
}


def crops(infos, all_rows, path, threshold=DEFAULT, n=4, scale=3):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels, titles = [], []
    for info in infos:
        box = CROPS.get(info["scene"])
        if box is None:
            continue
        h, w = info["reference"]["rgb"].shape[:2]
        y0, y1, x0, x1 = box
        box = (min(y0, h - 1), min(y1, h), min(x0, w - 1), min(x1, w))
        rows = [r for r in all_rows if r["scene"] == info["scene"]]
        images = [find(rows, "NONE", 1)["rgb"], find(rows, "ADAPTIVE", n, threshold)["rgb"],
                  info["reference"]["rgb"]]
        panels.append(crop_panel(images, box, scale))
        titles.append(info["scene"])
    width = max(p.shape[1] for p in panels)
    header = 18
    height = sum(p.shape[0] + header for p in panels)
    fig = plt.figure(figsize=(width / 100.0, height / 100.0), dpi=100)
    y = height
    for panel, title in zip(panels, titles):
        y -= header
        third = (panel.shape[1] - 12) // 3
        for k, text in enumerate(("NONE", f"ADAPTIVE n={n} t={threshold:g}",
                                  f"reference UNIFORM n={REFERENCE_N}")):
            fig.text((k * (third + 6) + 4) / width, (y + 4) / height, f"{title}: {text}",
                     fontsize=9)
        y -= panel.shape[0]
        fig.figimage(panel, xo=0, yo=y)
    fig.savefig(path, dpi=100)
    plt.close(fig)


# --- main -----------------------------------------------------------------------------------


def main():
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true",
                        help="160x90 frames and n = 2, 4 only: a smoke run of about 20 s")
    parser.add_argument("--scenes", nargs="+", choices=list(SCENES), default=list(SCENES))
    parser.add_argument("--width", type=int, default=480)
    parser.add_argument("--height", type=int, default=270)
    parser.add_argument("--thresholds", type=float, nargs="+", default=list(THRESHOLDS))
    parser.add_argument("--figures", metavar="DIR",
                        help="write antialiasing.png and antialiasing_crops.png into DIR "
                             "(docs/ for the documentation)")
    args = parser.parse_args()
    register_addon()
    width, height = (160, 90) if args.quick else (args.width, args.height)
    sizes = (2, 4) if args.quick else (2, 4, 8)
    start = time.perf_counter()
    print("## Anti-aliasing: speed against error\n")
    print(f"Machine: {machine_line()}.")
    print(f"Error: sRGB OETF of clipped linear RGB, 8-bit units, against UNIFORM "
          f"n={REFERENCE_N} at the same resolution; time: BandRenderer.run(), all cores, best "
          f"of {REPEATS} rounds (5 for UNIFORM n=4 and ADAPTIVE n=4 t={DEFAULT:g}, 1 for n >= 8); "
          "CPU s: the least process CPU time (all threads) of the same runs.")
    infos, all_rows = [], []
    for name in args.scenes:
        sweep = SWEEP if name == "showcase" and not args.quick else ()
        info, rows = bench_scene(name, width, height, args.thresholds, sizes, sweep)
        print_table(info, rows)
        print(f"\n({info['seconds']:.0f} s for this scene)")
        infos.append(info)
        all_rows += rows
    print_target(all_rows, args.scenes)
    if "showcase" in args.scenes and not args.quick:
        print_sweep(all_rows, "showcase")
    print_criteria(infos)
    if args.figures:
        directory = Path(args.figures)
        directory.mkdir(parents=True, exist_ok=True)
        plot(all_rows, infos, directory / "antialiasing.png")
        crops(infos, all_rows, directory / "antialiasing_crops.png",
              scale=2 if args.quick else 3)
        print(f"\nFigures: {directory / 'antialiasing.png'}, "
              f"{directory / 'antialiasing_crops.png'}")
    print(f"\nTotal {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
