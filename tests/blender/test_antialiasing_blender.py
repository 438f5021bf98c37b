"""Anti-aliasing through real Blender (issue 5): ADAPTIVE is the default of a new scene; the
`Lumina Samples` pass (view_layer.lumina.use_pass_samples) appears in a multilayer EXR and
on the compositor's Render Layers node, holding 1 where a pixel was not refined and n x n
where it was; and F12 gives the same image bit for bit whatever the thread count, equal to
the tracer's own render of the exported scene."""

import bpy
import numpy as np
import pytest

from tests.support.cycles import ensure_lumina, fresh_scene, plane, render_to, scenes, stats
from tests.support.exr import compositor_output, render_layers, set_single_layer_exr

WIDTH, HEIGHT = 96, 64
LAYER = "ViewLayer"
SAMPLES = f"{LAYER}.Lumina Samples.X"






def small_scene(mode="ADAPTIVE", samples=4):
    """A ground, a cube and a UV sphere under a point light, a world colour: silhouettes,
    a shadow edge and a smooth shaded sphere."""
    scene = fresh_scene("LUMINA", WIDTH, HEIGHT, world=(0.1, 0.12, 0.15))
    plane("Ground", 12.0, scenes.diffuse_material("Ground", (0.7, 0.7, 0.7)))
    bpy.ops.mesh.primitive_cube_add(size=1.2, location=(0.9, 0.3, 0.6))
    bpy.context.active_object.data.materials.append(
        scenes.diffuse_material("Cube", (0.2, 0.4, 0.9)))
    bpy.ops.mesh.primitive_uv_sphere_add(radius=0.7, location=(-1.0, -0.4, 0.7))
    bpy.ops.object.shade_smooth()
    scenes.add_light("POINT", "Lamp", (2.5, -3.0, 4.0), 800.0)
    scenes.add_camera((0.5, -6.0, 2.8), (0.0, 0.0, 0.5), lens=35.0)
    scene.lumina.antialiasing = mode
    scene.lumina.samples = samples
    return scene




def combined(layers):
    return np.stack([layers[f"{LAYER}.Combined.{c}"] for c in "RGBA"], axis=-1)


def direct_render(scene):
    """The tracer's own render of the exported scene (no RenderEngine): its film as
    (H, W, 4) RGBA and (H, W) sample counts, rows top to bottom like the EXR."""
    engine = ensure_lumina().engine
    data = engine.export.export_scene(bpy.context.evaluated_depsgraph_get())
    renderer = engine.tracer.bands.render_scene(data)
    film = renderer.film
    rgba = film.rgba().reshape(film.height, film.width, 4)[::-1]
    count = film.count.reshape(film.height, film.width)[::-1]
    return rgba, count, renderer


# --- defaults ------------------------------------------------------------------------------

def test_new_scene_defaults_to_adaptive():
    scene = scenes.reset_scene()
    ensure_lumina()
    settings = bpy.context.scene.lumina
    assert settings.antialiasing == "ADAPTIVE"
    assert settings.samples == 4
    assert settings.adaptive_threshold == pytest.approx(0.05)
    assert scene.view_layers[0].lumina.use_pass_samples is False
    exported = ensure_lumina().engine.export.export_settings(scene)
    assert (exported.antialiasing, exported.samples) == ("ADAPTIVE", 4)
    assert exported.adaptive_threshold == pytest.approx(0.05)


# --- the Lumina Samples pass -----------------------------------------------------------------

def test_samples_pass_in_the_multilayer_exr(tmp_path):
    """1 where not refined, n x n where refined; the refined pixels are the tracer's own
    (the same film bit for bit), a minority of the frame, along silhouettes."""
    scene = small_scene("ADAPTIVE", samples=4)
    scene.view_layers[0].lumina.use_pass_samples = True
    layers = render_layers(scene, tmp_path / "adaptive.exr")
    assert SAMPLES in layers
    samples = layers[SAMPLES]
    assert samples.shape == (HEIGHT, WIDTH)
    assert set(np.unique(samples)) == {1.0, 16.0}
    refined = samples == 16.0
    assert stats()["antialiasing"] == "ADAPTIVE"
    assert stats()["refined_pixels"] == refined.sum()
    assert 0.02 < refined.mean() < 0.5, refined.mean()
    rgba, count, _ = direct_render(scene)
    np.testing.assert_array_equal(samples, count)
    np.testing.assert_array_equal(combined(layers), rgba)
    # Camera rays: one per pixel, then 16 per refined pixel.
    assert stats()["rays"]["camera"] == WIDTH * HEIGHT + 16 * int(refined.sum())


