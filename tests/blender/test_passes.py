"""Lumina's passes through real Blender (issue 8): Combined, Depth, Normal and Lumina Samples
registered by update_render_passes, written into a multilayer EXR and read back, each
against what it must hold (analytic depths and normals, the known sample counts, the
tracer's own film); the Normal pass against Cycles'; its socket on the compositor's Render
Layers node."""


import bpy
import numpy as np
import pytest

from tests.support.cycles import (
    diffuse_bsdf_material,
    ensure_lumina,
    erode,
    fresh_scene,
    plane,
    render_to,
    scenes,
    set_cycles,
    stats,
)
from tests.support.exr import compositor_output, render_layers, set_single_layer_exr

LAYER = "ViewLayer"
WIDTH, HEIGHT = 64, 48
CAMERA_HEIGHT, LENS, SENSOR = 10.0, 50.0, 36.0
CENTRE, RADIUS = np.array([0.6, -0.4, 1.2]), 1.2


def top_down_scene(antialiasing="NONE", samples=2):
    """A ground plane at z = 0 filling the view except one corner (a miss), and an analytic
    sphere (an Empty displayed as a sphere), under a camera looking straight down from
    z = 10: every ground pixel has depth 10 and normal +Z, a sphere pixel the analytic
    hit's."""
    scene = fresh_scene("LUMINA", WIDTH, HEIGHT, world=(0.2, 0.25, 0.3))
    plane("Ground", 6.0, scenes.diffuse_material("Ground", (0.7, 0.7, 0.7)),
          location=(-1.0, -0.5, 0.0))
    ball = bpy.data.objects.new("Ball", None)
    ball.empty_display_type = "SPHERE"
    ball.empty_display_size = RADIUS
    ball.location = CENTRE
    scene.collection.objects.link(ball)
    scenes.add_light("POINT", "Lamp", (2.0, -2.0, 6.0), 900.0)
    camera = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    camera.location = (0.0, 0.0, CAMERA_HEIGHT)  # no rotation: looks down -Z, +Y up
    camera.data.lens, camera.data.sensor_width = LENS, SENSOR
    scene.collection.objects.link(camera)
    scene.camera = camera
    layer = scene.view_layers[0]
    layer.use_pass_z = layer.use_pass_normal = True
    layer.lumina.use_pass_samples = True
    scene.lumina.antialiasing, scene.lumina.samples = antialiasing, samples
    return scene


def analytic_first_hits():
    """(depth, normal, graze) of each pixel-centre ray, rows top to bottom like the EXR;
    depth inf and normal 0 for a miss; graze marks rays within 1e-4 of an outline."""
    pixel = SENSOR / LENS / WIDTH  # view-plane units per pixel at distance 1 (AUTO fit)
    x = (np.arange(WIDTH) + 0.5 - WIDTH / 2) * pixel
    y = (np.arange(HEIGHT) + 0.5 - HEIGHT / 2) * pixel
    sx, sy = np.meshgrid(x, y[::-1])
    d = np.stack([sx, sy, -np.ones_like(sx)], axis=-1)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    eye = np.array([0.0, 0.0, CAMERA_HEIGHT])
    f = eye - CENTRE
    b = d @ f
    disc = b * b - (f @ f - RADIUS ** 2)
    t_sphere = np.where(disc >= 0, -b - np.sqrt(np.maximum(disc, 0.0)), np.inf)
    t_plane = CAMERA_HEIGHT / -d[..., 2]
    ground = eye + t_plane[..., None] * d
    edge_x, edge_y = np.abs(ground[..., 0] + 1.0), np.abs(ground[..., 1] + 0.5)
    on_ground = (edge_x < 3.0) & (edge_y < 3.0)
    t_plane = np.where(on_ground, t_plane, np.inf)
    sphere = t_sphere < t_plane
    t = np.minimum(t_sphere, t_plane)
    hit_z = eye[2] + t * d[..., 2]
    depth = np.where(np.isfinite(t), CAMERA_HEIGHT - hit_z, np.inf)
    normal = np.zeros(d.shape)
    normal[sphere] = (eye + t_sphere[..., None] * d - CENTRE)[sphere] / RADIUS
    normal[~sphere & on_ground, 2] = 1.0
    graze = (np.abs(disc) < 1e-4) | (np.abs(edge_x - 3.0) < 1e-4) | (np.abs(edge_y - 3.0) < 1e-4)
    return depth, normal, graze


