"""Animation through real Blender (issue 8): bpy.ops.render.render(animation=True) renders a
frame range (what `blender -b file.blend -E LUMINA -s 1 -e 24 -a` runs) into numbered
files; keyframed objects, cameras and lights move, each frame the image of that frame
rendered on its own; the seed is mixed with the frame number; memory stays flat over 50
frames (measured in a fresh process); a .blend saved with Lumina settings reopens with them
and renders the same image."""

import json
from pathlib import Path

import bpy
import numpy as np
import pytest

from tests.support.blender import read_image
from tests.support.cycles import (
    ensure_lumina,
    fresh_scene,
    plane,
    render_to,
    scenes,
    set_exr_output,
    stats,
)
from tests.support.exr import render_layers
from tests.support.processes import run_python

TESTS = Path(__file__).resolve().parent
WIDTH, HEIGHT = 64, 48


def red_ball_scene(antialiasing="NONE"):
    """A red analytic ball over a grey ground, a point light, a camera; three frames."""
    scene = fresh_scene("LUMINA", WIDTH, HEIGHT, world=(0.05, 0.05, 0.05))
    plane("Ground", 30.0, scenes.diffuse_material("Ground", (0.6, 0.6, 0.6)))
    bpy.ops.mesh.primitive_uv_sphere_add(radius=0.6, location=(-1.5, 0.0, 0.6))
    ball = scenes.analytic(bpy.context.active_object)
    ball.name = "Ball"
    ball.data.materials.append(scenes.diffuse_material("Red", (0.8, 0.05, 0.05)))
    lamp = scenes.add_light("POINT", "Lamp", (0.0, -3.0, 5.0), 1000.0)
    camera = scenes.add_camera((0.0, -9.0, 3.0), (0.0, 0.0, 0.5), lens=35.0)
    scene.frame_start, scene.frame_end = 1, 3
    scene.lumina.antialiasing = antialiasing
    set_exr_output(scene)
    return scene, ball, lamp, camera


def keyframe(obj, path, values):
    """obj.<path> = values[i] at frame i + 1, linear-looking (every frame is a key)."""
    for frame, value in enumerate(values, start=1):
        setattr(obj, path, value)
        obj.keyframe_insert(data_path=path, frame=frame)


def render_animation(scene, folder):
    """animation=True into folder/frame_####.exr; the frames as RGBA, keyed by number."""
    scene.render.filepath = str(folder / "frame_####")
    scene.render.use_file_extension = True
    bpy.ops.render.render(animation=True)
    frames = {}
    for frame in range(scene.frame_start, scene.frame_end + 1):
        path = folder / f"frame_{frame:04d}.exr"
        assert path.exists(), f"{path.name} was not written"
        frames[frame] = read_image(path)
    return frames


def red_centroid(image):
    mask = (image[..., 0] > 0.05) & (image[..., 0] > 4.0 * image[..., 1])
    assert mask.sum() > 20
    ys, xs = np.nonzero(mask)
    return xs.mean(), ys.mean()


def still_of_frame(scene, frame, path):
    scene.frame_set(frame)
    return render_to(scene, path)


