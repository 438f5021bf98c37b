"""The many-spheres benchmark (issue 4): a 1280x720 frame of 10 000 analytic spheres on a
ground under one point light, and the same frame with 10 big spheres covering the same
screen area. Prints a markdown table: build and render time (best of 3), rays by kind
(the accelerator's statistics: camera, shadow, and the 'sphere proxy' queries of the broad
phase), proxy queries per ray, screen coverage, and the cost ratio 10 000 : 10.

Pure tracer, no Blender: the scenes are SceneData built here. `--check` also traces a
sample of camera rays by brute force (every ray against every sphere, float64) and counts
the pixels whose nearest sphere differs from the accelerator's.

`--crossover` prints only the table that sets SphereSet.ALL_PAIRS_MAX: few spheres tested
against every ray, or the proxy walk.

    .venv/bin/python -m scripts.bench_spheres [--quick] [--threads 1 0] [--check] [--crossover]
"""

import argparse
from pathlib import Path

import numpy as np

from engine.tracer.accel import Accelerator
from engine.tracer.bands import BandRenderer, thread_count
from engine.tracer.camera import generate_camera_rays, region_pixel_centres, view_plane
from engine.tracer.scene import LIGHT_POINT, Camera, Lights, Materials, SceneData, Settings, Spheres
from scripts.machine import machine_line
from tests.support.scenes_pure import look_at

ROOT = Path(__file__).resolve().parent.parent

REPEATS = 3
GRID = 100  # 100 x 100 small spheres
SMALL_RADIUS = 0.1
PITCH = 0.32  # centre spacing of the small spheres (gaps of 1.2 radii)
HALF = GRID * PITCH / 2  # the spheres cover the square [-HALF, HALF]^2, 32 x 32



def camera(width, height):
    plane_min, plane_max = view_plane(width, height, 36.0, 24.0, "AUTO", lens=32.0)
    return Camera(cam_to_world=look_at((0.0, -30.0, 24.0), (0.0, -1.5, 0.0)), width=width,
                  height=height, plane_min=plane_min, plane_max=plane_max, clip_start=0.1,
                  clip_end=1000.0)


def small_spheres():
    """10 000 spheres of radius 0.1 resting on the ground in a 100 x 100 grid."""
    c = (np.arange(GRID) + 0.5) * PITCH - HALF
    x, y = np.meshgrid(c, c)
    centres = np.stack([x.ravel(), y.ravel(), np.full(x.size, SMALL_RADIUS)], axis=1)
    return centres, np.full(len(centres), SMALL_RADIUS)


def big_spheres(radius):
    """10 spheres of the given radius resting on the ground, 5 x 2 over the same square."""
    xs = (np.arange(5) + 0.5) * (2 * HALF / 5) - HALF
    ys = (np.arange(2) + 0.5) * (2 * HALF / 2) - HALF
    x, y = np.meshgrid(xs, ys)
    centres = np.stack([x.ravel(), y.ravel(), np.full(x.size, radius)], axis=1)
    return centres, np.full(len(centres), radius)


def scene(centres, radii, width, height, threads=0):
    n = len(centres)
    rows = [dict(centre=c, radius=r, material=1 + (i % 3)) for i, (c, r) in
            enumerate(zip(centres, radii))]
    h = 3 * HALF
    vertices = np.array([(-h, -h, 0.0), (h, -h, 0.0), (h, h, 0.0), (-h, h, 0.0)])
    materials = Materials.from_list([
        dict(name="ground", diffuse=(0.6, 0.6, 0.58)),
        dict(name="red", diffuse=(0.8, 0.2, 0.15), specular=(0.3,) * 3, shininess=40.0),
        dict(name="green", diffuse=(0.2, 0.7, 0.3), specular=(0.3,) * 3, shininess=40.0),
        dict(name="blue", diffuse=(0.15, 0.3, 0.8), specular=(0.3,) * 3, shininess=40.0),
    ])
    lights = Lights.from_list([dict(kind=LIGHT_POINT, position=(12.0, -18.0, 30.0),
                                    intensity=(1500.0,) * 3)])
    return SceneData(vertices=vertices, faces=np.array([(0, 1, 2), (0, 2, 3)]),
                     face_material=np.zeros(2, np.int32), materials=materials, lights=lights,
                     camera=camera(width, height), world_color=np.array([0.05, 0.06, 0.08]),
                     spheres=Spheres.from_list(rows) if n else Spheres.empty(),
                     settings=Settings(threads=threads))


