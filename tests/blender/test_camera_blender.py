"""The scene camera in real Blender (issue 18 items 1 and 4): camera.dof exported as Cycles
reads it (aperture from F-stop and focal length, focus distance or focus object along the
viewing axis, blades, rotation, ratio; orthographic apertures), an F12 with depth of field,
and one warning for each camera effect Lumina does not model, with what renders instead."""

import math

import bpy
import numpy as np
import pytest

from tests.support import scenes
from tests.support.blender import register_addon
from tests.support.cycles import (
    assert_finite,
    ensure_lumina,
    fresh_scene,
    render_linear,
    stats,
)


@pytest.fixture
def export():
    addon = register_addon()
    scenes.reset_scene()
    scenes.add_camera((0, -10, 0), (0, 0, 0), lens=50.0)
    scenes.mesh_object("Tri", [(0, 0, 0), (1, 0, 0), (0, 0, 1)], [(0, 1, 2)])

    def run():
        report = addon.engine.export.ExportReport()
        data = addon.engine.export.export_scene(bpy.context.evaluated_depsgraph_get(), report)
        return data, report

    return run


def test_without_depth_of_field_the_camera_is_a_pinhole(export):
    data, report = export()
    assert data.camera.aperture_size == 0.0 and not data.camera.depth_of_field
    assert not report.warnings


def test_the_aperture_is_the_focal_length_over_twice_the_f_stop(export):
    cam = bpy.context.scene.camera.data
    cam.dof.use_dof = True
    cam.dof.aperture_fstop = 2.0
    cam.dof.focus_distance = 7.5
    cam.dof.aperture_blades = 6
    cam.dof.aperture_rotation = math.radians(15.0)
    cam.dof.aperture_ratio = 1.5
    data, report = export()
    camera = data.camera
    assert math.isclose(camera.aperture_size, 50.0e-3 / (2.0 * 2.0), rel_tol=1e-6)
    assert math.isclose(camera.focus_distance, 7.5, rel_tol=1e-6)
    assert camera.aperture_blades == 6
    assert math.isclose(camera.aperture_rotation, math.radians(15.0), rel_tol=1e-6)
    assert math.isclose(camera.aperture_ratio, 1.5, rel_tol=1e-6)
    assert not report.warnings


def test_an_orthographic_aperture_is_one_over_twice_the_f_stop(export):
    cam = bpy.context.scene.camera.data
    cam.type = "ORTHO"
    cam.dof.use_dof = True
    cam.dof.aperture_fstop = 4.0
    data, _ = export()
    assert data.camera.orthographic
    assert math.isclose(data.camera.aperture_size, 1.0 / 8.0, rel_tol=1e-6)


def test_the_focus_object_is_its_distance_along_the_viewing_axis(export):
    cam = bpy.context.scene.camera
    cam.data.dof.use_dof = True
    cam.data.dof.focus_distance = 99.0  # ignored with a focus object
    target = bpy.data.objects.new("Target", None)
    target.location = (3.0, -4.0, 2.0)  # 6 units in front of the camera, off its axis
    bpy.context.scene.collection.objects.link(target)
    cam.data.dof.focus_object = target
    cam.scale = (2.0, 2.0, 2.0)  # the camera's scale does not change the distance
    data, _ = export()
    assert math.isclose(data.camera.focus_distance, 6.0, rel_tol=1e-6)


def test_a_focus_bone_is_the_bone_s_head_along_the_viewing_axis(export):
    camera = bpy.context.scene.camera
    armature = bpy.data.armatures.new("Rig")
    rig = bpy.data.objects.new("Rig", armature)
    bpy.context.scene.collection.objects.link(rig)
    bpy.context.view_layer.objects.active = rig
    bpy.ops.object.mode_set(mode="EDIT")
    for name, y in (("Root", 0.0), ("Far", 4.0)):
        bone = armature.edit_bones.new(name)
        bone.head, bone.tail = (0.0, y, 0.0), (0.0, y, 1.0)
    bpy.ops.object.mode_set(mode="OBJECT")
    rig.location = (1.0, -2.0, 0.5)  # the camera is at y = -10, looking along +y
    camera.data.dof.use_dof = True
    camera.data.dof.focus_object = rig
    data, _ = export()
    assert math.isclose(data.camera.focus_distance, 8.0, rel_tol=1e-6)
    camera.data.dof.focus_subtarget = "Far"
    data, _ = export()
    assert math.isclose(data.camera.focus_distance, 12.0, rel_tol=1e-6)


def test_a_focus_distance_of_zero_warns(export):
    cam = bpy.context.scene.camera.data
    cam.dof.use_dof = True
    cam.dof.focus_distance = 0.0
    data, report = export()
    assert data.camera.focus_distance == pytest.approx(1e-5)
    assert any("focus distance is 0" in w for w in report.warnings)


def test_one_sample_with_depth_of_field_warns(export):
    bpy.context.scene.camera.data.dof.use_dof = True
    bpy.context.scene.lumina.samples = 1
    _, report = export()
    assert any("more than one sample" in w for w in report.warnings)


@pytest.mark.parametrize("panorama", ["EQUIRECTANGULAR", "FISHEYE_EQUISOLID", "MIRRORBALL"])
def test_a_panoramic_camera_warns_and_renders_as_its_perspective_lens(export, panorama):
    cam = bpy.context.scene.camera.data
    cam.type = "PANO"
    cam.panorama_type = panorama
    data, report = export()
    assert not data.camera.orthographic
    assert len([w for w in report.warnings if "panoramic" in w]) == 1
    assert "perspective camera with its 50 mm lens" in report.warnings[0]