def test_frames_of_moving_object_camera_and_light(tmp_path):
    scene, ball, lamp, camera = red_ball_scene()
    keyframe(ball, "location", [(-1.5, 0.0, 0.6), (0.0, 0.0, 0.6), (1.5, 0.0, 0.6)])
    keyframe(camera, "location", [(0.0, -9.0, 3.0), (0.0, -9.0, 3.0), (0.0, -7.0, 3.0)])
    keyframe(lamp.data, "energy", [1000.0, 250.0, 1000.0])
    frames = render_animation(scene, tmp_path)
    (x1, y1), (x2, y2), (x3, _) = (red_centroid(frames[f]) for f in (1, 2, 3))
    # The ball moves 1.5 units to the right between frames 1 and 2: about 9 pixels here.
    assert 6.0 < x2 - x1 < 12.0 and abs(y2 - y1) < 1.0, (x1, x2, y1, y2)
    # Frame 2's light has a quarter of the power: the ground is a quarter as bright (the
    # world adds the same ambient 0.05 x 0.6 in every frame).
    ground = (slice(HEIGHT - 6, HEIGHT), slice(0, 10))
    ambient = 0.05 * 0.6
    ratio = (frames[2][ground][..., 1].mean() - ambient) / (frames[1][ground][..., 1].mean()
                                                            - ambient)
    assert ratio == pytest.approx(0.25, rel=0.02)
    # Frame 3's camera is 2 units closer: the ball looks bigger.
    def size(image):
        return ((image[..., 0] > 0.05) & (image[..., 0] > 4.0 * image[..., 1])).sum()
    print(f"ANIMATION | ball moved {x2 - x1:.2f} px right, {y2 - y1:+.2f} px up | "
          f"ground at a quarter of the power: {ratio:.4f} | ball {size(frames[2])} px at "
          f"9 units, {size(frames[3])} px at 7")
    assert size(frames[3]) > 1.3 * size(frames[2])
    # Each frame is the still render of that frame, bit for bit.
    for frame in (1, 3):
        still = still_of_frame(scene, frame, tmp_path / f"still_{frame}.exr")
        np.testing.assert_array_equal(frames[frame], still, err_msg=f"frame {frame}")


def test_the_seed_is_mixed_with_the_frame(tmp_path):
    """A static scene with jittered samples: two frames differ (fresh jitter), the same
    frame twice is identical, and the exported seed depends on (seed, frame) alone."""
    scene, *_ = red_ball_scene(antialiasing="UNIFORM")
    scene.lumina.samples = 2
    frames = render_animation(scene, tmp_path)
    assert (frames[1] != frames[2]).any() and (frames[2] != frames[3]).any()
    again = still_of_frame(scene, 2, tmp_path / "again.exr")
    np.testing.assert_array_equal(again, frames[2])
    export = ensure_lumina().engine.export
    seeds = {}
    for seed in (0, 1):
        scene.lumina.seed = seed
        for frame in (1, 2, -3):
            scene.frame_set(frame)
            seeds[seed, frame] = export.export_settings(scene).seed
            assert export.export_settings(scene).seed == seeds[seed, frame]
    assert len(set(seeds.values())) == len(seeds)
    # The jitter differs from frame to frame by more than a shift: the difference of two
    # frames is noise along the edges, as large as that of two seeds.
    scene.frame_set(2)
    scene.lumina.seed = 5
    other_seed = render_to(scene, tmp_path / "seed5.exr")
    frame_change = np.abs(frames[2] - frames[1]).mean()
    seed_change = np.abs(other_seed - frames[2]).mean()
    print(f"ANIMATION | mean |frame 2 - frame 1| {frame_change:.2e}, mean |seed 5 - seed 0| "
          f"{seed_change:.2e}")
    assert 0.5 < frame_change / seed_change < 2.0


# --- memory over 50 frames -----------------------------------------------------------------