def normal_of(layers):
    return np.stack([layers[f"{LAYER}.Normal.{c}"] for c in "XYZ"], axis=-1)


def combined_of(layers):
    return np.stack([layers[f"{LAYER}.Combined.{c}"] for c in "RGBA"], axis=-1)


def direct_film():
    """The tracer's own render of the exported scene, no RenderEngine in between."""
    engine = ensure_lumina().engine
    data = engine.export.export_scene(bpy.context.evaluated_depsgraph_get())
    return engine.tracer.bands.render_scene(data).film


def as_image(film, values):
    """(N, k) film rows, bottom to top, as (H, W, k) top to bottom."""
    return values.reshape(film.height, film.width, -1)[::-1]


EXPECTED_CHANNELS = sorted([f"{LAYER}.Combined.{c}" for c in "RGBA"] + [f"{LAYER}.Depth.Z"]
                           + [f"{LAYER}.Normal.{c}" for c in "XYZ"]
                           + [f"{LAYER}.Lumina Samples.X"])


def test_multilayer_exr_holds_every_pass(tmp_path):
    scene = top_down_scene("NONE")
    layers = render_layers(scene, tmp_path / "passes.exr")
    assert sorted(layers) == EXPECTED_CHANNELS
    depth, normal, graze = analytic_first_hits()
    miss, keep = ~np.isfinite(depth), ~graze
    assert miss.sum() > 50 and (normal[..., 2] < 0.999).sum() > 200  # sky and sphere in view
    # Depth: the analytic distance along the camera axis, 1e10 for the sky (as Cycles).
    z = layers[f"{LAYER}.Depth.Z"]
    relative = np.abs(z[keep & ~miss] / depth[keep & ~miss] - 1.0).max()
    np.testing.assert_array_equal(z[keep & miss], 1e10)
    # Normal: the analytic world-space normal, zero for the sky.
    error = np.abs(normal_of(layers)[keep] - normal[keep]).max()
    print(f"PASSES | depth max relative error {relative:.2e} | normal max abs error "
          f"{error:.2e} | {int(graze.sum())} grazing pixels left out")
    assert relative < 1e-5 and error < 1e-5
    # Lumina Samples: one camera ray per pixel.
    np.testing.assert_array_equal(layers[f"{LAYER}.Lumina Samples.X"], 1.0)
    # Every pass bit for bit what the tracer's film holds.
    film = direct_film()
    np.testing.assert_array_equal(combined_of(layers), as_image(film, film.rgba()))
    np.testing.assert_array_equal(normal_of(layers), as_image(film, film.normal_pass()))
    np.testing.assert_array_equal(z, as_image(film, film.depth_pass())[..., 0])


