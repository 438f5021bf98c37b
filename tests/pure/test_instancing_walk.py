"""The instance walk's shortcuts (docs/instancing.md, "Leaving a lone box without a query"):
a box that overlaps no other is left without a proxy query, and the hits stay those of the
flattened twin."""

import dataclasses

import numpy as np
import pytest

from engine.tracer import instances as instances_module
from engine.tracer.accel import Accelerator
from engine.tracer.box_neighbours import lone_boxes
from engine.tracer.instances import InstanceSet, flatten_instances
from engine.tracer.scene import Instances
from tests.pure.test_instancing import assert_same_hits, random_rays
from tests.support.scenes_pure import random_affine, random_instance_scene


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


def unit_box_instances(matrices):
    """Padded unit boxes [0, 1]^3 placed by `matrices`, as lone_boxes takes them."""
    n = len(matrices)
    m = np.array(matrices, np.float64)
    return (np.zeros((n, 3)), np.ones((n, 3)), m, np.linalg.inv(m))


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
    apart = lone_boxes(*unit_box_instances([turned(np.pi / 4, 0.0, 0.0),
                                            turned(np.pi / 4, 1.2, 1.2),
                                            turned(0.0, 10.0, 0.0)]))
    np.testing.assert_array_equal(apart, [True, True, True])
    close = lone_boxes(*unit_box_instances([turned(np.pi / 4, 0.0, 0.0),
                                            turned(np.pi / 4, 0.6, 0.6),
                                            turned(0.0, 10.0, 0.0)]))
    np.testing.assert_array_equal(close, [False, False, True])
    # A box inside another overlaps it.
    inner = np.eye(4)
    inner[:3, :3] *= 0.2
    inner[:3, 3] = 0.4
    np.testing.assert_array_equal(lone_boxes(*unit_box_instances([np.eye(4), inner])),
                                  [False, False])


def test_the_grid_scene_has_lone_and_overlapping_boxes():
    scene = grid_instance_scene(11)
    alone = InstanceSet(scene.prototypes, scene.instances).alone
    assert 0.3 < alone.mean() < 0.9


@pytest.mark.parametrize("seed", [11, 12])
def test_grids_of_lone_and_overlapping_instances_hit_what_their_flattened_twins_hit(seed):
    scene = grid_instance_scene(seed)
    assert_same_hits(scene, flatten_instances(scene), seed)


def proxy_queries(scene, rays, alone=None):
    """Proxy rays traced for nearest hits of `rays`, with the set's lone boxes replaced by
    `alone` when given."""
    accel = Accelerator(scene)
    if alone is not None:
        accel.instances.alone = alone
    o, d = rays
    accel.intersect(o, d, np.full(o.shape[1], 1e30))
    return accel.stats.rays["instance proxy"]


def test_lone_boxes_are_left_without_a_query():
    scene = grid_instance_scene(11)
    rng = np.random.default_rng(3)
    o, d = random_rays(rng, 20000)
    o[2] = 4.0  # from above, looking down: rays enter the boxes from outside
    d[2] = -np.abs(d[2]) - 0.5
    rays = o, (d / np.linalg.norm(d, axis=0)).astype(np.float32)
    with_shortcut = proxy_queries(scene, rays)
    without = proxy_queries(scene, rays, alone=np.zeros(len(scene.instances), bool))
    assert with_shortcut < 0.95 * without


def test_calling_overlapping_boxes_alone_is_caught(monkeypatch):
    """The shortcut taken in every box (overlapping ones too) must fail the comparison."""
    scene = grid_instance_scene(11, spacing=0.45)
    assert_same_hits(scene, flatten_instances(scene), 11)  # passes as built
    monkeypatch.setattr(instances_module, "lone_boxes",
                        lambda low, *_: np.ones(len(low), bool))
    with pytest.raises(AssertionError):
        assert_same_hits(scene, flatten_instances(scene), 11)
