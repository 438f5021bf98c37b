"""Ray visibility through real Blender (issue 8), against Cycles: Object Properties >
Visibility > Ray Visibility > Camera and Shadow (obj.visible_camera, obj.visible_shadow).
A red box in front of a mirror under a point light: hidden from the camera, the box leaves
its shadow on the ground and its reflection in the mirror; hidden from shadow rays, it is
seen but casts no shadow. Cycles (direct light and a mirror bounce) does the same, pixel for
pixel within its difference from Lumina elsewhere."""

import bpy
import numpy as np
import pytest

from tests.support.blender import draw_panel
from tests.support.cycles import (
    comparison_mask,
    diffuse_bsdf_material,
    ensure_lumina,
    fresh_scene,
    plane,
    relative_difference,
    render_linear,
    scenes,
    set_cycles,
)

CASES = ("visible", "camera hidden", "shadow hidden")


def box_and_mirror(engine, case):
    scene = fresh_scene(engine, 120, 80, world=(0.05, 0.05, 0.05))
    plane("Ground", 20.0, diffuse_bsdf_material("Ground", (0.6, 0.6, 0.6)))
    bpy.ops.mesh.primitive_cube_add(size=1.0, location=(-0.5, 0.0, 0.5))
    box = bpy.context.active_object
    box.data.materials.append(diffuse_bsdf_material("Red", (0.8, 0.1, 0.1)))
    # A vertical mirror to the right, turned so the camera sees the box's side in it.
    mirror = plane("Mirror", 2.5, scenes.metal_material("Mirror", (1.0, 1.0, 1.0)),
                   location=(2.5, 1.0, 1.0))
    mirror.rotation_euler = (np.pi / 2, 0.0, -0.76)
    scenes.add_light("POINT", "Lamp", (-3.0, -2.0, 5.0), 1500.0).data.shadow_soft_size = 0.0
    scenes.add_camera((0.0, -8.0, 2.0), (0.5, 0.0, 0.8), lens=30.0)
    box.visible_camera = case != "camera hidden"
    box.visible_shadow = case != "shadow hidden"
    set_cycles(scene, samples=4)
    c = scene.cycles
    c.max_bounces = c.glossy_bounces = 2  # the mirror
    c.caustics_reflective = c.caustics_refractive = False
    return scene


@pytest.fixture(scope="module")
def renders(tmp_path_factory):
    ensure_lumina()
    folder = tmp_path_factory.mktemp("visibility")
    images = {}
    for case in CASES:
        for engine in ("LUMINA", "CYCLES"):
            scene = box_and_mirror(engine, case)
            images[engine, case] = render_linear(scene, folder / f"{engine}_{case}.exr",
                                                 engine)
    return images


def red(image):
    """Pixels of the red box (seen directly or in the mirror)."""
    return (image[..., 0] > 0.02) & (image[..., 0] > 3.0 * image[..., 1])


@pytest.mark.parametrize("case", CASES)
def test_matches_cycles(renders, case):
    lumina, cycles = renders["LUMINA", case], renders["CYCLES", case]
    mask = comparison_mask(lumina, cycles)
    value, bias = relative_difference(lumina, cycles, mask)
    print(f"VISIBILITY | {case} | {int(mask.sum())} px | mean relative difference "
          f"{value:.4f} | bias {bias:+.4f}")
    assert mask.sum() > 0.6 * mask.size and value < 0.02
    # The red pixels (box and its reflection) agree too.
    assert (red(lumina) == red(cycles)).mean() > 0.995


@pytest.mark.parametrize("engine", ["LUMINA", "CYCLES"])
def test_camera_hidden_box_keeps_its_shadow_and_reflection(renders, engine):
    visible, hidden = renders[engine, "visible"], renders[engine, "camera hidden"]
    in_view, in_mirror = red(visible), red(hidden)
    direct = in_view & ~in_mirror
    assert direct.sum() > 100, "the box, seen directly, is gone"
    assert in_mirror.sum() > 30 and (in_mirror & ~in_view).sum() == 0, \
        "its reflection stays where it was"
    shadow = shadow_pixels(visible, renders[engine, "shadow hidden"])
    assert shadow.sum() > 30
    np.testing.assert_allclose(hidden[shadow], visible[shadow], atol=1e-6 if engine ==
                               "LUMINA" else 0.02)


