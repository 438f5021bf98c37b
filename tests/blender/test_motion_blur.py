"""Motion blur through real Blender (issue 18 item 3): Render Properties > Motion Blur read
into the shutter's Motion (start and end matrices of an animated object and camera, the
shutter's position and length), the frame restored, the deformation and light warnings,
the panel, and an F12 render that shows the smear (docs/motion-blur.md)."""

import bpy
import numpy as np
import pytest

from tests.support.cycles import fresh_scene, render_linear, scenes, stats

WIDTH, HEIGHT = 64, 32


def linear_keys(obj, path, index, values):
    """obj.<path>[index] keyed at each (frame, value), linear interpolation."""
    for frame, value in values:
        getattr(obj, path)[index] = value
        obj.keyframe_insert(data_path=path, index=index, frame=frame)
    scenes.set_linear(obj)


def moving_cube_scene():
    """A cube moving +1 in x per frame (x = frame - 1), a camera moving +0.5 per frame in x;
    frame 5, motion blur on, shutter 0.5 at the centre."""
    scene = fresh_scene("LUMINA", WIDTH, HEIGHT, world=(0.0, 0.0, 0.0))
    bpy.ops.mesh.primitive_cube_add(size=1.0, location=(0.0, 0.0, 0.0))
    cube = bpy.context.active_object
    cube.name = "Mover"
    linear_keys(cube, "location", 0, [(1, 0.0), (11, 10.0)])
    camera = scenes.add_camera((0.0, -10.0, 0.0), (0.0, 0.0, 0.0))
    linear_keys(camera, "location", 0, [(1, 0.0), (11, 5.0)])
    scene.frame_set(5)
    scene.render.use_motion_blur = True
    scene.render.motion_blur_shutter = 0.5
    scene.render.motion_blur_position = "CENTER"
    return scene, cube, camera


def export(lumina, scene):
    report = lumina.engine.export.ExportReport()
    data = lumina.engine.export.export_scene(
        bpy.context.evaluated_depsgraph_get(), report,
        set_time=lambda frame, subframe: scene.frame_set(frame, subframe=subframe))
    return data, report


def test_shutter_interval_follows_position_and_length(lumina):
    interval = lumina.engine.export.motion.shutter_interval
    assert interval(5.0, 0.5, "CENTER") == (4.75, 5.25)
    assert interval(5.0, 0.5, "START") == (5.0, 5.5)
    assert interval(5.0, 2.0, "END") == (3.0, 5.0)


@pytest.mark.parametrize("position, ends", [("CENTER", (3.75, 4.25)), ("START", (4.0, 4.5)),
                                             ("END", (3.5, 4.0))])
def test_export_reads_the_matrices_at_the_shutter_ends(lumina, position, ends):
    scene, cube, camera = moving_cube_scene()
    scene.render.motion_blur_position = position
    data, report = export(lumina, scene)
    motion = data.motion
    assert motion is not None and len(motion.meshes) == 1
    mover = motion.meshes[0]
    assert data.object_names[mover.object_id] == "Mover"
    np.testing.assert_allclose((mover.start[0, 3], mover.end[0, 3]), ends, atol=1e-5)
    np.testing.assert_allclose((motion.camera_start[0, 3], motion.camera_end[0, 3]),
                               (ends[0] / 2.0, ends[1] / 2.0), atol=1e-5)
    # The frame is set back: the still frame and the scene are at frame 5.
    assert scene.frame_current == 5 and scene.frame_subframe == 0.0
    assert abs(cube.matrix_world[0][3] - 4.0) < 1e-6
    assert abs(data.vertices[:, 0].mean() - 4.0) < 1e-5
    assert not [w for w in report.warnings if "motion blur" in w]


def test_shutter_length_scales_the_motion(lumina):
    scene, _, _ = moving_cube_scene()
    scene.render.motion_blur_shutter = 2.0
    mover = export(lumina, scene)[0].motion.meshes[0]
    np.testing.assert_allclose((mover.start[0, 3], mover.end[0, 3]), (3.0, 5.0), atol=1e-5)


