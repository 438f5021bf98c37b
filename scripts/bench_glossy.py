"""Glossy reflection and refraction (issue 18 item 2), the numbers of docs/materials.md:

1. speed against error: the Cycles parity scenes of tests/cycles/test_glossy.py (a rough
   metal ball, Roughness 0.4, and a frosted glass ball, 0.2, in a striped environment) at
   192 x 144, Lumina's trace time (two threads) and its mean relative difference to Cycles
   (1024 samples) for Glossy Samples k = 1 .. 16, beside Cycles' own noise floor (two seeds
   against each other); the table, and the plot docs/glossy.png;
2. the roughness threshold: on the metal ball, one perfect-mirror ray against the converged
   glossy lobe (k = 16) at small roughness, the error in 8-bit sRGB steps over the ball;
3. `--cost`: the showcase (no rough lobe) traced on two threads, best of 5, and a hash of
   its image: run it in this tree and in a checkout of the commit before the feature (the
   script copied there) to compare time and bits.

    .venv/bin/python -m scripts.bench_glossy [--quick] [--cost]
"""

import argparse
import hashlib
import json
import time
from pathlib import Path

import numpy as np

from scripts.machine import machine_line


def export(scene):
    import bpy

    from tests.support.cycles import ensure_lumina
    addon = ensure_lumina()
    return addon.engine.export.export_scene(bpy.context.evaluated_depsgraph_get())


def trace(data, threads=2):
    """Lumina's image (H, W, 4) rows top to bottom, as render_linear gives, and the
    seconds the tracer took (BVH excluded)."""
    from engine.tracer.bands import render_scene
    data.settings.threads = threads
    renderer = render_scene(data)
    h, w = renderer.film.height, renderer.film.width
    return renderer.film.rgba().reshape(h, w, 4)[::-1], renderer.render_seconds


def cost(rounds=5):
    """The showcase's trace time on two threads, best of `rounds`."""
    from tests.support import scenes
    from tests.support.cycles import ensure_lumina
    ensure_lumina()
    scene = scenes.build_showcase(640, 360)
    scene.lumina.antialiasing = "NONE"
    data = export(scene)
    image, best = trace(data)
    best = min([best] + [trace(data)[1] for _ in range(rounds - 1)])
    digest = hashlib.sha256(np.ascontiguousarray(image).tobytes()).hexdigest()[:16]
    print(f"COST | showcase 640 x 360, no rough lobe | best of {rounds} | {best:.3f} s | "
          f"image sha256 {digest}")


def cycles_reference(build, tmp, name, seed=0, reuse=False):
    """Cycles' render of the scene (seconds None when `reuse` found an earlier one)."""
    from tests.support.blender import read_image
    from tests.support.cycles import render_linear
    path = tmp / f"{name}_{seed}.exr"
    if reuse and path.exists():
        return read_image(path), None
    scene = build("CYCLES")
    scene.cycles.seed = seed
    start = time.perf_counter()
    image = render_linear(scene, path, "CYCLES")
    return image, time.perf_counter() - start


def speed_against_error(quick, tmp, reuse=False):
    from tests.cycles import test_glossy as parity
    from tests.support.cycles import comparison_mask, relative_difference
    size = (96, 72) if quick else (192, 144)
    ks = (1, 2, 4, 8) if quick else (1, 2, 3, 4, 6, 8, 12, 16)
    cases = {"metal 0.4": (lambda: parity.rough_metal(0.4), 1),
             "frosted glass 0.2": (lambda: parity.frosted_glass(0.2), parity.GLASS_BOUNCES)}
    results = {}
    for name, (material, bounces) in cases.items():
        def build(engine, material=material, bounces=bounces):
            return parity.glossy_ball_scene(engine, material, size=size, bounces=bounces)
        reference, cycles_seconds = cycles_reference(build, tmp, name.replace(" ", "_"),
                                                     reuse=reuse)
        second, _ = cycles_reference(build, tmp, name.replace(" ", "_"), seed=1, reuse=reuse)
        floor, _ = relative_difference(second, reference, comparison_mask(second, reference,
                                                                           contrast=1.0))
        build("LUMINA")
        data = export(None)
        rows = []
        for k in ks:
            data.settings.glossy_samples = k
            image, seconds = trace(data)
            error, bias = relative_difference(image, reference,
                                              comparison_mask(image, reference, contrast=1.0))
            rows.append({"k": k, "seconds": seconds, "error": error, "bias": bias})
            print(f"GLOSSY | {name} | k {k:2d} | {seconds:7.3f} s | error {error:.4f} | "
                  f"bias {bias:+.4f}", flush=True)
        smooth = data.materials.roughness.copy()
        data.materials.roughness[:] = 0.0
        _, mirror_seconds = trace(data)
        data.materials.roughness[:] = smooth
        results[name] = {"rows": rows, "cycles_floor": floor, "cycles_seconds": cycles_seconds,
                         "roughness_0_seconds": mirror_seconds}
        cycles_time = "reused" if cycles_seconds is None else f"{cycles_seconds:.1f} s"
        print(f"GLOSSY | {name} | Cycles 1024 spp {cycles_time}, seed-to-seed "
              f"{floor:.4f} | roughness 0 (one ray) {mirror_seconds:.3f} s", flush=True)
    return results


