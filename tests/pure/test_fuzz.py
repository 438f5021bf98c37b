"""Seeded random scenes (issue 7): random meshes, spheres with random matrices (singular ones
must raise ValueError with a sentence, mirrored ones render), materials at the edges of
their ranges, lights and cameras, at 8 x 6 pixels. Every scene must finish with finite
pixel values >= 0. LUMINA_FUZZ_SCENES sets the count (default 200; `make fuzz` runs 5000).
A failing scene prints its seed: rerun with LUMINA_FUZZ_SEED=<seed> LUMINA_FUZZ_SCENES=1.
"""

import math
import os

import numpy as np
import pytest

from engine.tracer.bands import render_scene
from engine.tracer.scene import (
    LIGHT_AREA,
    LIGHT_POINT,
    LIGHT_SPOT,
    LIGHT_SUN,
    Lights,
    Materials,
    SceneData,
    Settings,
    Spheres,
)
from tests.support.scenes_pure import orthographic_camera, perspective_camera

COUNT = int(os.environ.get("LUMINA_FUZZ_SCENES", "200"))
FIRST_SEED = int(os.environ.get("LUMINA_FUZZ_SEED", "0"))


def edge(rng, low, high, extremes):
    """A value in [low, high], at one of the extremes half of the time."""
    return float(rng.choice(extremes)) if rng.random() < 0.5 else float(rng.uniform(low, high))


def random_material(rng):
    row = dict(diffuse=[edge(rng, 0, 1, [0.0, 1.0]) for _ in range(3)],
               specular=[edge(rng, 0, 1, [0.0, 1.0])] * 3,
               shininess=edge(rng, 1, 1e4, [1.0, 1e4]),
               ambient=edge(rng, 0, 2, [0.0, 2.0]),
               emission=[edge(rng, 0, 5, [0.0])] * 3)
    kind = rng.integers(3)
    if kind == 1:
        row["mirror"] = [edge(rng, 0, 1, [0.0, 1.0])] * 3
    elif kind == 2:
        row.update(diffuse=(0, 0, 0), transmission=True,
                   ior=edge(rng, 1e-3, 10.0, [1e-3, 1.0, 1.0001, 10.0]),
                   absorption_color=[edge(rng, 0, 1, [0.0, 1.0])] * 3,
                   absorption_distance=edge(rng, 1e-6, 10, [1e-6, 10.0]))
    return row


def random_matrix(rng):
    m = np.eye(4)
    m[:3, :3] = rng.normal(size=(3, 3)) * 10.0 ** rng.uniform(-3, 1)
    if rng.random() < 0.2:
        m[:3, :3] = np.diag(rng.choice([-1.0, 1.0], 3) * rng.uniform(0.1, 2.0, 3))  # mirrors
    m[:3, 3] = rng.normal(size=3) * 10.0 ** rng.uniform(-2, 3)
    return m


def random_mesh(rng, n_mat):
    kind = rng.integers(3)
    scale = 10.0 ** rng.uniform(-3, 5)
    centre = rng.normal(size=3) * 10.0 ** rng.uniform(-2, 5)
    if kind == 0:  # a triangle soup
        n = int(rng.integers(1, 40))
        v = centre + rng.normal(size=(3 * n, 3)) * scale
        f = np.arange(3 * n).reshape(n, 3)
    elif kind == 1:  # a closed box, maybe flattened to zero thickness
        v = centre + (np.array([[x, y, z] for z in (0, 1) for y in (0, 1) for x in (0, 1)],
                               np.float64) - 0.5) * scale * rng.choice([1.0, 0.0], 3, p=[.8, .2])
        f = np.array([[0, 2, 3], [0, 3, 1], [4, 5, 7], [4, 7, 6], [0, 1, 5], [0, 5, 4],
                      [2, 6, 7], [2, 7, 3], [0, 4, 6], [0, 6, 2], [1, 3, 7], [1, 7, 5]])
    else:  # a grid plane, with duplicates
        g = np.linspace(-1, 1, 4) * scale
        v = np.array([(x, y, 0.0) for y in g for x in g]) + centre
        f = np.array([[i + 4 * j, i + 1 + 4 * j, i + 5 + 4 * j] for j in range(3)
                      for i in range(3)])
        f = np.concatenate([f, f])
    return v, f, rng.integers(n_mat, size=len(f))


