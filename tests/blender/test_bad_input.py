"""Bad input in real Blender (issue 7): each case renders through bpy.ops.render.render and
must finish, give an image without NaN or Inf, and tell the user one clear thing (a report
printed by Blender with C stdio, or Blender's own error). docs/stability.md lists them.
"""

import ctypes

import bpy
import numpy as np
import pytest

from tests.support import blender as blender_support
from tests.support.cycles import (
    assert_finite,
    diffuse_bsdf_material,
    ensure_lumina,
    fresh_scene,
    plane,
    render_linear,
    scenes,
    stats,
)
from tests.support.processes import run_python

blender_support.register_addon()






def render(scene, path, capfd):
    """F12 to a float EXR; (image (H, W, 4) top to bottom, Lumina's printed reports)."""
    capfd.readouterr()
    image = render_linear(scene, path, "LUMINA")
    ctypes.CDLL(None).fflush(None)  # Blender prints reports with C stdio
    printed = capfd.readouterr()
    lines = [line for line in (printed.out + printed.err).splitlines() if "Lumina:" in line]
    return image, lines


def check(image, shape=None):
    assert_finite(image)
    assert image[..., :3].min() >= 0.0
    if shape is not None:
        assert image.shape == shape
    assert not stats().get("cancelled", False)


def grey(name="Grey", value=0.8):
    return diffuse_bsdf_material(name, (value,) * 3)


def camera_above(height=6.0):
    return scenes.add_camera((0.0, -height, height * 0.6), (0.0, 0.0, 0.0))


def lit_ground():
    plane("Ground", 10.0, grey())
    scenes.add_light("SUN", "Sun", (0.0, 0.0, 5.0), 2.0)


def custom_material(name, **fields):
    material = bpy.data.materials.new(name)
    material.lumina.source = "CUSTOM"
    for key, value in fields.items():
        setattr(material.lumina, key, value)
    return material


def cube(name, material, size=1.0, location=(0.0, 0.0, 0.5)):
    bpy.ops.mesh.primitive_cube_add(size=size, location=location)
    obj = bpy.context.active_object
    obj.name = name
    obj.data.materials.append(material)
    return obj


# --- scenes with nothing (or nothing visible) --------------------------------------------

def test_empty_scene_renders_the_world(tmp_path, capfd):
    """Only a camera: the world colour everywhere, and a warning that nothing is there."""
    scene = fresh_scene("LUMINA", 32, 24, world=(0.2, 0.3, 0.4))
    camera_above()
    image, lines = render(scene, tmp_path / "empty.exr", capfd)
    check(image, (24, 32, 4))
    np.testing.assert_allclose(image[..., :3], np.broadcast_to((0.2, 0.3, 0.4), (24, 32, 3)),
                               atol=1e-6)
    print(f"\nBAD INPUT | empty scene | {lines}")




def test_empty_scene_says_so(tmp_path, capfd):
    scene = fresh_scene("LUMINA", 32, 24, world=(0.2, 0.3, 0.4))
    camera_above()
    image, lines = render(scene, tmp_path / "empty.exr", capfd)
    check(image, (24, 32, 4))
    assert len(lines) == 1 and "geometry" in lines[0]


def test_no_camera_is_a_clear_error_and_blender_goes_on(tmp_path):
    scene = fresh_scene("LUMINA", 32, 24)
    plane("Ground", 4.0)
    scene.render.filepath = str(tmp_path / "nocamera.exr")
    with pytest.raises(RuntimeError, match="no camera"):
        bpy.ops.render.render(write_still=True)
    with pytest.raises(ValueError, match="no active camera"):
        ensure_lumina().engine.export.export_scene(bpy.context.evaluated_depsgraph_get())
    camera_above()
    image = render_linear(scene, tmp_path / "camera.exr", "LUMINA")
    check(image, (24, 32, 4))




def test_no_lights_and_a_black_world_warns(tmp_path, capfd):
    scene = fresh_scene("LUMINA", 32, 24, world=(0.0, 0.0, 0.0))
    plane("Ground", 10.0, grey())
    camera_above()
    image, lines = render(scene, tmp_path / "dark.exr", capfd)
    check(image, (24, 32, 4))
    assert image[..., :3].max() == 0.0
    print(f"\nBAD INPUT | no lights, black world | {lines}")
    assert len(lines) == 1 and "light" in lines[0]


# --- bad geometry -------------------------------------------------------------------------

