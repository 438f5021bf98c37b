"""The instance walk's shortcuts (docs/instancing.md, "Leaving a lone box without a query"):
a box that overlaps no other is left without a proxy query, and the hits stay those of the
flattened twin. Every test here traces with the walk (LUMINA_INSTANCING=walk), not Embree's
own instancing."""

import dataclasses

import numpy as np
import pytest

from engine.tracer import instances as instances_module
from engine.tracer.accel import Accelerator
from engine.tracer.box_neighbours import intrusions
from engine.tracer.embree_native import INSTANCING_VARIABLE
from engine.tracer.instances import InstanceSet, flatten_instances
from engine.tracer.scene import Instances
from tests.pure.test_instancing import assert_same_hits, random_rays
from tests.support.scenes_pure import random_affine, random_instance_scene


@pytest.fixture(autouse=True)
def walk(monkeypatch):
    monkeypatch.setenv(INSTANCING_VARIABLE, "walk")


def grid_instance_scene(seed, side=9, spacing=0.8):
    """random_instance_scene's meshes on a side x side grid (81 > large_proxies' 64: the
    crowd's walk), rotated, scaled, every third mirrored, every other sheared: some boxes
    overlap their neighbours, some stand alone."""
    rng = np.random.default_rng(seed)
    scene = random_instance_scene(seed, count=1, nested=0)
    matrices = []
    for i in range(side * side):
        m = random_affine(rng, mirrored=i % 3 == 0, shear=0.4 if i % 2 else 0.0,
                          scale=(0.3, 0.75))
        m[:3, 3] = ((i % side - (side - 1) / 2) * spacing, (i // side - (side - 1) / 2)
                    * spacing, rng.uniform(0.4, 1.2))
        matrices.append(m)
    n = len(matrices)
    instances = Instances(np.array(matrices), np.arange(n) % len(scene.prototypes),
                          object_id=np.arange(n) + 1, material_map=np.arange(n) % 2,
                          slot_materials=scene.instances.slot_materials)
    return dataclasses.replace(scene, instances=instances,
                               object_names=["ground"] + [f"grid{i}" for i in range(n)])


def unit_box_intrusions(matrices):
    """box_neighbours.intrusions of unit boxes [0, 1]^3 placed by `matrices`."""
    n = len(matrices)
    m = np.array(matrices, np.float64)
    return intrusions(np.zeros((n, 3)), np.ones((n, 3)), m, np.linalg.inv(m))


def lone_boxes(matrices):
    """Whether each unit box placed by `matrices` overlaps no other (an empty intrusion)."""
    low, high = unit_box_intrusions(matrices)
    return (low > high).any(axis=1)


def turned(angle, x, y):
    """A turn about z by `angle` about the unit box's centre, moved to (x, y)."""
    c, s = np.cos(angle), np.sin(angle)
    m = np.eye(4)
    m[:2, :2] = ((c, -s), (s, c))
    m[:3, 3] = np.array([x, y, 0.0]) - m[:3, :3] @ (0.5, 0.5, 0.0)
    return m


def test_lone_boxes_tell_boxes_apart_whose_axis_aligned_bounds_overlap():
    """Two boxes turned 45 degrees side by side: their world axis-aligned boxes overlap
    (each 1.41 wide, 1.2 apart in x and y) but the boxes, facing each other along the
    diagonal 1.7 apart, do not; 0.85 apart (0.6 in x and y) they do."""
    apart = lone_boxes([turned(np.pi / 4, 0.0, 0.0), turned(np.pi / 4, 1.2, 1.2),
                        turned(0.0, 10.0, 0.0)])
    np.testing.assert_array_equal(apart, [True, True, True])
    close = lone_boxes([turned(np.pi / 4, 0.0, 0.0), turned(np.pi / 4, 0.6, 0.6),
                        turned(0.0, 10.0, 0.0)])
    np.testing.assert_array_equal(close, [False, False, True])
    # A box inside another overlaps it, and reaches into it just where it lies.
    inner = np.eye(4)
    inner[:3, :3] *= 0.2
    inner[:3, 3] = 0.4
    low, high = unit_box_intrusions([np.eye(4), inner])
    np.testing.assert_allclose([low[0], high[0]], [[0.4] * 3, [0.6] * 3])
    np.testing.assert_allclose([low[1], high[1]], [[0.0] * 3, [1.0] * 3])


def test_the_grid_scene_has_lone_and_overlapping_boxes():
    scene = grid_instance_scene(11)
    alone = InstanceSet(scene.prototypes, scene.instances).alone
    assert 0.3 < alone.mean() < 0.9


@pytest.mark.parametrize("seed, spacing", [(11, 0.8), (12, 0.6)])
def test_grids_of_lone_and_overlapping_instances_hit_what_their_flattened_twins_hit(
        seed, spacing):
    scene = grid_instance_scene(seed, spacing=spacing)
    assert_same_hits(scene, flatten_instances(scene), seed)


def proxy_queries(scene, rays, crowded=False):
    """Proxy rays traced for nearest hits of `rays`; crowded: as if every box overlapped
    others everywhere (its intrusion the whole box), so the walk takes no shortcut."""
    accel = Accelerator(scene)
    walk = accel.instances
    if crowded:
        walk.alone[:] = False
        walk.intrusion = tuple(np.take(rows, walk.prototype, axis=1) for rows in walk.pad_box)
    o, d = rays
    accel.intersect(o, d, np.full(o.shape[1], 1e30))
    return accel.stats.rays["instance proxy"]


def rays_from_above(seed, n=20000):
    """Random rays from above the grid, looking down: they enter the boxes from outside."""
    o, d = random_rays(np.random.default_rng(seed), n)
    o[2] = 4.0
    d[2] = -np.abs(d[2]) - 0.5
    return o, (d / np.linalg.norm(d, axis=0)).astype(np.float32)


@pytest.mark.parametrize("spacing", [0.8, 0.6])
def test_boxes_are_left_without_a_query_where_nothing_reaches_in(spacing):
    """Lone boxes (spacing 0.8: most) and the stretches of overlapping ones that miss
    their neighbours' intrusion (0.6: no box alone) save proxy queries."""
    scene = grid_instance_scene(11, spacing=spacing)
    rays = rays_from_above(3)
    assert proxy_queries(scene, rays) < 0.95 * proxy_queries(scene, rays, crowded=True)


def test_calling_overlapping_boxes_alone_is_caught(monkeypatch):
    """The shortcut taken in every box (overlapping ones too) must fail the comparison."""
    scene = grid_instance_scene(11, spacing=0.45)
    assert_same_hits(scene, flatten_instances(scene), 11)  # passes as built

    def nothing_reaches_in(low, *_):
        return np.full_like(low, np.inf), np.full_like(low, -np.inf)

    monkeypatch.setattr(instances_module, "intrusions", nothing_reaches_in)
    with pytest.raises(AssertionError):
        assert_same_hits(scene, flatten_instances(scene), 11)


def test_a_scatter_too_dense_to_sweep_takes_no_shortcut():
    """More boxes than SWEEP_MAX_RUN sharing an x interval: every intrusion is the whole
    box (no lone box), found without comparing pairs."""
    from engine.tracer.box_neighbours import SWEEP_MAX_RUN
    n = 2 * SWEEP_MAX_RUN
    matrices = [turned(0.0, 0.001 * i, 3.0 * i) for i in range(n)]  # a column along y
    low, high = unit_box_intrusions(matrices)
    np.testing.assert_array_equal(low, 0.0)
    np.testing.assert_array_equal(high, 1.0)
    # The same column spread along x is swept: every box alone.
    assert lone_boxes([turned(0.0, 3.0 * i, 0.0) for i in range(n)]).all()