def test_a_custom_camera_warns(export):
    camera = bpy.context.scene.camera.data
    types = {item.identifier for item in camera.bl_rna.properties["type"].enum_items}
    if "CUSTOM" not in types:
        # Blender 4.2 has no custom (OSL) camera (5.0 added it): there is nothing to warn
        # about, and every camera type it has is one this module tests.
        assert types == {"PERSP", "ORTHO", "PANO"}
        return
    camera.type = "CUSTOM"
    _, report = export()
    assert any("custom (OSL) cameras are not modelled" in w for w in report.warnings)


def test_a_rolling_shutter_warns_only_with_motion_blur(export):
    scene = bpy.context.scene
    scene.cycles.rolling_shutter_type = "TOP"
    _, report = export()
    assert not any("rolling shutter" in w for w in report.warnings)
    scene.render.use_motion_blur = True
    _, report = export()
    assert len([w for w in report.warnings if "rolling shutter" in w]) == 1


def test_stereoscopy_warns(export):
    bpy.context.scene.render.use_multiview = True
    _, report = export()
    assert any("stereoscopy" in w for w in report.warnings)


def test_a_lens_shift_is_modelled_without_a_warning(export):
    bpy.context.scene.camera.data.shift_x = 0.2
    _, report = export()
    assert not report.warnings


@pytest.mark.parametrize("light_type", ["SPOT", "POINT"])
def test_a_light_as_the_camera_renders_as_cycles_does(tmp_path, light_type):
    scene = fresh_scene(width=48, height=32, world=(0.2, 0.2, 0.2))
    light = scenes.add_light(light_type, "Lamp", (0.0, -6.0, 1.0), 100.0)
    scenes.aim(light, (0.0, 0.0, 0.0))
    if light_type == "SPOT":
        light.data.spot_size = math.radians(60.0)
    scenes.mesh_object("Ground", [(-5, -5, 0), (5, -5, 0), (5, 5, 0), (-5, 5, 0)],
                       [(0, 1, 2, 3)])
    scene.camera = light
    report = ensure_lumina().engine.export.ExportReport()
    data = ensure_lumina().engine.export.export_scene(bpy.context.evaluated_depsgraph_get(),
                                                      report)
    lens = 16.0 / math.tan(math.radians(30.0)) if light_type == "SPOT" else 50.0
    assert any(f"{lens:.3g} mm perspective camera" in w for w in report.warnings)
    width = data.camera.plane_max[0] - data.camera.plane_min[0]
    assert math.isclose(width, 36.0 / lens, rel_tol=1e-6)
    image = render_linear(scene, tmp_path / "light_camera.exr", "LUMINA")
    assert_finite(image)


def test_the_camera_panels_show_depth_of_field_under_lumina():
    ensure_lumina()
    for name in ("DATA_PT_camera_dof", "DATA_PT_camera_dof_aperture"):
        assert "LUMINA" in getattr(bpy.types, name).COMPAT_ENGINES


def test_an_f12_with_depth_of_field_blurs_and_names_the_stage(tmp_path):
    scene = fresh_scene(width=64, height=48, world=(0.05, 0.05, 0.05))
    scenes.add_light("POINT", "Lamp", (0.0, -3.0, 4.0), 800.0)
    near = scenes.mesh_object("Near", [(-0.2, 0, -0.2), (0.2, 0, -0.2), (0.2, 0, 0.2),
                                       (-0.2, 0, 0.2)], [(0, 1, 2, 3)],
                              location=(0.3, -3.0, 1.0))
    assert near is not None
    scenes.mesh_object("Ground", [(-6, -6, 0), (6, -6, 0), (6, 6, 0), (-6, 6, 0)],
                       [(0, 1, 2, 3)])
    camera = scenes.add_camera((0.0, -6.0, 1.5), (0.0, 0.0, 0.5), lens=50.0)
    camera.data.dof.use_dof = True
    camera.data.dof.aperture_fstop = 0.5
    camera.data.dof.focus_distance = 6.0
    scene.lumina.antialiasing = "ADAPTIVE"
    image = render_linear(scene, tmp_path / "dof.exr", "LUMINA")
    assert_finite(image)
    result = dict(stats())
    assert result["lens_pixels"] > 0
    assert "depth of field" in result["stages"]
    # The pinhole render of the same scene differs only where the lens blurs.
    camera.data.dof.use_dof = False
    pinhole = render_linear(scene, tmp_path / "pinhole.exr", "LUMINA")
    assert "depth of field" not in stats()["stages"]
    changed = np.abs(image - pinhole).max(axis=-1) > 0
    assert 0 < changed.sum() <= result["lens_pixels"]


def test_the_viewport_camera_view_has_the_camera_s_depth_of_field(export):
    cam = bpy.context.scene.camera.data
    cam.dof.use_dof = True
    cam.dof.aperture_fstop = 1.4
    cam.dof.focus_distance = 4.0
    space, region_3d, region = next(
        (area.spaces[0], area.spaces[0].region_3d,
         next(r for r in area.regions if r.type == "WINDOW"))
        for screen in bpy.data.screens for area in screen.areas if area.type == "VIEW_3D")
    region_3d.view_perspective = "CAMERA"
    depsgraph = bpy.context.evaluated_depsgraph_get()
    view = ensure_lumina().engine.export.export_view_camera(depsgraph, space, region_3d,
                                                            region.width, region.height)
    f12, _ = export()
    assert view.aperture_size == f12.camera.aperture_size > 0.0
    assert view.focus_distance == f12.camera.focus_distance == pytest.approx(4.0)