@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_vertices_are_dropped_and_reported(tmp_path, capfd, bad):
    scene = fresh_scene("LUMINA", 40, 30, world=(0.1, 0.1, 0.1))
    lit_ground()
    scenes.mesh_object("Bad", [(0, 0, 1), (1, 0, 1), (bad, 0.5, 1), (0, 1, 1.5)],
                       [(0, 1, 2), (0, 1, 3)], grey("Bad"))
    camera_above()
    image, lines = render(scene, tmp_path / "bad.exr", capfd)
    check(image, (30, 40, 4))
    assert image[15, 20, :3].max() > 0.1
    print(f"\nBAD INPUT | vertex {bad} | {lines}")
    assert len(lines) == 1 and "degenerate triangles" in lines[0]


def test_zero_area_and_duplicate_triangles(tmp_path, capfd):
    """Collinear and repeated-vertex triangles are dropped (reported); duplicate triangles
    (the same face twice) render like one."""
    scene = fresh_scene("LUMINA", 40, 30, world=(0.1, 0.1, 0.1))
    lit_ground()
    verts = [(0, 0, 1), (1, 0, 1), (2, 0, 1), (0, 0, 1.5), (0, 0, 1.5), (1, 1, 1.5),
             (-1, -1, 0.5), (0, -1, 0.5), (-1, 0, 0.5)]
    camera_above()
    scenes.mesh_object("Degenerate", verts[:6], [(0, 1, 2), (3, 4, 5)], grey("D"))
    once = scenes.mesh_object("Once", verts[6:], [(0, 1, 2)], grey("Once"))
    image_once, _ = render(scene, tmp_path / "once.exr", capfd)
    twice = scenes.mesh_object("Twice", verts[6:], [(0, 1, 2)], grey("Once"))
    image, lines = render(scene, tmp_path / "dup.exr", capfd)
    check(image, (30, 40, 4))
    assert once and twice
    print(f"\nBAD INPUT | zero-area and duplicate | {lines} | max diff "
          f"{np.abs(image - image_once).max():.3g}")
    np.testing.assert_allclose(image, image_once, atol=1e-6)
    assert len(lines) == 1 and "degenerate triangles" in lines[0]


@pytest.mark.parametrize("kind", ["mesh", "sphere"])
def test_object_scaled_to_zero(tmp_path, capfd, kind):
    scene = fresh_scene("LUMINA", 40, 30, world=(0.1, 0.1, 0.1))
    lit_ground()
    obj = cube("Flat", grey("Flat"), location=(0.0, 0.0, 1.0))
    if kind == "sphere":
        obj.lumina.primitive = "SPHERE"
    obj.scale = (0.0, 0.0, 0.0)
    camera_above()
    image, lines = render(scene, tmp_path / "zero.exr", capfd)
    check(image, (30, 40, 4))
    print(f"\nBAD INPUT | scale 0 {kind} | {lines}")
    assert len(lines) == 1
    assert ("degenerate" in lines[0]) if kind == "mesh" else ("zero scale" in lines[0])


# --- resolutions ----------------------------------------------------------------------------

@pytest.mark.parametrize("size", [(1, 1), (1, 4000), (4000, 1)])
def test_one_pixel_and_one_by_4000(tmp_path, capfd, size):
    """Blender's resolution is at least 4 px a side: 25 % of 4 x 4 is one pixel."""
    scene = fresh_scene("LUMINA", size[0] * 4, size[1] * 4, world=(0.1, 0.1, 0.1))
    scene.render.resolution_percentage = 25
    scene.lumina.antialiasing = "ADAPTIVE"  # the user default, with its edge detection
    lit_ground()
    cube("Box", grey("Box", 0.5))
    camera_above()
    image, lines = render(scene, tmp_path / "thin.exr", capfd)
    check(image, (size[1], size[0], 4))
    assert image[..., :3].max() > 0.0
    assert lines == []


def test_resolution_over_memory_is_a_clear_error_before_allocating(tmp_path, capfd,
                                                                   monkeypatch, lumina):
    """The machine's memory is made 1 GiB for the check: a 6000 x 4000 film (1.4 GiB) is
    refused before the film or the BVH exist, with a sentence naming the size and the
    limit; the same scene at 600 x 400 then renders."""
    film = lumina.engine.tracer.film
    monkeypatch.setattr(film, "physical_memory", lambda: 2 ** 30)
    built = []

    def no_bvh(*args, **kwargs):
        built.append(1)
        raise AssertionError("the BVH was built")

    monkeypatch.setattr(lumina.engine.tracer.bands, "Accelerator", no_bvh)
    scene = fresh_scene("LUMINA", 6000, 4000)
    lit_ground()
    camera_above()
    scene.render.image_settings.file_format = "PNG"
    scene.render.filepath = str(tmp_path / "huge.png")
    capfd.readouterr()
    try:
        bpy.ops.render.render(write_still=True)
    except RuntimeError:
        pass
    ctypes.CDLL(None).fflush(None)
    printed = capfd.readouterr()
    lines = [line for line in (printed.out + printed.err).splitlines() if "Lumina:" in line]
    print(f"\nBAD INPUT | over memory | {lines}")
    assert not built
    assert len(lines) == 1
    assert "6000 x 4000" in lines[0] and "1.0 GiB" in lines[0] and "internal" not in lines[0]
    monkeypatch.undo()
    scene.render.resolution_x, scene.render.resolution_y = 60, 40
    image = render_linear(scene, tmp_path / "small.exr", "LUMINA")
    check(image, (40, 60, 4))


