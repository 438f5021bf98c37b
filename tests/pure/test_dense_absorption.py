"""Absorption for any density (issue 14, item 5): the tracer keeps the Beer coefficient
sigma itself, so a dense medium (the glTF importer writes Volume Absorption of Density 1000
for thin glass) follows Beer's law instead of a colour at unit distance that underflows."""

import math

import numpy as np
import pytest

from engine.tracer.bands import render_scene
from engine.tracer.scene import Camera, Lights, Materials, Settings, absorption_coefficient
from tests.support.scenes_pure import GLASS, MeshBuilder, box, ground, look_at

COLOUR = (0.5, 0.25, 0.9)  # the Volume Absorption node's Color


def dense_slab(density, thickness):
    """Looking straight down through a slab of `thickness` (IOR 1.5) at an emitter of
    radiance 1, the slab's sigma = density (1 - colour) per unit (Cycles'
    svm_node_closure_volume), as the export hands it on. The scene is small (a slab 2 cm
    wide): the robust origin offsets grow with the coordinates' magnitude (an ulp of them),
    and sigma multiplies what they take off a thin segment (5e-7 of 4e-5 at 8 units wide)."""
    sigma = tuple(density * (1.0 - c) for c in COLOUR)
    mats = Materials.from_list([
        dict(name="glass", ior=1.5, absorption=sigma,
             absorption_color=tuple(math.exp(-s) for s in sigma), **GLASS),
        dict(name="emitter", diffuse=(0.0, 0.0, 0.0), emission=(1.0, 1.0, 1.0))])
    mesh = MeshBuilder().add(box((0.0, 0.0, -thickness / 2), (0.02, 0.02, thickness)), 0)
    mesh.add(ground(0.015, z=-0.03), 1)
    camera = Camera(cam_to_world=look_at((0.0, 0.0, 0.05), (0.0, 0.0, 0.0),
                                         up=(0.0, 1.0, 0.0)),
                    width=8, height=6, plane_min=(-0.004, -0.003), plane_max=(0.004, 0.003),
                    orthographic=True, clip_start=0.001, clip_end=1.0)
    return mesh.scene(mats, Lights.empty(), camera, settings=Settings(max_depth=2)), sigma


@pytest.mark.parametrize("density, thickness", [(1e3, 0.004), (1e3, 0.01), (1e5, 4e-5)])
def test_dense_media_follow_beers_law(density, thickness):
    scene, sigma = dense_slab(density, thickness)
    r0 = ((1.5 - 1.0) / (1.5 + 1.0)) ** 2
    expected = (1 - r0) ** 2 * np.exp(-np.asarray(sigma) * thickness)
    seen = render_scene(scene).film.rgba()[:, :3]
    print(f"\nDENSE | density {density:g} through {thickness:g}: {seen[0]} against "
          f"Beer's {expected}")
    np.testing.assert_allclose(seen, np.broadcast_to(expected, seen.shape), rtol=1e-4)
    # What the colour at unit distance would have given: it clips at 1e-30, so sigma caps
    # at 69 per unit (red through 0.01 at Density 1000: 0.50 against Beer's 0.0062).
    capped = absorption_coefficient(np.exp(-np.asarray(sigma)), 1.0)
    assert capped[0] < 70.0 < sigma[0]


def test_a_colour_of_zero_or_an_infinite_density_absorbs_without_nan():
    infinite = Materials.from_list([dict(absorption=(math.inf, 0.0, math.nan), **GLASS)])
    assert np.isfinite(infinite.absorption).all()
    assert infinite.absorption[0, 0] > 1e29 and infinite.absorption[0, 2] == 0.0
    black = Materials.from_list([dict(absorption_color=(0.0, 1.0, 1.0),
                                      absorption_distance=1.0, **GLASS)])
    assert np.isfinite(black.absorption).all() and black.absorption[0, 0] > 60.0