def random_scene(seed):
    rng = np.random.default_rng(seed)
    rows = [random_material(rng) for _ in range(int(rng.integers(1, 5)))]
    materials = Materials.from_list(rows)
    verts, faces, mats, offset = [], [], [], 0
    for _ in range(int(rng.integers(0, 4))):
        v, f, m = random_mesh(rng, len(rows))
        verts.append(v)
        faces.append(f + offset)
        mats.append(m)
        offset += len(v)
    spheres = []
    for _ in range(int(rng.integers(0, 4))):
        m = random_matrix(rng)
        if rng.random() < 0.1:
            m[:3, int(rng.integers(3))] = 0.0  # singular
            with pytest.raises(ValueError, match="singular"):
                Spheres.from_list([dict(matrix=m)])
            continue
        spheres.append(dict(matrix=m, material=int(rng.integers(len(rows)))))
    lights = [random_light(rng) for _ in range(int(rng.integers(0, 4)))]
    eye = rng.normal(size=3) * 10.0 ** rng.uniform(-1, 4)
    target = eye + rng.normal(size=3)
    up = (0.0, 1.0, 0.0) if abs(target[2] - eye[2]) > 0.99 * np.linalg.norm(target - eye) \
        else (0.0, 0.0, 1.0)
    if rng.random() < 0.3:
        camera = orthographic_camera(eye, target, 10.0 ** rng.uniform(-3, 3), up=up,
                                     size=(8, 6), clip=(1e-3, 1e6))
    else:
        camera = perspective_camera(eye, target, lens=10.0 ** rng.uniform(0.5, 4), up=up,
                                    size=(8, 6), clip=(1e-4, 1e6))
    settings = Settings(max_depth=int(rng.integers(0, 12)),
                        antialiasing=str(rng.choice(["NONE", "UNIFORM", "ADAPTIVE"])),
                        samples=int(rng.integers(1, 4)),
                        light_samples=int(rng.integers(1, 4)),
                        fresnel=str(rng.choice(["SCHLICK", "EXACT"])),
                        min_throughput=float(rng.choice([0.0, 1 / 512, 0.5])), threads=1,
                        film_transparent=bool(rng.random() < 0.3))
    return SceneData(
        vertices=np.concatenate(verts) if verts else np.zeros((0, 3)),
        faces=np.concatenate(faces) if faces else np.zeros((0, 3)),
        face_material=np.concatenate(mats) if mats else np.zeros(0),
        materials=materials, lights=Lights.from_list(lights), camera=camera,
        world_color=[edge(rng, 0, 2, [0.0, 2.0])] * 3, settings=settings,
        spheres=Spheres.from_list(spheres) if spheres else Spheres.empty())


def random_light(rng):
    """Hard point / spot / sun lights, and soft ones: radius (disk or sphere), sun cones and
    area rectangles / ellipses of any size and orientation, tiny ones included."""
    kind = int(rng.choice([LIGHT_POINT, LIGHT_SPOT, LIGHT_SUN, LIGHT_AREA]))
    light = dict(kind=kind, position=rng.normal(size=3) * 10.0 ** rng.uniform(-1, 4),
                 direction=rng.normal(size=3), intensity=[edge(rng, 0, 1e4, [0.0, 1e4])] * 3,
                 spot_cos_half=math.cos(rng.uniform(0.01, math.pi)),
                 spot_smooth=edge(rng, 0, 1, [0.0]), cast_shadow=bool(rng.random() < 0.9))
    if kind == LIGHT_AREA:
        light.update(extent_u=rng.normal(size=3) * 10.0 ** rng.uniform(-6, 3),
                     extent_v=rng.normal(size=3) * 10.0 ** rng.uniform(-6, 3),
                     ellipse=bool(rng.random() < 0.5))
    elif kind == LIGHT_SUN and rng.random() < 0.5:
        light.update(half_angle=edge(rng, 0, math.pi / 2, [1e-9, math.pi / 2]))
    elif rng.random() < 0.5:
        light.update(radius=edge(rng, 0, 10, [1e-9, 1e4]), sphere=bool(rng.random() < 0.5))
    return light


def test_random_scenes_finish_with_finite_non_negative_pixels():
    failures = []
    for seed in range(FIRST_SEED, FIRST_SEED + COUNT):
        try:
            scene = random_scene(seed)
            rgba = render_scene(scene).film.rgba()
            depth = render_scene(scene).film.depth if seed % 50 == 0 else None
            if not np.isfinite(rgba).all() or rgba.min() < 0.0:
                failures.append((seed, "non-finite or negative pixel"))
            if depth is not None and np.isnan(depth).any():
                failures.append((seed, "NaN depth"))
        except Exception as error:  # every failure is reported with its seed
            failures.append((seed, f"{type(error).__name__}: {error}"))
    print(f"\nFUZZ | {COUNT} scenes from seed {FIRST_SEED} | {len(failures)} failures")
    assert not failures, failures[:10]