# --- materials at their limits ------------------------------------------------------------

def glass_scene(make_material, world=(0.3, 0.3, 0.3)):
    scene = fresh_scene("LUMINA", 40, 30, world=world)
    lit_ground()
    cube("Glass", make_material())
    camera_above()
    return scene


def test_ior_at_its_minimum(tmp_path, capfd):
    scene = glass_scene(lambda: custom_material("Thin", transmission=True, ior=0.0))
    assert bpy.data.materials["Thin"].lumina.ior == pytest.approx(1e-3)  # clamped
    image, lines = render(scene, tmp_path / "ior.exr", capfd)
    check(image, (30, 40, 4))
    assert image[15, 20, :3].max() > 0.0
    assert lines == []




def test_absorption_colour_zero_is_an_opaque_medium(tmp_path, capfd):
    """Nothing gets through: the cube shows only its Fresnel reflection of the (uniform)
    world, R ~ 0.04..0.1 of it, never NaN from log(0). (This caught CUSTOM glass keeping
    its default 0.8 diffuse colour: 0.855 of the world showed; glass has no diffuse term
    now.)"""
    scene = glass_scene(lambda: custom_material("Ink", transmission=True, ior=1.5,
                                                absorption_color=(0.0, 0.0, 0.0)),
                        world=(1.0, 1.0, 1.0))
    scene.lumina.fresnel = "EXACT"
    image, lines = render(scene, tmp_path / "ink.exr", capfd)
    check(image, (30, 40, 4))
    centre = image[15, 20, :3]
    print(f"\nBAD INPUT | absorption 0 | centre {centre}")
    assert 0.02 < centre.max() < 0.3
    assert lines == []


def test_light_inside_a_closed_mesh(tmp_path, capfd):
    """A point light inside a closed cube: the ground outside stays dark (ambient only)."""
    scene = fresh_scene("LUMINA", 40, 30, world=(0.0, 0.0, 0.0))
    plane("Ground", 10.0, grey())
    cube("Lamp House", grey("House"), size=1.0, location=(0.0, 0.0, 0.6))
    scenes.add_light("POINT", "Lamp", (0.0, 0.0, 0.6), 1000.0)
    camera_above()
    image, lines = render(scene, tmp_path / "house.exr", capfd)
    check(image, (30, 40, 4))
    assert image[..., :3].max() == 0.0
    assert lines == []


def test_camera_inside_a_glass_object(tmp_path, capfd):
    scene = fresh_scene("LUMINA", 40, 30, world=(0.3, 0.3, 0.3))
    lit_ground()
    cube("Room", custom_material("Glass", transmission=True, ior=1.5), size=30.0,
         location=(0.0, 0.0, 0.0))
    scenes.add_camera((0.0, -3.0, 2.0), (0.0, 0.0, 0.0))
    image, lines = render(scene, tmp_path / "inside.exr", capfd)
    check(image, (30, 40, 4))
    assert image[..., :3].max() > 0.0
    assert lines == []


def test_overlapping_coplanar_faces_are_deterministic(tmp_path, capfd):
    scene = fresh_scene("LUMINA", 40, 30, world=(0.1, 0.1, 0.1))
    lit_ground()
    plane("Red", 6.0, diffuse_bsdf_material("Red", (0.9, 0.1, 0.1)))
    plane("Blue", 6.0, diffuse_bsdf_material("Blue", (0.1, 0.1, 0.9)),
          location=(1.0, 0.5, 0.0))
    camera_above()
    first, _ = render(scene, tmp_path / "a.exr", capfd)
    second, lines = render(scene, tmp_path / "b.exr", capfd)
    check(second, (30, 40, 4))
    np.testing.assert_array_equal(first, second)
    assert lines == []