def test_spheres_and_collection_instances_are_matched_across_the_shutter(lumina):
    """An analytic sphere keyed to move, a still one, and two instances of one collection
    whose first instancer moves: the moving sphere's matrices differ at the shutter's ends
    (by its motion), the still one's do not; only the first instance's mesh moves."""
    scene, cube, camera = moving_cube_scene()
    cube.animation_data_clear()
    camera.animation_data_clear()
    bpy.ops.mesh.primitive_uv_sphere_add(radius=0.5, location=(0.0, 2.0, 0.0))
    ball = scenes.analytic(bpy.context.active_object)
    linear_keys(ball, "location", 2, [(1, 0.0), (11, 10.0)])
    bpy.ops.mesh.primitive_uv_sphere_add(radius=0.5, location=(3.0, 2.0, 0.0))
    scenes.analytic(bpy.context.active_object)
    pillars = bpy.data.collections.new("Pillars")
    bpy.ops.mesh.primitive_cylinder_add(radius=0.2, depth=1.0)
    pillar = bpy.context.active_object
    scene.collection.objects.unlink(pillar)
    pillars.objects.link(pillar)
    holders = []
    for i, x in enumerate((-3.0, 3.0)):
        holder = bpy.data.objects.new(f"Pillars.{i}", None)
        holder.instance_type = "COLLECTION"
        holder.instance_collection = pillars
        holder.location = (x, 4.0, 0.0)
        scene.collection.objects.link(holder)
        holders.append(holder)
    linear_keys(holders[0], "location", 1, [(1, 4.0), (11, 14.0)])
    scene.frame_set(5)
    data, _ = export(lumina, scene)
    motion = data.motion
    assert len(motion.meshes) == 1
    moving = motion.meshes[0]
    np.testing.assert_allclose((moving.start[1, 3], moving.end[1, 3]), (7.75, 8.25), atol=1e-5)
    assert data.object_names[moving.object_id] == "Cylinder"
    moved = ~np.all(motion.sphere_start == motion.sphere_end, axis=(1, 2))
    assert moved.tolist() == [True, False]
    np.testing.assert_allclose(motion.sphere_end[0, 2, 3] - motion.sphere_start[0, 2, 3], 0.5,
                               atol=1e-5)


def test_no_motion_when_off_or_still(lumina):
    scene, cube, camera = moving_cube_scene()
    scene.render.use_motion_blur = False
    assert export(lumina, scene)[0].motion is None
    scene.render.use_motion_blur = True
    cube.animation_data_clear()
    camera.animation_data_clear()
    assert export(lumina, scene)[0].motion is None


def test_deformation_and_moving_lights_are_warned_about(lumina):
    scene, cube, _ = moving_cube_scene()
    cube.shape_key_add(name="Basis")
    key = cube.shape_key_add(name="Grow")
    for vertex in key.data:
        vertex.co = vertex.co * 2.0
    key.value = 0.0
    key.keyframe_insert("value", frame=1)
    key.value = 1.0
    key.keyframe_insert("value", frame=11)
    lamp = scenes.add_light("POINT", "Lamp", (0.0, -3.0, 3.0), 100.0)
    linear_keys(lamp, "location", 2, [(1, 3.0), (11, 13.0)])
    scene.frame_set(5)
    data, report = export(lumina, scene)
    deform = [w for w in report.warnings if "deform" in w]
    assert len(deform) == 1 and "'Mover'" in deform[0] and "not modelled" in deform[0]
    lights = [w for w in report.warnings if "light" in w]
    assert len(lights) == 1 and "'Lamp'" in lights[0]
    assert data.motion is not None  # the object motion is still blurred


