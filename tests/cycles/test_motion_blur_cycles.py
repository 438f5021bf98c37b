"""Motion blur against Cycles (issue 18 item 3, docs/motion-blur.md): an emissive square
moving its own width during the shutter, rendered by both engines through F12 with Render
Properties > Motion Blur on (shutter 1 frame, centred), gives the same smear.

An orthographic camera one unit per pixel, a black world: each pixel column's mean over the
square's 16 rows is the fraction of the shutter the square covers there, a tent 16 pixels
wide. Cycles: 256 samples, 0.01 px filter (its samples at the pixel centre), no denoiser.
Lumina: ADAPTIVE 4 x 4 (its samples over the pixel's area, 17 time slices).
"""

import bpy
import numpy as np

from tests.support.cycles import fresh_scene, record_parity, render_linear, scenes, set_cycles

WIDTH, HEIGHT, SIZE = 64, 32, 8.0
ROWS = slice(8, 24)
ASSERTED = 0.05


def moving_square_scene():
    """An 8 x 16 emissive rectangle moving +8 units a frame, seen at frame 2."""
    scene = fresh_scene("LUMINA", WIDTH, HEIGHT, world=(0.0, 0.0, 0.0))
    material = scenes.shader_material("Glow", "ShaderNodeEmission", Color=(1, 1, 1, 1),
                                      Strength=1.0)
    bpy.ops.mesh.primitive_plane_add(size=1.0, location=(0.0, 0.0, 0.0))
    square = bpy.context.active_object
    square.scale = (SIZE, 2.0 * SIZE, 1.0)
    square.data.materials.append(material)
    for frame, x in ((1, -SIZE), (3, SIZE)):
        square.location.x = x
        square.keyframe_insert(data_path="location", index=0, frame=frame)
    scenes.set_linear(square)
    camera = scenes.add_camera((0.0, 0.0, 10.0), (0.0, 0.0, 0.0))
    camera.data.type = "ORTHO"
    camera.data.ortho_scale = float(WIDTH)
    scene.frame_set(2)
    scene.render.use_motion_blur = True
    scene.render.motion_blur_shutter = 1.0
    scene.render.motion_blur_position = "CENTER"
    scene.lumina.antialiasing = "ADAPTIVE"
    scene.lumina.samples = 4
    set_cycles(scene, samples=256)
    return scene


def test_the_smear_matches_cycles(tmp_path):
    scene = moving_square_scene()
    lumina = render_linear(scene, tmp_path / "lumina.exr", "LUMINA")[ROWS, :, 0].mean(axis=0)
    cycles = render_linear(scene, tmp_path / "cycles.exr", "CYCLES")[ROWS, :, 0].mean(axis=0)
    x = np.arange(WIDTH) + 0.5 - WIDTH / 2.0  # pixel centres in world x
    tent = np.clip(1.0 - np.abs(x) / SIZE, 0.0, 1.0)
    difference = float(np.abs(lumina - cycles).max())
    record_parity("motion blur square", "max column difference", difference, ASSERTED)
    record_parity("motion blur square", "Cycles vs tent", float(np.abs(cycles - tent).max()),
                  ASSERTED)
    record_parity("motion blur square", "Lumina vs tent", float(np.abs(lumina - tent).max()),
                  ASSERTED)
    assert np.abs(cycles - tent).max() <= ASSERTED  # the scene is what we think it is
    assert difference <= ASSERTED
    assert np.count_nonzero(lumina > 0.01) == np.count_nonzero(cycles > 0.01)