@pytest.mark.parametrize("mode, n", [("UNIFORM", 2), ("ADAPTIVE", 3)])
def test_anti_aliased_passes(tmp_path, mode, n):
    """With jittered samples the Normal pass is their mean (shorter than 1 at the sphere's
    silhouette against the ground, and at the ground's edge against the sky), the Samples
    pass their count; every pass is the film's."""
    scene = top_down_scene(mode, n)
    layers = render_layers(scene, tmp_path / f"{mode}.exr")
    assert sorted(layers) == EXPECTED_CHANNELS
    samples = layers[f"{LAYER}.Lumina Samples.X"]
    if mode == "UNIFORM":
        np.testing.assert_array_equal(samples, n * n)
    else:
        assert set(np.unique(samples)) == {1.0, n * n}
        assert stats()["refined_pixels"] == (samples == n * n).sum()
    length = np.linalg.norm(normal_of(layers), axis=-1)
    assert ((length > 0.05) & (length < 0.95)).sum() >= 10  # silhouettes average down
    film = direct_film()
    np.testing.assert_array_equal(combined_of(layers), as_image(film, film.rgba()))
    np.testing.assert_array_equal(normal_of(layers), as_image(film, film.normal_pass()))
    np.testing.assert_array_equal(samples, as_image(film, film.samples_pass())[..., 0])
    # Inside the ground, a pixel away from the sphere and the edges, every sample's normal
    # is +Z.
    _, normal, _ = analytic_first_hits()
    flat = erode(normal[..., 2] == 1.0, 1)
    assert flat.sum() > 500
    np.testing.assert_allclose(normal_of(layers)[flat],
                               np.broadcast_to([0.0, 0.0, 1.0], (flat.sum(), 3)), atol=1e-6)


def test_normal_pass_only_when_asked_for(tmp_path):
    scene = top_down_scene("NONE")
    scene.view_layers[0].use_pass_normal = False
    layers = render_layers(scene, tmp_path / "no_normal.exr")
    assert not any(".Normal." in key for key in layers)


# --- against Cycles ----------------------------------------------------------------------

def smooth_scene(engine):
    """A smooth UV sphere, a tilted ground and a small plane seen from behind (Cycles flips
    the normal of a back-facing hit towards the viewer), Diffuse BSDF materials (so Cycles'
    closure normal is the shading normal itself)."""
    scene = fresh_scene(engine, 96, 72, world=(0.1, 0.1, 0.1))
    material = diffuse_bsdf_material("Grey", (0.8, 0.8, 0.8))
    plane("Ground", 10.0, material).rotation_euler = (0.2, 0.1, 0.0)
    back = plane("Back", 1.5, material, location=(1.8, 0.5, 1.2))
    back.rotation_euler = (-1.2, 0.3, 0.0)
    scenes.smooth_sphere("Ball", (0.0, 0.0, 1.0), 1.0, material, segments=32, rings=16)
    scenes.add_light("POINT", "Lamp", (2.5, -3.0, 4.0), 800.0)
    scenes.add_camera((0.5, -6.0, 2.8), (0.0, 0.0, 0.5), lens=35.0)
    scene.view_layers[0].use_pass_normal = True
    set_cycles(scene, samples=1)  # one sample through each pixel centre, as Lumina's ray
    return scene


@pytest.mark.cycles
def test_normal_pass_equals_cycles(tmp_path):
    normals = {}
    for engine in ("LUMINA", "CYCLES"):
        scene = smooth_scene(engine)
        normals[engine] = normal_of(render_layers(scene, tmp_path / f"{engine}.exr"))
    lumina, cycles = normals["LUMINA"], normals["CYCLES"]
    miss = ~cycles.any(axis=-1)
    assert 0.1 < miss.mean() < 0.5
    np.testing.assert_array_equal(lumina[miss], 0.0)
    difference = np.abs(lumina - cycles).max(axis=-1)
    print(f"NORMAL vs CYCLES | {lumina.shape[1]} x {lumina.shape[0]} | max abs difference "
          f"{difference.max():.2e} | mean {difference.mean():.2e}")
    assert difference.max() < 1e-4


def test_normal_pass_in_the_compositor(tmp_path):
    scene = top_down_scene("NONE")
    expected = normal_of(render_layers(scene, tmp_path / "passes.exr"))
    tree, node = compositor_output(scene, "Normal Compositing",
                                   lambda layers: layers.outputs["Normal"])
    assert {o.name: o.enabled for o in node.outputs}["Normal"]
    set_single_layer_exr(scene)
    composited = render_to(scene, tmp_path / "composited.exr")
    np.testing.assert_array_equal(composited[..., :3], expected)
    scene.view_layers[0].use_pass_normal = False
    assert not {o.name: o.enabled for o in tree.nodes[node.name].outputs}["Normal"]
