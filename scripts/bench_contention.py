"""What the machine itself allows two processes (issue 17, docs/benchmarks.md): a fixed
workload run in one process, then in two at once, each its own copy; the CPU seconds each
copy took and the throughput 2 / 1 (2 x one copy's wall over the two copies' wall).

Two workloads, neither Lumina's code: `numpy`, a shading-like loop over arrays of
chunk_rays (65 536) rows (normalise, dot products, where, gathers, the float64 / float32
mix of the tracer), and `embree`, bare EmbreeScene.run calls (the render's floor) on an
icosphere of about 20k or 1.3M triangles with random rays. Two workers burning more CPU than
one for the same items is the cores' shared caches, memory bandwidth and clock when these
copies burn more too.

    .venv/bin/python -m scripts.bench_contention [--repeats N] [--seconds S]
"""

import argparse
import json
import statistics
import subprocess
import sys
import time

CHILD = r"""
import json, sys, time
import numpy as np
kind, seconds, start_at = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
rng = np.random.default_rng(7)
n = 1 << 16

def icosphere(levels):
    t = (1 + 5 ** 0.5) / 2
    v = [(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t),
         (0, -1, -t), (0, 1, -t), (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)]
    f = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4),
         (11, 10, 2), (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8),
         (3, 8, 9), (4, 9, 5), (2, 4, 11), (6, 2, 10), (8, 6, 7), (9, 8, 1)]
    v, f = np.array(v, np.float64), np.array(f, np.int64)
    for _ in range(levels):  # each triangle into four (vertices repeated: fine for a BVH)
        a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
        ab, bc, ca = (a + b) / 2, (b + c) / 2, (c + a) / 2
        tris = np.stack([a, ab, ca, ab, b, bc, ca, bc, c, ab, bc, ca], 1).reshape(-1, 3, 3)
        v, f = tris.reshape(-1, 3), np.arange(len(tris) * 3).reshape(-1, 3)
    v = v / np.linalg.norm(v, axis=1, keepdims=True)
    v = v * (1 + 0.05 * np.sin(7 * v[:, :1]) * np.cos(5 * v[:, 1:2]))
    return v.astype(np.float32), f.astype(np.int32)

if kind.startswith("embree"):
    from embreex.mesh_construction import TriangleMesh
    from embreex.rtcore_scene import EmbreeScene
    v, f = icosphere(5 if kind == "embree-20k" else 8)
    scene = EmbreeScene(robust=True)
    mesh = TriangleMesh(scene, v, f)
    o = (rng.normal(size=(n, 3)) * 0.2).astype(np.float32) + np.float32([0, 0, 4])
    d = rng.normal(size=(n, 3)).astype(np.float32) * 0.3 + np.float32([0, 0, -1])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    def step():
        scene.run(o, d, dists=np.full(n, 1e30, np.float32), output=1)
else:
    p = rng.normal(size=(n, 3))
    nrm = rng.normal(size=(n, 3))
    table = rng.random((200_000, 3)).astype(np.float32)
    ids = rng.integers(0, len(table), n)
    def step():
        d = p - nrm * 0.5
        d = d / np.sqrt(np.einsum("ij,ij->i", d, d))[:, None]
        cos = np.einsum("ij,ij->i", d, nrm)
        lit = np.where(cos > 0, cos, 0.0)[:, None] * table[ids].astype(np.float64)
        order = np.argsort(ids, kind="stable")
        np.add.at(np.zeros((4096, 3)), ids[order] % 4096, lit[order])
        return lit.sum()
step()
while time.time() < start_at:
    time.sleep(0.001)
count, cpu, wall = 0, time.process_time(), time.perf_counter()
while time.perf_counter() - wall < seconds or count < 3:
    step()
    count += 1
wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
print(json.dumps({"steps": count, "cpu": cpu, "wall": wall}))
"""


def run_copies(kind, copies, seconds):
    """Per copy: (CPU seconds per step, wall seconds per step), all started together."""
    start_at = time.time() + 2.0 + 0.5 * copies  # after every copy's imports and build
    env = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    import os

    env = dict(os.environ, **env)
    children = [subprocess.Popen([sys.executable, "-c", CHILD, kind, str(seconds),
                                  str(start_at)], stdout=subprocess.PIPE, text=True, env=env)
                for _ in range(copies)]
    out = []
    for child in children:
        line = child.communicate()[0].strip().splitlines()[-1]
        run = json.loads(line)
        out.append((run["cpu"] / run["steps"], run["wall"] / run["steps"]))
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--kinds", default="numpy,embree-20k,embree-1M")
    args = parser.parse_args()
    with open("/proc/loadavg") as load:
        print(f"Load average before: {load.read().split()[:3]}")
    print("| workload | CPU per step 1 process ms | 2 processes ms | CPU 2 / 1 (median, "
          "runs) | throughput 2 / 1 (median) | cores the 2 had (median) |")
    print("|---|---|---|---|---|---|")
    for kind in args.kinds.split(","):
        cpu_ratio, speed, ones, twos, cores = [], [], [], [], []
        for _ in range(args.repeats):  # round robin: 1 process, then 2
            one = run_copies(kind, 1, args.seconds)[0]
            two = run_copies(kind, 2, args.seconds)
            cpu2 = statistics.mean(c for c, _ in two)
            ones.append(one[0])
            twos.append(cpu2)
            cpu_ratio.append(cpu2 / one[0])
            speed.append(2 * one[1] / max(w for _, w in two))
            cores.append(sum(c / w for c, w in two))  # under 2: others' load took a share
        runs = ", ".join(f"{r:.3f}" for r in cpu_ratio)
        print(f"| {kind} | {min(ones) * 1e3:.2f} | {min(twos) * 1e3:.2f} | "
              f"{statistics.median(cpu_ratio):.3f} ({runs}) | "
              f"{statistics.median(speed):.2f}x | {statistics.median(cores):.2f} |", flush=True)
    with open("/proc/loadavg") as load:
        print(f"Load average after: {load.read().split()[:3]}")


if __name__ == "__main__":
    main()