# Run in a fresh Python: a 50-frame animation of a moving ball (ADAPTIVE anti-aliasing, 8-bit
# PNGs), RSS read when each frame has been written (the render_write handler).
MEMORY_SCRIPT = """
import json, resource, sys
import bpy
from tests.support.cycles import fresh_scene, plane, scenes
scene = fresh_scene("LUMINA", 96, 72, world=(0.05, 0.05, 0.05))
scene.lumina.antialiasing = "ADAPTIVE"
plane("Ground", 30.0, scenes.diffuse_material("Ground", (0.6, 0.6, 0.6)))
bpy.ops.mesh.primitive_uv_sphere_add(radius=0.6, location=(-2.0, 0.0, 0.6))
ball = bpy.context.active_object
for frame, x in ((1, -2.0), (50, 2.0)):
    ball.location.x = x
    ball.keyframe_insert(data_path="location", frame=frame)
scenes.add_light("POINT", "Lamp", (0.0, -3.0, 5.0), 1000.0)
scenes.add_camera((0.0, -9.0, 3.0), (0.0, 0.0, 0.5), lens=35.0)
scene.frame_start, scene.frame_end = 1, 50
scene.render.image_settings.file_format = "PNG"
scene.render.filepath = sys.argv[1] + "/frame_####"
memory = {}

def rss_kib():
    for line in open("/proc/self/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1])

def measure(scene, *args):
    memory[str(scene.frame_current)] = {
        "peak_kib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, "rss_kib": rss_kib()}

bpy.app.handlers.render_write.append(measure)
bpy.ops.render.render(animation=True)
print(json.dumps(memory))
"""


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="reads /proc (Linux)")
def test_memory_stays_flat_over_50_frames(tmp_path):
    """Peak and current RSS after frame 5 and after frame 50 of a 50-frame animation, in a
    fresh Python (other tests would pollute the numbers)."""
    result = run_python(["-c", MEMORY_SCRIPT, str(tmp_path)], timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    memory = json.loads(result.stdout.strip().splitlines()[-1])
    peak5, peak50 = memory["5"]["peak_kib"], memory["50"]["peak_kib"]
    rss5, rss50 = memory["5"]["rss_kib"], memory["50"]["rss_kib"]
    print(f"MEMORY | 50 frames | peak RSS frame 5 {peak5 / 1024:.1f} MiB, frame 50 "
          f"{peak50 / 1024:.1f} MiB ({(peak50 / peak5 - 1) * 100:+.2f} %) | RSS frame 5 "
          f"{rss5 / 1024:.1f} MiB, frame 50 {rss50 / 1024:.1f} MiB "
          f"({(rss50 / rss5 - 1) * 100:+.2f} %)")
    assert len(list(tmp_path.glob("frame_*.png"))) == 50
    assert peak50 <= 1.03 * peak5 and rss50 <= 1.03 * rss5


# --- settings saved in the .blend ----------------------------------------------------------

SCENE_SETTINGS = {"max_depth": 3, "shadows": False, "seed": 11, "antialiasing": "UNIFORM",
                  "samples": 3, "fresnel": "EXACT", "min_throughput": 0.01,
                  "depth_near": 2.5}


def test_a_saved_blend_reopens_with_its_settings_and_renders_the_same(tmp_path):
    scene, ball, *_ = red_ball_scene()
    for name, value in SCENE_SETTINGS.items():
        setattr(scene.lumina, name, value)
    material = bpy.data.materials["Red"]
    material.lumina.source = "CUSTOM"
    material.lumina.diffuse_color = (0.1, 0.7, 0.2)
    material.lumina.mirror_color = (0.3, 0.3, 0.3)
    scene.view_layers[0].lumina.use_pass_samples = True
    scene.view_layers[0].use_pass_z = True
    before = render_layers(scene, tmp_path / "before.exr")
    path = tmp_path / "saved.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    scenes.reset_scene()
    ensure_lumina()
    assert bpy.context.scene.lumina.seed == 0  # a factory scene
    bpy.ops.wm.open_mainfile(filepath=str(path))
    ensure_lumina()
    scene = bpy.context.scene
    assert scene.render.engine == "LUMINA"
    for name, value in SCENE_SETTINGS.items():
        assert getattr(scene.lumina, name) == pytest.approx(value), name
    material = bpy.data.materials["Red"]
    assert material.lumina.source == "CUSTOM"
    assert tuple(material.lumina.diffuse_color) == pytest.approx((0.1, 0.7, 0.2))
    assert bpy.data.objects["Ball"].lumina.primitive == "SPHERE"
    assert scene.view_layers[0].lumina.use_pass_samples
    after = render_layers(scene, tmp_path / "after.exr")
    assert sorted(after) == sorted(before)
    for key in before:
        np.testing.assert_array_equal(after[key], before[key], err_msg=key)
    assert stats()["antialiasing"] == "UNIFORM"