@pytest.mark.parametrize("engine", ["LUMINA", "CYCLES"])
def test_shadow_hidden_box_is_seen_without_its_shadow(renders, engine):
    visible, hidden = renders[engine, "visible"], renders[engine, "shadow hidden"]
    assert (red(hidden) == red(visible)).mean() > 0.999
    shadow = shadow_pixels(visible, hidden)
    assert shadow.sum() > 30
    ratio = hidden[shadow][:, :3].mean() / max(visible[shadow][:, :3].mean(), 1e-6)
    assert ratio > 5.0, ratio  # lit ground where the shadow was


def shadow_pixels(with_shadow, without_shadow):
    """Ground pixels much darker with the box's shadow than without it."""
    a, b = with_shadow[..., :3].mean(axis=-1), without_shadow[..., :3].mean(axis=-1)
    return (b > 0.05) & (a < 0.3 * b) & ~red(with_shadow)


# --- export --------------------------------------------------------------------------------

def test_export_reads_visibility_and_an_instancers():
    engine = ensure_lumina().engine
    scene = fresh_scene("LUMINA", 32, 24)
    scenes.add_camera((0.0, -6.0, 2.0), (0.0, 0.0, 0.5))
    plane("Ground", 4.0)
    bpy.ops.mesh.primitive_cube_add(size=1.0, location=(0.0, 0.0, 0.5))
    cube = bpy.context.active_object
    data = engine.export.export_scene(bpy.context.evaluated_depsgraph_get())
    assert data.object_visibility is None  # every object visible: nothing to build
    cube.visible_shadow = False
    # A collection instanced by an Empty hidden from the camera: its objects are too.
    source = bpy.data.collections.new("Source")
    ball = bpy.data.objects.new("Ball", None)
    ball.empty_display_type = "SPHERE"
    source.objects.link(ball)
    instancer = bpy.data.objects.new("Instancer", None)
    instancer.instance_type, instancer.instance_collection = "COLLECTION", source
    instancer.location = (1.5, 0.0, 1.0)
    instancer.visible_camera = False
    scene.collection.objects.link(instancer)
    data = engine.export.export_scene(bpy.context.evaluated_depsgraph_get())
    bits = dict(zip(data.object_names, data.object_visibility))
    scene_module = engine.tracer.scene
    assert bits == {"Ground": scene_module.VISIBLE_ALL,
                    "Cube": scene_module.VISIBLE_CAMERA,
                    "Ball": scene_module.VISIBLE_SHADOW}


# --- the panel ---------------------------------------------------------------------------

def test_ray_visibility_panel_under_blenders_visibility_panel():
    from types import SimpleNamespace

    ensure_lumina()
    panel = bpy.types.LUMINA_PT_ray_visibility
    assert panel.bl_parent_id == "OBJECT_PT_visibility"
    assert "LUMINA" in bpy.types.OBJECT_PT_visibility.COMPAT_ENGINES  # its parent shows
    fresh_scene("LUMINA", 8, 8)
    bpy.ops.mesh.primitive_cube_add()
    cube = bpy.context.active_object
    light = scenes.add_light("POINT", "Lamp", (0.0, 0.0, 3.0), 10.0)
    assert panel.poll(SimpleNamespace(object=cube, engine="LUMINA"))
    assert not panel.poll(SimpleNamespace(object=cube, engine="CYCLES"))
    assert not panel.poll(SimpleNamespace(object=light, engine="LUMINA"))
    _, log = draw_panel(panel, object=cube)
    assert [(e[3], e[1]) for e in log if e[0] == "prop"] == [(cube, "visible_camera"),
                                                             (cube, "visible_shadow")]
