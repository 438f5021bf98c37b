"""Image sequences at the render's frame: a 3-frame PNG sequence (one colour per frame)
written by the test, on an Emission tile, rendered by Lumina at several scene frames and
against Cycles. Blender 5.0 in the background does not update image_user.frame_current
on scene.frame_set (it stays 0, and image.pixels of the sequence are empty), so the frame
is computed as BKE_image_user_frame_get does (engine/export/sequences.py) and its file is
read into a temporary BlendData; bpy.data gains no image."""

import bpy
import numpy as np

from engine.export import sequences
from tests.support import shader_graphs as graphs
from tests.support.cycles import ensure_lumina, fresh_scene, render_linear, scenes, set_cycles

COLOURS = [(1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)]


def write_sequence(folder):
    """frame_0001.png .. frame_0003.png, each one flat colour (8-bit sRGB)."""
    for number, colour in enumerate(COLOURS, start=1):
        image = bpy.data.images.new(f"write {number}", 4, 4)
        image.pixels.foreach_set(np.tile(np.array([*colour, 1.0], np.float32), 16))
        image.filepath_raw = str(folder / f"frame_{number:04d}.png")
        image.file_format = "PNG"
        image.save()
        bpy.data.images.remove(image)
    return str(folder / "frame_0001.png")


def sequence_scene(tmp_path, engine="LUMINA", **user):
    scene = fresh_scene(engine)
    image = bpy.data.images.load(write_sequence(tmp_path))
    image.source = "SEQUENCE"
    holder = {}

    def build(tree, a, b, uv):
        texture = graphs.node(tree, "ShaderNodeTexImage", image=image)
        texture.image_user.frame_duration = 3
        for key, value in user.items():
            setattr(texture.image_user, key, value)
        holder["user"] = texture.image_user
        graphs.link(tree, uv, texture.inputs["Vector"])
        return texture.outputs["Color"]
    graphs.tile_grid([graphs.emission_material("sequence", build)], 1, pixels=8)
    set_cycles(scene, samples=1)
    return scene, image, holder["user"]


def centre(scene, tmp_path, engine, frame):
    scene.frame_set(frame)
    pixels = render_linear(scene, tmp_path / f"{engine}_{frame}.exr", engine)
    return pixels[pixels.shape[0] // 2, pixels.shape[1] // 2, :3]


def test_frame_numbers_as_blender():
    """BKE_image_user_frame_get: start 1, duration 3; clamped, cyclic, offset."""
    frame = sequences.sequence_frame
    assert [frame(f, 1, 3, 0, False) for f in (-1, 0, 1, 2, 3, 4, 9)] == [0, 0, 1, 2, 3, 3, 3]
    assert [frame(f, 1, 3, 0, True) for f in (-1, 0, 1, 3, 4, 5, 7)] == [2, 3, 1, 3, 1, 2, 1]
    assert [frame(f, 5, 3, 10, False) for f in (5, 6, 20)] == [11, 12, 13]
    assert frame(7, 1, 0, 4, False) == 0
    assert sequences.sequence_path("/a/b12/shot_v2.0040.png", 7) == "/a/b12/shot_v2.0007.png"
    assert sequences.sequence_path("/a/f99.exr", 123) == "/a/f123.exr"
    assert sequences.sequence_path("/a/plain.png", 3) == "/a/plain.png"


def test_sequence_renders_the_frame_of_the_render(tmp_path, export_reports):
    scene, image, user = sequence_scene(tmp_path)
    images = ensure_lumina().engine.export.images  # the add-on's own module
    before = {i.name for i in bpy.data.images if i.type == "IMAGE"}
    reads = images.TEXTURES.reads
    for frame, expected in ((2, COLOURS[1]), (3, COLOURS[2]), (1, COLOURS[0]),
                            (7, COLOURS[2])):  # past the duration: the last frame, clamped
        np.testing.assert_allclose(centre(scene, tmp_path, "LUMINA", frame), expected,
                                   atol=1e-4, err_msg=f"scene frame {frame}")
    assert images.TEXTURES.reads - reads == 3  # frame 7 reads frame 3's file: reused
    centre(scene, tmp_path, "LUMINA", 2)
    assert images.TEXTURES.reads - reads == 3  # an unchanged frame's file: its Texture kept
    assert {i.name for i in bpy.data.images if i.type == "IMAGE"} == before  # none added
    assert not [w for r in export_reports for w in r.warnings]
    user.use_cyclic, user.frame_offset = True, 1
    np.testing.assert_allclose(centre(scene, tmp_path, "LUMINA", 4), COLOURS[1], atol=1e-4)


def test_sequence_matches_cycles(tmp_path):
    scene, _, _ = sequence_scene(tmp_path, frame_start=3)
    for frame in (3, 4):
        lumina = centre(scene, tmp_path, "LUMINA", frame)
        cycles = centre(scene, tmp_path, "CYCLES", frame)
        np.testing.assert_allclose(lumina, cycles, atol=1e-4)
        np.testing.assert_allclose(lumina, COLOURS[frame - 3], atol=1e-4)


def test_missing_frame_is_magenta_with_a_warning(tmp_path, export_reports):
    scene, _, user = sequence_scene(tmp_path)
    user.frame_duration = 5
    np.testing.assert_allclose(centre(scene, tmp_path, "LUMINA", 5), (1.0, 0.0, 1.0),
                               atol=1e-4)
    warnings = [w for r in export_reports for w in r.warnings]
    assert any("no file for frame 5" in w and "frame_0005.png" in w for w in warnings), \
        warnings


def sequence_colour(data, name):
    """The colour the material `name`'s program samples at the middle of its texture."""
    program = data.materials.programs[data.materials.names.index(name)]
    colour, _ = program.textures[0].sample(np.array([[0.5], [0.5]], np.float32))
    return colour[:, 0]


def test_the_viewport_reads_a_sequence_material_again_on_a_frame_change(tmp_path):
    """The viewport's ExportCache keys a material that samples an image sequence on the
    frame: view_update on a frame change (here from frame_change_post, whose
    depsgraph.updates list nothing, as a frame change without Auto Refresh) reads that
    material again at the new frame, and only that one; the same frame reads nothing."""
    scene, _, _ = sequence_scene(tmp_path)
    bpy.ops.mesh.primitive_plane_add(size=1.0, location=(3.0, 0.0, 0.0))
    bpy.context.active_object.data.materials.append(scenes.diffuse_material("plain", (0.5,) * 3))
    export = ensure_lumina().engine.export
    scene.frame_set(1)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    camera = export.camera.export_camera(scene, depsgraph)
    cache = export.ExportCache()
    synced = [cache.sync(depsgraph, camera)]
    np.testing.assert_allclose(sequence_colour(synced[0], "sequence"), COLOURS[0], atol=1e-4)
    reads = cache.material_reads

    def view_update(scene, depsgraph):
        synced.append(cache.sync(depsgraph, camera, list(depsgraph.updates)))
    bpy.app.handlers.frame_change_post.append(view_update)
    try:
        for frame, expected in ((2, COLOURS[1]), (3, COLOURS[2])):
            scene.frame_set(frame)
            np.testing.assert_allclose(sequence_colour(synced[-1], "sequence"), expected,
                                       atol=1e-4, err_msg=f"frame {frame}")
        assert cache.material_reads == reads + 2  # the sequence's material, not "plain"
        scene.frame_set(3)
        assert cache.material_reads == reads + 2
    finally:
        bpy.app.handlers.frame_change_post.remove(view_update)