def test_open_mesh_as_glass(tmp_path, capfd):
    """A cube without its top face, as glass: rays leave through the hole."""
    scene = fresh_scene("LUMINA", 40, 30, world=(0.3, 0.3, 0.3))
    lit_ground()
    camera_above()
    obj = cube("Open", custom_material("Glass", transmission=True, ior=1.5))
    mesh = obj.data
    import bmesh
    bm = bmesh.new()
    bm.from_mesh(mesh)
    top = [f for f in bm.faces if f.normal.z > 0.9]
    bmesh.ops.delete(bm, geom=top, context="FACES_ONLY")
    bm.to_mesh(mesh)
    bm.free()
    assert len(mesh.polygons) == 5
    image, lines = render(scene, tmp_path / "open.exr", capfd)
    check(image, (30, 40, 4))
    assert lines == []


# --- Esc at each stage ----------------------------------------------------------------------

def escape_at(lumina, monkeypatch, stage):
    """Simulate Esc (RenderEngine.test_break is RNA and cannot be patched) by wrapping
    BandRenderer.run's should_stop: pressed during export or the BVH build, it is seen at
    the first poll; in the first pass after one band; in the refinement after the last
    band of the first pass."""
    bands = lumina.engine.tracer.bands
    original = bands.BandRenderer.run
    seen = {}

    def run(self, on_band=None, should_stop=None):
        seen["renderer"] = self
        def stop():
            if stage in ("export", "bvh"):
                return True
            if stage == "first pass":
                return self.finished_bands >= 1
            if stage == "never":
                return False
            return self.finished_bands > len(self.bands)

        return original(self, on_band=on_band, should_stop=stop)

    monkeypatch.setattr(bands.BandRenderer, "run", run)
    return seen



ESC_SCRIPT = """
import sys
from tests.support.blender import latest_render_stats
from tests.support.cycles import ensure_lumina, fresh_scene, render_linear
import tests.blender.test_bad_input as T
addon = ensure_lumina()
bands = addon.engine.tracer.bands
run = bands.BandRenderer.run
bands.BandRenderer.run = lambda self, on_band=None, should_stop=None: run(
    self, on_band=on_band, should_stop=lambda: True)
scene = fresh_scene("LUMINA", 40, 30)
T.lit_ground()
T.camera_above()
image = render_linear(scene, {path!r}, "LUMINA")
stats = latest_render_stats()
assert stats["cancelled"] is True
print("ESC OK", image.shape)
"""


@pytest.mark.parametrize("stage", ["export", "bvh"])
def test_escape_before_the_first_band(tmp_path, stage):
    script = ESC_SCRIPT.format(path=str(tmp_path / "esc.exr"))
    done = run_python(["-c", script], timeout=120)
    print(f"\nBAD INPUT | Esc at {stage} | return code {done.returncode}")
    assert done.returncode == 0 and "ESC OK" in done.stdout


@pytest.mark.parametrize("stage", ["first pass", "refinement"])
def test_escape_at_each_stage(tmp_path, capfd, monkeypatch, lumina, stage):
    scene = fresh_scene("LUMINA", 400, 300, world=(0.1, 0.1, 0.1))
    scene.lumina.antialiasing = "ADAPTIVE"
    scene.lumina.threads = 1
    lit_ground()
    cube("Box", grey("Box", 0.5))
    # Edges enough for several refinement items: each worker holds two items, so with
    # only two both can be written before the cancel reaches it (and none is dropped).
    for i in range(25):
        cube(f"Small {i}", grey("Box", 0.5), 0.3, (i % 5 - 2.0, i // 5 - 2.0, 1.2))
    camera_above()
    seen = escape_at(lumina, monkeypatch, stage)
    image, lines = render(scene, tmp_path / "esc.exr", capfd)
    renderer = seen["renderer"]
    assert_finite(image)
    assert stats()["cancelled"] is True
    assert lines == []
    if stage in ("export", "bvh"):
        assert renderer.finished_bands == 0
    elif stage == "first pass":
        assert 1 <= renderer.finished_bands < len(renderer.bands)
    else:
        assert len(renderer.bands) < renderer.finished_bands
    # A normal render afterwards completes, with more items than the cancelled one wrote.
    monkeypatch.undo()
    after = escape_at(lumina, monkeypatch, "never")
    image = render_linear(scene, tmp_path / "after.exr", "LUMINA")
    check(image, (300, 400, 4))
    full = after["renderer"]
    assert full.finished_bands == full.work_items
    assert renderer.finished_bands < full.work_items
    if stage == "refinement":
        assert full.work_items - len(full.bands) >= 3