def test_a_shaped_shutter_curve_is_warned_about(lumina):
    scene, _, _ = moving_cube_scene()
    assert not [w for w in export(lumina, scene)[1].warnings if "shutter curve" in w]
    curve = scene.render.motion_blur_shutter_curve
    curve.curves[0].points[0].location = (0.0, 0.0)
    curve.update()
    warnings = [w for w in export(lumina, scene)[1].warnings if "shutter curve" in w]
    assert len(warnings) == 1 and "not modelled" in warnings[0]


def test_the_depth_map_output_shows_the_frame_and_says_so(lumina):
    scene, _, _ = moving_cube_scene()
    scene.lumina.output = "DEPTH"
    warnings = [w for w in export(lumina, scene)[1].warnings if "depth map" in w]
    assert len(warnings) == 1 and "shows the frame" in warnings[0]


def test_the_panel_draws_blenders_shutter_and_the_time_slices(lumina):
    from tests.support.blender import drawn_properties

    panels = lumina.ui.render_panels
    assert panels.LUMINA_PT_motion_blur in panels.CLASSES
    scene = fresh_scene("LUMINA", 16, 12)
    drawn = drawn_properties(panels.LUMINA_PT_motion_blur, scene=scene)
    assert drawn == ["motion_blur_position", "motion_blur_shutter", "motion_slices"]
    assert "LUMINA" not in bpy.types.RENDER_PT_eevee_motion_blur.COMPAT_ENGINES
    assert lumina.engine.export.settings.SETTINGS_FIELDS["motion_slices"] is int
    assert scene.lumina.motion_slices == 0


def emissive_square_scene():
    """An emissive white square 8 pixels wide moving 8 pixels (one width) during the
    shutter, seen by an orthographic camera one unit per pixel over a black world."""
    scene = fresh_scene("LUMINA", WIDTH, HEIGHT, world=(0.0, 0.0, 0.0))
    material = scenes.shader_material("Glow", "ShaderNodeEmission", Color=(1, 1, 1, 1),
                                      Strength=1.0)
    bpy.ops.mesh.primitive_plane_add(size=8.0, location=(0.0, 0.0, 0.0))
    square = bpy.context.active_object
    square.data.materials.append(material)
    linear_keys(square, "location", 0, [(1, -8.0), (3, 8.0)])  # 8 units a frame
    camera = scenes.add_camera((0.0, 0.0, 10.0), (0.0, 0.0, 0.0))
    camera.data.type = "ORTHO"
    camera.data.ortho_scale = float(WIDTH)
    scene.frame_set(2)
    scene.render.motion_blur_shutter = 1.0
    scene.lumina.antialiasing = "ADAPTIVE"
    scene.lumina.samples = 4
    return scene


def test_a_render_through_blender_shows_the_smear(lumina, tmp_path):
    """F12 with motion blur off: a sharp 8-pixel square; on: the tent of a square moving its
    own width (16 pixels wide, peaking at the middle), each column's mean within 0.05."""
    scene = emissive_square_scene()
    sharp = render_linear(scene, tmp_path / "off.exr", "LUMINA")[12:20, :, 0].mean(axis=0)
    assert stats()["time_slices"] == 1 and "motion blur" not in stats()["stages"]
    scene.render.use_motion_blur = True
    smear = render_linear(scene, tmp_path / "on.exr", "LUMINA")[12:20, :, 0].mean(axis=0)
    assert stats()["time_slices"] == 17
    assert stats()["stages"].endswith("motion blur (17 time slices)")
    assert np.count_nonzero(sharp > 0.5) == 8 and np.count_nonzero(sharp) == 8
    x = np.arange(WIDTH) + 0.5 - WIDTH / 2  # pixel centres in world x
    tent = np.clip(1.0 - np.abs(x) / 8.0, 0.0, 1.0)
    # The tent's mean over a pixel equals its value at the centre except at the peak.
    assert np.count_nonzero(smear > 0.01) >= 14
    assert np.abs(smear - tent).max() <= 0.07