def sphere_coverage(data, accel=None):
    """Fraction of the frame's camera rays whose nearest hit is a sphere."""
    accel = accel or Accelerator(data)
    cam = data.camera
    px, py = region_pixel_centres(0, 0, cam.width, cam.height)
    origins, directions, t_max, _ = generate_camera_rays(cam, px, py)
    return float((accel.intersect(origins, directions, t_max).sphere >= 0).mean())


def matching_big_radius(target, width=320, height=180):
    """The radius of the 10 big spheres whose screen coverage equals `target` (bisection
    on a small frame; coverage grows with the radius)."""
    low, high = 0.5, HALF / 5
    for _ in range(12):
        mid = 0.5 * (low + high)
        if sphere_coverage(scene(*big_spheres(mid), width, height)) < target:
            low = mid
        else:
            high = mid
    return 0.5 * (low + high)


def best_render(data):
    """Best of REPEATS renders (build included in each): the fastest BandRenderer."""
    runs = []
    for _ in range(REPEATS):
        renderer = BandRenderer(data)
        renderer.run()
        runs.append(renderer)
    return min(runs, key=lambda r: r.render_seconds), min(r.build_seconds for r in runs)


def brute_force_errors(data, accel, samples=20000, seed=0):
    """Camera rays through `samples` random pixel centres, nearest sphere by brute force
    against every sphere (float64): how many the accelerator gets wrong (ground hits
    included: a sphere nearer than the ground must win, a ground hit must not hide one)."""
    cam = data.camera
    rng = np.random.default_rng(seed)
    pick = rng.choice(cam.width * cam.height, size=min(samples, cam.width * cam.height),
                      replace=False)
    px = (pick % cam.width) + 0.5
    py = (pick // cam.width) + 0.5
    origins, directions, t_max, _ = generate_camera_rays(cam, px, py)
    hits = accel.intersect(origins, directions, t_max)
    t_ground = np.where(directions[2] < 0, -origins[2] / np.minimum(directions[2], -1e-300),
                        np.inf)
    best = np.minimum(t_ground, t_max)
    best_sphere = np.full(len(px), -1)
    centres = data.spheres.object_to_world[:, :3, 3]
    radii = np.abs(np.linalg.det(data.spheres.object_to_world[:, :3, :3])) ** (1 / 3)
    for start in range(0, len(centres), 500):
        c, r = centres[start:start + 500], radii[start:start + 500]
        oc = origins.T[:, None, :] - c[None]  # (rays, spheres, 3)
        b = np.einsum("nsi,in->ns", oc, directions)
        closest = oc - b[..., None] * directions.T[:, None, :]
        disc = r[None] ** 2 - np.einsum("nsi,nsi->ns", closest, closest)
        with np.errstate(invalid="ignore"):
            t = -b - np.sqrt(disc)
        t = np.where((disc >= 0) & (t > 0), t, np.inf)
        k = t.argmin(axis=1)
        tk = t[np.arange(len(px)), k]
        closer = tk < best
        best = np.where(closer, tk, best)
        best_sphere = np.where(closer, start + k, best_sphere)
    return int((hits.sphere != best_sphere).sum()), len(px)



def spread_spheres(count, radius=0.8):
    """`count` spheres of one radius on the ground, in a near-square grid over the square."""
    columns = int(np.ceil(np.sqrt(count)))
    rows = int(np.ceil(count / columns))
    xs = (np.arange(columns) + 0.5) * (2 * HALF / columns) - HALF
    ys = (np.arange(rows) + 0.5) * (2 * HALF / rows) - HALF
    x, y = np.meshgrid(xs, ys)
    centres = np.stack([x.ravel(), y.ravel(), np.full(x.size, radius)], axis=1)[:count]
    return centres, np.full(count, radius)


def crossover(width, height, counts=(1, 2, 4, 6, 8, 12, 16, 24, 32)):
    """One-thread render seconds of `count` spheres with every ray tested against every
    sphere and with the proxy walk, alternated, best of REPEATS (docs/spheres.md's rule
    for SphereSet.ALL_PAIRS_MAX)."""
    from engine.tracer.spheres import SphereSet

    default = SphereSet.ALL_PAIRS_MAX, SphereSet.ALL_PAIRS_OVERLAPPING
    print(f"\nCrossover, {width}x{height}, one thread, spheres of radius 0.8 in a grid; "
          f"best of {REPEATS}, alternated\n")
    print("| spheres | all pairs s | proxy walk s | all pairs / walk |\n|---|---|---|---|")
    try:
        for count in counts:
            data = scene(*spread_spheres(count), width, height, threads=1)
            best = {}
            for _ in range(REPEATS):
                for name, limit in (("all pairs", 10 ** 6), ("walk", 0)):
                    SphereSet.ALL_PAIRS_MAX = SphereSet.ALL_PAIRS_OVERLAPPING = limit
                    renderer = BandRenderer(data)
                    renderer.run()
                    best[name] = min(best.get(name, np.inf), renderer.render_seconds)
            print(f"| {count} | {best['all pairs']:.3f} | {best['walk']:.3f} | "
                  f"{best['all pairs'] / best['walk']:.2f} |", flush=True)
    finally:
        SphereSet.ALL_PAIRS_MAX, SphereSet.ALL_PAIRS_OVERLAPPING = default


def main():
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="320x180, one run each")
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 0],
                        help="thread counts to run (0: all cores); default 1 and 0")
    parser.add_argument("--check", action="store_true",
                        help="count wrong camera hits against brute force (slow)")
    parser.add_argument("--crossover", action="store_true",
                        help="only the all-pairs / proxy-walk crossover table")
    args = parser.parse_args()
    global REPEATS
    width, height = (320, 180) if args.quick else (1280, 720)
    if args.quick:
        REPEATS = 1
    print(f"Machine: {machine_line()}")
    if args.crossover:
        crossover(width // 2, height // 2)
        return
    small = small_spheres()
    coverage_small = sphere_coverage(scene(*small, 320, 180))
    radius = matching_big_radius(coverage_small)
    big = big_spheres(radius)
    rows = []
    for threads in args.threads:
        timings = {}
        for name, spheres in (("10 spheres", big), ("10,000 spheres", small)):
            data = scene(*spheres, width, height, threads)
            renderer, build = best_render(data)
            rays = dict(renderer.accel.stats.rays)
            traced = rays.get("camera", 0) + rays.get("shadow", 0)
            row = {"scene": name, "spheres": len(spheres[0]),
                   "radius": spheres[1][0], "threads": thread_count(threads),
                   "build": build, "render": renderer.render_seconds, "rays": rays,
                   "per_ray": rays.get("sphere proxy", 0) / max(traced, 1),
                   "coverage": sphere_coverage(data, renderer.accel),
                   "mrays": traced / renderer.render_seconds / 1e6}
            if args.check:  # after the statistics were read: these rays count too
                row["wrong"] = brute_force_errors(data, renderer.accel)
            timings[name] = (renderer.render_seconds, build + renderer.render_seconds)
            rows.append(row)
        small_t, big_t = timings["10,000 spheres"], timings["10 spheres"]
        rows[-1]["ratio"] = (small_t[0] / big_t[0], small_t[1] / big_t[1])
    print(f"{width}x{height}, one point light, a 2-triangle ground; best of {REPEATS} "
          "renders; the 10 big spheres' radius is chosen so they cover the same share of "
          "the frame as the 10,000 small ones")
    header = ("| scene | radius | threads | build s | render s | camera rays | shadow rays "
              "| sphere proxy queries | proxy queries per ray | sphere coverage | Mrays/s "
              "| ratio 10,000 : 10, render | ratio, build + render |"
              + (" wrong camera hits (brute force) |" if args.check else ""))
    lines = [header, "|" + "---|" * (header.count("|") - 1)]
    for r in rows:
        ratio = (f"| {r['ratio'][0]:.2f} | {r['ratio'][1]:.2f} |" if "ratio" in r
                 else "| | |")
        line = (f"| {r['scene']} | {r['radius']:.3g} | {r['threads']} | {r['build']:.3f} "
                f"| {r['render']:.3f} | {r['rays'].get('camera', 0):,} "
                f"| {r['rays'].get('shadow', 0):,} | {r['rays'].get('sphere proxy', 0):,} "
                f"| {r['per_ray']:.2f} | {r['coverage']:.1%} | {r['mrays']:.2f} {ratio}")
        if args.check:
            wrong, sampled = r["wrong"]
            line += f" {wrong} of {sampled:,} |"
        lines.append(line)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