@pytest.mark.parametrize("mode, n, expected", [("UNIFORM", 3, 9.0), ("NONE", 4, 1.0)])
def test_samples_pass_under_uniform_and_none(tmp_path, mode, n, expected):
    scene = small_scene(mode, samples=n)
    scene.view_layers[0].lumina.use_pass_samples = True
    layers = render_layers(scene, tmp_path / f"{mode}.exr")
    np.testing.assert_array_equal(layers[SAMPLES], expected)
    assert stats()["refined_pixels"] == 0


def test_no_samples_pass_unless_asked_for(tmp_path):
    scene = small_scene("ADAPTIVE")
    layers = render_layers(scene, tmp_path / "plain.exr")
    assert sorted(layers) == [f"{LAYER}.Combined.{c}" for c in "ABGR"]


def test_samples_pass_in_the_compositor(tmp_path):
    """The Render Layers node offers the Lumina Samples socket exactly when the pass is on,
    and hands the compositor the pass's values."""
    scene = small_scene("ADAPTIVE")
    view_layer = scene.view_layers[0]
    view_layer.lumina.use_pass_samples = True
    expected = render_layers(scene, tmp_path / "passes.exr")[SAMPLES]
    tree, node = compositor_output(scene, "Samples Compositing",
                                   lambda layers: layers.outputs["Lumina Samples"])
    outputs = {o.name: o.enabled for o in node.outputs}
    assert outputs["Image"] and outputs.get("Lumina Samples") is True, outputs
    set_single_layer_exr(scene)
    composited = render_to(scene, tmp_path / "composited.exr")
    np.testing.assert_array_equal(composited[..., 0], expected)
    # Off again (and the node told so): the socket goes.
    view_layer.lumina.use_pass_samples = False
    view_layer.update_render_passes()
    assert not render_layers_sockets(tree, node.name).get("Lumina Samples", False)


def render_layers_sockets(tree, name):
    return {o.name: o.enabled for o in tree.nodes[name].outputs}


def test_ticking_the_samples_pass_updates_an_existing_render_layers_node():
    """The checkbox itself updates the sockets of a Render Layers node that exists already
    (no other pass toggle, no render in between)."""
    scene = small_scene("ADAPTIVE")
    tree, node = compositor_output(scene, "Samples Toggle", None)
    name = node.name
    assert not render_layers_sockets(tree, name).get("Lumina Samples", False)
    view_layer = scene.view_layers[0]
    view_layer.lumina.use_pass_samples = True
    assert render_layers_sockets(tree, name).get("Lumina Samples") is True
    view_layer.lumina.use_pass_samples = False
    assert not render_layers_sockets(tree, name).get("Lumina Samples", False)


# --- determinism through Blender -----------------------------------------------------------

@pytest.mark.parametrize("mode", ["UNIFORM", "ADAPTIVE"])
def test_f12_is_identical_across_thread_counts(tmp_path, mode):
    scene = small_scene(mode, samples=3)
    scene.view_layers[0].lumina.use_pass_samples = True
    renders = []
    for threads in (1, 2):
        scene.lumina.threads = threads
        renders.append(render_layers(scene, tmp_path / f"{threads}.exr"))
    assert sorted(renders[0]) == sorted(renders[1])
    for key in renders[0]:
        np.testing.assert_array_equal(renders[1][key], renders[0][key], err_msg=key)
    # Another seed moves the jittered samples: the image changes, the refined set not.
    scene.lumina.seed = 7
    reseeded = render_layers(scene, tmp_path / "seed7.exr")
    assert (combined(reseeded) != combined(renders[0])).any()
    np.testing.assert_array_equal(reseeded[SAMPLES], renders[0][SAMPLES])