def srgb8(linear):
    from tests.support.cycles import srgb_encode
    return 255.0 * srgb_encode(linear[..., :3])


def threshold(quick):
    """One mirror ray against the converged lobe (k = 16) on the metal ball, at small
    roughness: mean and 99th percentile of |difference| in 8-bit sRGB steps."""
    from engine.tracer import integrate, shading
    from tests.cycles import test_glossy as parity
    size = (96, 72) if quick else (192, 144)
    rows = []
    for roughness in (0.01, 0.02, 0.03, 0.05, 0.075, 0.1, 0.15):
        parity.glossy_ball_scene("LUMINA", lambda r=roughness: parity.rough_metal(r), size=size)
        data = export(None)
        ball = None
        saved = integrate.GLOSSY_THRESHOLD, shading.GLOSSY_THRESHOLD
        try:  # every rough lobe glossy, however smooth
            integrate.GLOSSY_THRESHOLD = shading.GLOSSY_THRESHOLD = 0.0
            data.settings.glossy_samples = 16
            glossy, _ = trace(data)
        finally:
            integrate.GLOSSY_THRESHOLD, shading.GLOSSY_THRESHOLD = saved
        data.materials.roughness[:] = 0.0
        mirror, _ = trace(data)
        ball = glossy[..., 3] > 0.5
        steps = np.abs(srgb8(glossy) - srgb8(mirror))[ball]
        rows.append({"roughness": roughness, "mean_steps": float(steps.mean()),
                     "p99_steps": float(np.percentile(steps, 99))})
        print(f"THRESHOLD | roughness {roughness:.3f} | one ray vs k=16: mean "
              f"{steps.mean():.3f}, p99 {np.percentile(steps, 99):.2f} 8-bit steps", flush=True)
    return rows


def plot(results, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6.0, 3.6), dpi=90)
    for name, result in results.items():
        rows = result["rows"]
        line, = ax.plot([r["seconds"] for r in rows], [100 * r["error"] for r in rows],
                        "o-", label=f"{name} (Lumina, k = 1 .. {rows[-1]['k']})")
        for r in rows:
            ax.annotate(str(r["k"]), (r["seconds"], 100 * r["error"]), fontsize=7,
                        xytext=(3, 3), textcoords="offset points")
        ax.axhline(100 * result["cycles_floor"], color=line.get_color(), ls=":", lw=1,
                   label=f"{name}: Cycles seed to seed")
    ax.axhline(5.0, color="grey", ls="--", lw=1, label="target 5 %")
    ax.set_xscale("log")
    ax.set_xlabel("trace time, 2 threads (s)")
    ax.set_ylabel("mean relative difference to Cycles (%)")
    ax.set_title("Glossy Samples k: speed against error", fontsize=10)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="96 x 72, fewer k")
    parser.add_argument("--cost", action="store_true", help="only the no-glossy cost line")
    parser.add_argument("--reuse-cycles", action="store_true",
                        help="read Cycles' renders from an earlier run in out/bench_glossy")
    args = parser.parse_args()
    print(machine_line())
    if args.cost:
        cost()
        return
    tmp = Path("out/bench_glossy")
    tmp.mkdir(parents=True, exist_ok=True)
    results = speed_against_error(args.quick, tmp, args.reuse_cycles)
    thresholds = threshold(args.quick)
    (tmp / "results.json").write_text(json.dumps({"speed_error": results,
                                                  "threshold": thresholds}, indent=1))
    plot(results, tmp / "glossy.png" if args.quick else Path("docs/glossy.png"))


if __name__ == "__main__":
    main()
