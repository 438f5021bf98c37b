"""Ray visibility in the tracer (no Blender): an object hidden from the camera is passed by
camera rays (it still casts shadows and shows in mirrors, as in Cycles); an object hidden
from shadow rays casts no shadow (it is still seen). Each is checked against a render of
the scene without the object, pixel for pixel, for triangles and analytic spheres; a
scene where every object is visible builds no extra BVH."""


import numpy as np
import pytest

from engine.tracer.accel import Accelerator
from engine.tracer.bands import render_scene
from engine.tracer.scene import (
    LIGHT_POINT,
    VISIBLE_ALL,
    VISIBLE_CAMERA,
    VISIBLE_SHADOW,
    Lights,
    Materials,
    SceneData,
    Settings,
    Spheres,
)
from tests.support.scenes_pure import box, perspective_camera

WIDTH, HEIGHT = 48, 36
GROUND, BOX, BALL, MIRROR = range(4)  # object ids
HIDDEN = {"box": BOX, "ball": BALL}


def scene(visibility=None, without=(), mirror=False):
    """A ground (object 0), a box (1, triangles) and an analytic ball (2) under a point
    light that throws both their shadows onto the ground in view; with `mirror`, a mirror
    (3) behind them facing the camera. `without`: objects left out altogether."""
    parts = [(np.array([(-6, -6, 0), (6, -6, 0), (6, 6, 0), (-6, 6, 0)], float),
              np.array([(0, 1, 2), (0, 2, 3)]), GROUND, 0)]
    if BOX not in without:
        vertices, faces = box((-0.9, 0.0, 0.5), (1.0, 1.0, 1.0), yaw_degrees=20.0)
        parts.append((vertices, faces, BOX, 1))
    if mirror:
        parts.append((np.array([(-3, 2.5, 0), (3, 2.5, 0), (3, 2.5, 3), (-3, 2.5, 3)], float),
                      np.array([(0, 1, 2), (0, 2, 3)]), MIRROR, 2))
    vertices, faces, objects, materials, offset = [], [], [], [], 0
    for v, f, obj, material in parts:
        vertices.append(v)
        faces.append(f + offset)
        objects.append(np.full(len(f), obj))
        materials.append(np.full(len(f), material))
        offset += len(v)
    spheres = Spheres.empty()
    if BALL not in without:
        spheres = Spheres.from_list([{"centre": (1.0, 0.3, 0.7), "radius": 0.7,
                                      "material": 1}])
        spheres.object_id[:] = BALL
    return SceneData(
        vertices=np.concatenate(vertices), faces=np.concatenate(faces),
        face_material=np.concatenate(materials), face_object=np.concatenate(objects),
        materials=Materials.from_list([{"diffuse": (0.7, 0.7, 0.7)},
                                       {"diffuse": (0.8, 0.2, 0.1)},
                                       {"diffuse": (0.0, 0.0, 0.0), "mirror": (0.9,) * 3}]),
        lights=Lights.from_list([{"kind": LIGHT_POINT, "position": (-3.5, -1.0, 2.5),
                                  "intensity": (40.0, 40.0, 40.0)}]),
        camera=perspective_camera((0.0, -7.0, 2.5), (0.0, 0.0, 0.6), lens=32.0,
                                  size=(WIDTH, HEIGHT)),
        world_color=(0.1, 0.12, 0.15), spheres=spheres, object_visibility=visibility,
        settings=Settings(passes=frozenset({"NORMAL"})))


def visibility(**hidden):
    """Visibility bits with the given objects' bits cleared: box=VISIBLE_CAMERA, ..."""
    bits = np.full(4, VISIBLE_ALL, np.uint8)
    for name, bit in hidden.items():
        bits[HIDDEN[name]] &= ~np.uint8(bit)
    return bits


def outputs(data):
    film = render_scene(data).film
    return {"rgba": film.rgba(), "depth": film.depth_pass(), "normal": film.normal_pass()}


def assert_same(a, b, what):
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=f"{what}: {key}")


def test_all_visible_builds_no_view():
    assert Accelerator(scene()).views == {}
    assert Accelerator(scene(np.full(4, VISIBLE_ALL, np.uint8))).views == {}
    assert set(Accelerator(scene(visibility(box=VISIBLE_CAMERA))).views) == {"camera"}
    assert set(Accelerator(scene(visibility(ball=VISIBLE_SHADOW))).views) == {"shadow"}


@pytest.mark.parametrize("name", ["box", "ball"])
def test_hidden_from_camera_and_shadow_is_as_if_removed(name):
    hidden = outputs(scene(visibility(**{name: VISIBLE_ALL})))
    removed = outputs(scene(without=(HIDDEN[name],)))
    assert_same(hidden, removed, f"{name} hidden from every ray")
    assert (removed["rgba"] != outputs(scene())["rgba"]).any()


@pytest.mark.parametrize("name", ["box", "ball"])
def test_hidden_from_camera_still_casts_its_shadow(name):
    full = outputs(scene())
    hidden = outputs(scene(visibility(**{name: VISIBLE_CAMERA})))
    removed = outputs(scene(without=(HIDDEN[name],)))
    # Camera rays see what is behind the object: depth and normal as without it.
    np.testing.assert_array_equal(hidden["depth"], removed["depth"])
    np.testing.assert_array_equal(hidden["normal"], removed["normal"])
    # ... and its shadow stays: darker than without it where the shadow falls.
    darker = hidden["rgba"][:, 0] < removed["rgba"][:, 0] - 1e-3
    assert darker.sum() >= 20, darker.sum()
    # Where neither the object nor its shadow is, the image is the full scene's.
    elsewhere = ~darker & (hidden["depth"][:, 0] == full["depth"][:, 0])
    np.testing.assert_array_equal(hidden["rgba"][elsewhere], full["rgba"][elsewhere])


@pytest.mark.parametrize("name", ["box", "ball"])
def test_hidden_from_shadow_rays_casts_no_shadow(name):
    full = outputs(scene())
    hidden = outputs(scene(visibility(**{name: VISIBLE_SHADOW})))
    removed = outputs(scene(without=(HIDDEN[name],)))
    np.testing.assert_array_equal(hidden["depth"], full["depth"])  # still seen
    seen = full["depth"][:, 0] != removed["depth"][:, 0]
    ground = ~seen
    assert seen.sum() > 30
    # The ground (and the other object) are lit as though the object were not there.
    np.testing.assert_array_equal(hidden["rgba"][ground], removed["rgba"][ground])
    assert (hidden["rgba"][ground] != full["rgba"][ground]).any(axis=1).sum() >= 20


@pytest.mark.parametrize("name", ["box", "ball"])
def test_hidden_from_camera_is_seen_in_a_mirror(name):
    """Reflection rays see every object (Cycles: visible_glossy is its own switch)."""
    full = outputs(scene(mirror=True))
    hidden = outputs(scene(visibility(**{name: VISIBLE_CAMERA}), mirror=True))
    removed = outputs(scene(without=(HIDDEN[name],), mirror=True))
    np.testing.assert_array_equal(hidden["depth"], removed["depth"])  # camera rays pass it
    # The mirror (normal -y, towards the camera) where the camera sees it in every scene.
    mirror_pixels = (full["normal"][:, 1] < -0.999) & (removed["normal"][:, 1] < -0.999)
    # Mirror pixels showing the object: the same as with the object visible.
    reflected = mirror_pixels & (full["rgba"] != removed["rgba"]).any(axis=1)
    assert reflected.sum() >= 20, reflected.sum()
    np.testing.assert_array_equal(hidden["rgba"][reflected], full["rgba"][reflected])
