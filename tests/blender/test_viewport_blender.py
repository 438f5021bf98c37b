"""The viewport in real Blender (the bpy module, background mode): the partial re-export
(the ExportCache of engine/export/viewport_cache.py) driven by real depsgraph updates, the
viewport camera read from real SpaceView3D / RegionView3D structs, the drawing path in an
offscreen GPU context, and material preview thumbnails.

A background Blender has no 3D viewport that redraws, so view_update / view_draw are not
called by Blender here: the tests call what they call (ExportCache.sync inside a
depsgraph_update_post handler, which sees the same depsgraph.updates a viewport's
view_update gets; ViewportState.update / draw with the real region structs of the startup
screen). What cannot run headless is listed in docs/viewport.md.
"""

import math
import time
import types

import bpy
import numpy as np
import pytest

from tests.support.cycles import ensure_lumina, linear_colour_management, scenes


def export_module():
    return ensure_lumina().engine.export


@pytest.fixture
def mesh_reads(monkeypatch):
    """Counts calls of the one function that reads a mesh's arrays (read_mesh_triangles)."""
    export = export_module()
    calls = []
    original = export.meshes.read_mesh_triangles

    def counted(mesh):
        calls.append(mesh.name)
        return original(mesh)

    monkeypatch.setattr(export.meshes, "read_mesh_triangles", counted)
    monkeypatch.setattr(export.viewport_cache, "read_mesh_triangles", counted)
    return calls


class ViewportUpdates:
    """Feeds every depsgraph update to an ExportCache as view_update would (the handler's
    depsgraph.updates are what a viewport's view_update receives)."""

    def __init__(self, camera):
        self.cache = export_module().ExportCache()
        self.camera = camera
        self.depsgraph = bpy.context.evaluated_depsgraph_get()
        self.data = self.cache.sync(self.depsgraph, camera)
        self.syncs = 0
        bpy.app.handlers.depsgraph_update_post.append(self.handler)

    def handler(self, scene, depsgraph):
        self.data = self.cache.sync(depsgraph, self.camera, depsgraph.updates)
        self.syncs += 1

    def step(self, change):
        """Apply a change, let the depsgraph evaluate it; the cache's new SceneData."""
        before = self.syncs
        change()
        self.depsgraph.update()
        assert self.syncs == before + 1 or change is None
        return self.data

    def close(self):
        bpy.app.handlers.depsgraph_update_post.remove(self.handler)


@pytest.fixture
def viewport_updates():
    made = []

    def make():
        scene = bpy.context.scene
        camera = export_module().camera.export_camera(scene, bpy.context.evaluated_depsgraph_get())
        made.append(ViewportUpdates(camera))
        return made[-1]

    yield make
    for v in made:
        v.close()


def showcase_with_boxes(count=6):
    """The showcase (15 mesh instances, spheres, lights) plus `count` separate boxes."""
    scenes.build_showcase(64, 36)
    material = scenes.diffuse_material("Boxes", (0.6, 0.3, 0.3))
    for i in range(count):
        bpy.ops.mesh.primitive_cube_add(size=0.4, location=(-4.0 + 1.2 * i, -4.0, 0.2))
        bpy.context.active_object.name = f"Block.{i}"
        bpy.context.active_object.data.materials.append(material)
    bpy.context.view_layer.update()


def assert_same_as_a_full_export(data, reads=None):
    """The cache's SceneData equals what export_scene reads from scratch (whose own mesh
    reads are taken back off the `reads` count)."""
    counted = None if reads is None else len(reads)
    fresh = export_module().export_scene(bpy.context.evaluated_depsgraph_get())
    if reads is not None:
        del reads[counted:]
    np.testing.assert_array_equal(data.vertices, fresh.vertices)
    np.testing.assert_array_equal(data.faces, fresh.faces)
    np.testing.assert_array_equal(data.face_material, fresh.face_material)
    if fresh.corner_normals is None:
        assert data.corner_normals is None
    else:
        np.testing.assert_array_equal(data.corner_normals, fresh.corner_normals)
    np.testing.assert_array_equal(data.materials.table, fresh.materials.table)
    np.testing.assert_array_equal(data.lights.position, fresh.lights.position)
    np.testing.assert_array_equal(data.lights.intensity, fresh.lights.intensity)
    np.testing.assert_array_equal(data.spheres.object_to_world, fresh.spheres.object_to_world)
    np.testing.assert_array_equal(data.world_color, fresh.world_color)
    assert data.object_names == fresh.object_names


def same_geometry(a, b):
    """The geometry arrays of two SceneData are the same memory (the BVH is kept)."""
    from engine.tracer.progressive import geometry_key
    return geometry_key(a) == geometry_key(b)


def test_first_sync_reads_each_distinct_mesh_once(viewport_updates, mesh_reads):
    showcase_with_boxes()
    updates = viewport_updates()
    # Ground, Suzanne, Box, Triangle (shared by two objects), Pillar (two instances),
    # Prism and six blocks; the analytic spheres read no mesh.
    assert len(mesh_reads) == 12 == updates.cache.mesh_reads
    assert_same_as_a_full_export(updates.data)


def test_moving_one_of_many_objects_reads_no_mesh(viewport_updates, mesh_reads):
    showcase_with_boxes()
    updates = viewport_updates()
    first = updates.data
    mesh_reads.clear()
    data = updates.step(lambda: setattr(bpy.data.objects["Block.3"], "location",
                                        (0.5, -3.0, 1.5)))
    assert mesh_reads == []
    assert not same_geometry(data, first)  # re-placed: the BVH must be rebuilt
    assert_same_as_a_full_export(data, mesh_reads)
    # A collection instance moved (two pillars from one mesh): still no read.
    data = updates.step(lambda: setattr(bpy.data.objects["Pillars.0"], "location",
                                        (-4.0, 3.0, 0.0)))
    assert mesh_reads == []
    assert_same_as_a_full_export(data, mesh_reads)


def test_editing_one_mesh_reads_that_mesh_only(viewport_updates, mesh_reads):
    showcase_with_boxes()
    updates = viewport_updates()
    mesh_reads.clear()

    def edit(name):
        mesh = bpy.data.objects[name].data
        mesh.vertices[0].co.z += 0.3
        mesh.update()

    data = updates.step(lambda: edit("Block.2"))
    assert mesh_reads == ["Cube.002"] or len(mesh_reads) == 1
    assert_same_as_a_full_export(data, mesh_reads)
    # One mesh shared by two objects: read once for both.
    mesh_reads.clear()
    data = updates.step(lambda: edit("Triangle"))
    assert len(mesh_reads) == 1
    assert_same_as_a_full_export(data, mesh_reads)
    # A modifier's setting (Suzanne's subdivision) changes the evaluated mesh only.
    mesh_reads.clear()
    data = updates.step(lambda: setattr(bpy.data.objects["Suzanne"].modifiers["Subdivision"],
                                        "levels", 1))
    assert len(mesh_reads) == 1
    assert_same_as_a_full_export(data, mesh_reads)


def test_a_camera_move_re_exports_nothing(viewport_updates, mesh_reads):
    showcase_with_boxes()
    updates = viewport_updates()
    first = updates.data
    reads, materials = updates.cache.mesh_reads, updates.cache.material_reads
    mesh_reads.clear()
    data = updates.step(lambda: setattr(bpy.data.objects["Camera"], "location",
                                        (1.0, -9.0, 4.0)))
    assert updates.cache.last_changes.nothing
    assert mesh_reads == [] and updates.cache.mesh_reads == reads
    assert updates.cache.material_reads == materials
    assert same_geometry(data, first) and data.materials is first.materials
    assert data.lights is first.lights


def test_a_material_change_reads_that_material_and_keeps_the_geometry(viewport_updates,
                                                                       mesh_reads):
    showcase_with_boxes()
    updates = viewport_updates()
    first = updates.data
    reads = updates.cache.material_reads
    mesh_reads.clear()

    def recolour():
        bsdf = bpy.data.materials["Box"].node_tree.nodes["Principled BSDF"]
        bsdf.inputs["Base Color"].default_value = (0.9, 0.1, 0.1, 1.0)

    data = updates.step(recolour)
    assert mesh_reads == []
    assert updates.cache.material_reads == reads + 1
    assert same_geometry(data, first)
    np.testing.assert_array_equal(data.face_material, first.face_material)
    row = data.materials.names.index("Box")
    assert data.materials.diffuse[row, 0] > 0.8 > first.materials.diffuse[row, 0]
    assert_same_as_a_full_export(data, mesh_reads)


def test_lights_world_and_visibility_read_no_mesh(viewport_updates, mesh_reads):
    showcase_with_boxes()
    updates = viewport_updates()
    first = updates.data
    mesh_reads.clear()
    light = next(o for o in bpy.data.objects if o.type == "LIGHT" and o.data.type == "POINT")
    data = updates.step(lambda: setattr(light.data, "energy", light.data.energy * 2.0))
    assert same_geometry(data, first)
    assert_same_as_a_full_export(data, mesh_reads)
    data = updates.step(lambda: setattr(light, "location", (0.0, 0.0, 6.0)))
    assert same_geometry(data, first)
    assert_same_as_a_full_export(data, mesh_reads)
    data = updates.step(lambda: scenes.set_world_color(bpy.context.scene, (0.2, 0.1, 0.0)))
    assert same_geometry(data, first)
    np.testing.assert_allclose(data.world_color, (0.2, 0.1, 0.0), rtol=1e-6)
    assert mesh_reads == []
    block = bpy.data.objects["Block.1"]
    data = updates.step(lambda: block.hide_set(True))
    assert "Block.1" not in data.object_names and not same_geometry(data, first)
    assert mesh_reads == []
    # Shown again, Blender evaluates the object anew (a geometry update): its mesh only.
    data = updates.step(lambda: block.hide_set(False))
    assert "Block.1" in data.object_names
    assert len(mesh_reads) <= 1
    assert_same_as_a_full_export(data, mesh_reads)


def test_added_and_removed_objects(viewport_updates, mesh_reads):
    showcase_with_boxes()
    updates = viewport_updates()
    mesh_reads.clear()
    data = updates.step(lambda: bpy.ops.mesh.primitive_ico_sphere_add(location=(3, 3, 1)))
    assert len(mesh_reads) == 1 and "Icosphere" in data.object_names
    assert_same_as_a_full_export(data, mesh_reads)
    mesh_reads.clear()
    data = updates.step(lambda: bpy.data.objects.remove(bpy.data.objects["Block.4"]))
    assert mesh_reads == [] and "Block.4" not in data.object_names
    assert_same_as_a_full_export(data, mesh_reads)
    assert len(updates.cache.meshes) == 12  # the removed block's arrays are let go


def test_text_objects_keep_their_tessellation(viewport_updates, mesh_reads):
    """Text (like curves, surfaces, metaballs) reaches the depsgraph twice, as its curve
    object and as a MESH instance of its evaluated geometry: exported once, from the mesh;
    a move re-uses the kept arrays, an edit of the text reads it again."""
    scenes.build_showcase(64, 36)
    bpy.ops.object.text_add(location=(0.0, -3.0, 0.5))
    bpy.context.view_layer.update()
    depsgraph = bpy.context.evaluated_depsgraph_get()
    text_mesh = bpy.data.objects["Text"].evaluated_get(depsgraph).to_mesh()
    text_triangles = len(text_mesh.loop_triangles)
    bpy.data.objects["Text"].evaluated_get(depsgraph).to_mesh_clear()
    fresh = export_module().export_scene(depsgraph)
    text_id = fresh.object_names.index("Text")
    assert fresh.object_names.count("Text") == 1
    # Once, less the glyphs' few zero-area triangles (exported twice it was 2x).
    assert 0.9 * text_triangles < int((fresh.face_object == text_id).sum()) <= text_triangles
    updates = viewport_updates()
    mesh_reads.clear()
    text = bpy.data.objects["Text"]
    data = updates.step(lambda: setattr(text, "location", (0.5, -3.0, 0.5)))
    assert mesh_reads == []
    assert_same_as_a_full_export(data, mesh_reads)
    data = updates.step(lambda: setattr(text.data, "body", "Lumina"))
    assert len(mesh_reads) == 1
    assert_same_as_a_full_export(data, mesh_reads)


def test_hide_render_hides_a_text_and_the_instances_of_a_hidden_instancer():
    """A text's geometry is an instance of the text object: hidden with it. A collection
    instancer hidden from render hides its instances; its hidden source still shows
    through a visible instancer."""
    scenes.build_showcase(64, 36)
    bpy.ops.object.text_add(location=(0.0, -3.0, 0.5))
    bpy.data.objects["Text"].hide_render = True
    bpy.data.objects["Pillars.0"].hide_render = True
    bpy.context.view_layer.update()
    data = export_module().export_scene(bpy.context.evaluated_depsgraph_get())
    assert "Text" not in data.object_names
    assert data.object_names.count("Pillar") == 1  # Pillars.1's instance only


# --- the viewport camera from real region structs -----------------------------------------

def view3d():
    """The startup screen's 3D viewport: (SpaceView3D, RegionView3D, its WINDOW region).
    A factory reset frees them: call this after scenes.reset_scene()."""
    for screen in bpy.data.screens:
        for area in screen.areas:
            if area.type == "VIEW_3D":
                region = next(r for r in area.regions if r.type == "WINDOW")
                return area.spaces[0], area.spaces[0].region_3d, region
    pytest.skip("this Blender has no 3D viewport in its startup screens")


def region_size():
    region = view3d()[2]
    return region.width, region.height


def small_scene(width, height):
    scene = scenes.reset_scene()
    ensure_lumina()
    scene = bpy.context.scene
    scene.render.engine = "LUMINA"
    scene.render.resolution_x, scene.render.resolution_y = width, height
    scene.render.resolution_percentage = 100
    linear_colour_management(scene)
    scenes.set_world_color(scene, (0.05, 0.05, 0.08))
    scene.lumina.antialiasing = "ADAPTIVE"
    scene.lumina.samples = 2
    ground = scenes.diffuse_material("Ground", (0.6, 0.6, 0.6))
    scenes.mesh_object("Ground", [(-5, -5, 0), (5, -5, 0), (5, 5, 0), (-5, 5, 0)],
                       [(0, 1, 2, 3)], ground)
    bpy.ops.mesh.primitive_cube_add(size=1.0, location=(0.0, 0.0, 0.5))
    bpy.context.active_object.data.materials.append(
        scenes.diffuse_material("Red", (0.8, 0.1, 0.1)))
    scenes.add_light("POINT", "Lamp", (2.0, -2.0, 4.0), 800.0)
    scenes.add_camera((4.0, -5.0, 3.0), (0.0, 0.0, 0.4), lens=35.0)
    return scene


def unit_zoom():
    """The view_camera_zoom at which a camera view shows exactly the camera's frame."""
    return 50.0 * (2.0 - math.sqrt(2.0))


def test_camera_view_from_real_region_structs_is_the_f12_camera():
    scene = small_scene(*region_size())  # a factory reset: structs read after it
    space, region_3d, region = view3d()
    depsgraph = bpy.context.evaluated_depsgraph_get()
    export = export_module()
    region_3d.view_perspective = "CAMERA"
    region_3d.view_camera_zoom = unit_zoom()
    region_3d.view_camera_offset = (0.0, 0.0)
    view = export_module().export_view_camera(depsgraph, space, region_3d,
                                                       region.width, region.height)
    f12 = export.camera.export_camera(scene, depsgraph)
    np.testing.assert_array_equal(view.cam_to_world, f12.cam_to_world)
    # view_camera_zoom is stored as float32: the zoom factor is 1 to about 1e-7.
    np.testing.assert_allclose(np.ravel([view.plane_min, view.plane_max]),
                               np.ravel([f12.plane_min, f12.plane_max]), rtol=1e-6)
    assert (view.clip_start, view.clip_end) == (f12.clip_start, f12.clip_end)
    # Zoomed out and offset, as the viewport frames the camera.
    region_3d.view_camera_zoom = 0.0
    region_3d.view_camera_offset = (0.1, -0.05)
    framed = export_module().export_view_camera(depsgraph, space, region_3d, region.width,
                                       region.height)
    width = f12.plane_max[0] - f12.plane_min[0]
    assert framed.plane_max[0] - framed.plane_min[0] == pytest.approx(2.0 * width)
    centre = (framed.plane_min[0] + framed.plane_max[0]) / 2.0
    assert centre == pytest.approx(2.0 * 0.1 * width, rel=1e-5)


def test_free_views_read_the_view_and_window_matrices():
    small_scene(64, 48)
    space, region_3d, region = view3d()
    depsgraph = bpy.context.evaluated_depsgraph_get()
    from engine.tracer.camera import window_camera
    for perspective in ("PERSP", "ORTHO"):
        region_3d.view_perspective = perspective
        view = export_module().export_view_camera(depsgraph, space, region_3d, 64, 48)
        clip = ((space.clip_start, space.clip_end) if region_3d.is_perspective
                else (-space.clip_end / 2.0, space.clip_end / 2.0))
        expected = window_camera(np.array(region_3d.view_matrix),
                                 np.array(region_3d.window_matrix), 64, 48, clip=clip)
        np.testing.assert_array_equal(view.cam_to_world, expected.cam_to_world)
        assert view.plane_min == expected.plane_min and view.clip_start == clip[0]
    region_3d.view_perspective = "PERSP"


# --- view_update / view_draw's work, and the drawing path ---------------------------------

class EngineCalls:
    """What ViewportState asks of its RenderEngine (a RenderEngine cannot be made from
    Python: bpy_struct.__new__ needs Blender's own pointer), recorded."""

    def __init__(self):
        self.reports = []
        self.bound = 0
        self.stats = []

    def report(self, level, message):
        self.reports.append((level, message))

    def bind_display_space_shader(self, scene):
        self.bound += 1

    def unbind_display_space_shader(self):
        self.bound -= 1

    def update_stats(self, stats, info):
        self.stats.append(info)


def gpu_module():
    """Blender's gpu module with a GPU context, or a skip saying why there is none. Background
    Blender creates its GPU context lazily; a 4 x 4 Workbench render asks for one (EGL,
    here Mesa's llvmpipe)."""
    try:
        import gpu
        gpu.types.GPUOffScreen(4, 4).free()
        return gpu
    except SystemError:
        pass
    scene = bpy.data.scenes.new("lumina gpu probe")
    camera = bpy.data.objects.new("lumina gpu probe", bpy.data.cameras.new("probe"))
    try:
        scene.collection.objects.link(camera)
        scene.camera = camera
        scene.render.engine = "BLENDER_WORKBENCH"
        scene.render.resolution_x = scene.render.resolution_y = 4
        bpy.ops.render.render(scene=scene.name)
        import gpu
        gpu.types.GPUOffScreen(4, 4).free()
        return gpu
    except (SystemError, RuntimeError) as error:
        pytest.skip(f"no GPU context in this background Blender ({error}): the drawing "
                    "path is not tested here")
    finally:
        data = camera.data
        bpy.data.objects.remove(camera)
        bpy.data.cameras.remove(data)
        bpy.data.scenes.remove(scene)


def drawn_offscreen(gpu, width, height, projection, draw):
    """draw() into a cleared RGBA32F offscreen of width x height under `projection` (a
    mathutils Matrix); (what draw returned, the pixels read back (h, w, 4))."""
    offscreen = gpu.types.GPUOffScreen(width, height, format="RGBA32F")
    try:
        with offscreen.bind():
            framebuffer = gpu.state.active_framebuffer_get()
            framebuffer.clear(color=(0.0, 0.0, 0.0, 0.0))
            with gpu.matrix.push_pop(), gpu.matrix.push_pop_projection():
                gpu.matrix.load_identity()
                gpu.matrix.load_projection_matrix(projection)
                result = draw()
            pixels = framebuffer.read_color(0, 0, width, height, 4, 0, "FLOAT")
            return result, np.array(pixels.to_list(), np.float32).reshape(height, width, 4)
    finally:
        offscreen.free()


def gpu_draws(gpu):
    """Whether a draw call reaches an offscreen here: a quad of one colour drawn and read
    back. bpy 4.2.0's background GPU context on Mesa's llvmpipe (EGL) clears and reads
    framebuffers but draws nothing (it prints EGL_BAD_MATCH); bpy 5.0.1's draws."""
    from gpu_extras.batch import batch_for_shader
    from mathutils import Matrix

    shader = gpu.shader.from_builtin("UNIFORM_COLOR")
    quad = batch_for_shader(shader, "TRI_STRIP", {"pos": ((-1, -1), (1, -1), (-1, 1), (1, 1))})

    def draw():
        shader.uniform_float("color", (0.25, 0.5, 0.75, 1.0))
        quad.draw(shader)

    _, pixels = drawn_offscreen(gpu, 4, 4, Matrix.Identity(4), draw)
    return np.allclose(pixels.reshape(-1, 4), (0.25, 0.5, 0.75, 1.0))


def draw_offscreen(gpu, state, engine, context, depsgraph):
    """ViewportState.draw into an offscreen of the region's size with the region's pixel
    projection (what Blender sets up before view_draw); (busy, the pixels (h, w, 4))."""
    from mathutils import Matrix

    width, height = context.region.width, context.region.height
    projection = Matrix.Identity(4)
    projection[0][0], projection[1][1] = 2.0 / width, 2.0 / height
    projection[0][3] = projection[1][3] = -1.0
    return drawn_offscreen(gpu, width, height, projection,
                           lambda: state.draw(engine, context, depsgraph))


def test_view_update_and_draw_show_the_f12_image(tmp_path):
    """Camera view at zoom 1 over a region the size of the render: the drawn pixels are the
    F12 render's, to half-float precision."""
    gpu = gpu_module()
    scene = small_scene(*region_size())
    space, region_3d, region = view3d()
    region_3d.view_perspective = "CAMERA"
    region_3d.view_camera_zoom = unit_zoom()
    region_3d.view_camera_offset = (0.0, 0.0)
    module = ensure_lumina().engine.viewport
    context = types.SimpleNamespace(region=region, space_data=space, region_data=region_3d)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    engine = EngineCalls()
    state = module.ViewportState(scene)
    try:
        state.update(engine, context, depsgraph)
        draw_offscreen(gpu, state, engine, context, depsgraph)  # whatever is there yet
        assert engine.bound == 0  # bound and unbound around the draw
        assert state.session.renderer.wait(120) and state.session.renderer.error is None
        busy, drawn = draw_offscreen(gpu, state, engine, context, depsgraph)
        assert not busy and engine.stats[-1] == "Lumina | Done"
        assert state.display.uploads >= 1
        snapshot = state.session.renderer.snapshot()
        assert snapshot.pass_name == "antialiased"
        if not gpu_draws(gpu):
            # bpy 4.2.0 here draws nothing at all (gpu_draws): what Lumina drew cannot be
            # read back, so the texture it uploaded is compared instead.
            print(f"\nBLENDER {bpy.app.version_string} | this GPU context draws nothing: "
                  "the uploaded texture is compared, not the drawn pixels")
            drawn = np.array(state.display.texture.read().to_list(), np.float32)
            drawn = drawn.reshape(snapshot.image.shape)
        # The texture is half float: 11 significant bits.
        np.testing.assert_allclose(drawn, snapshot.image, rtol=2e-3, atol=1e-4)
        f12 = export_module().export_scene(depsgraph)
        from engine.tracer.bands import render_scene
        film = render_scene(f12).film
        reference = film.rgba().reshape(film.height, film.width, 4)
        assert np.abs(snapshot.image - reference).max() <= 1.0 / 255.0
        assert engine.reports == []
    finally:
        state.free()


def test_a_view_change_in_draw_restarts_and_keeps_the_bvh():
    scene = small_scene(64, 48)
    space, region_3d, region = view3d()
    region_3d.view_perspective = "CAMERA"
    region_3d.view_camera_zoom = 0.0
    module = ensure_lumina().engine.viewport
    context = types.SimpleNamespace(region=types.SimpleNamespace(width=64, height=48),
                                    space_data=space, region_data=region_3d)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    engine = EngineCalls()
    state = module.ViewportState(scene)
    renderer = state.session.renderer
    state.display.draw = lambda width, height: False  # no GPU needed for this test
    state.display.update = lambda snapshot: False
    try:
        state.update(engine, context, depsgraph)
        assert renderer.wait(60)
        state.draw(engine, context, depsgraph)
        assert renderer.view == 1  # nothing changed: no restart
        region_3d.view_camera_offset = (0.05, 0.0)
        state.draw(engine, context, depsgraph)
        assert renderer.view == 2
        scene.lumina.max_depth = 2  # a settings edit: no depsgraph update, seen at draw
        state.draw(engine, context, depsgraph)
        assert renderer.view == 3
        assert renderer.wait(60) and renderer.bvh_builds == 1
    finally:
        region_3d.view_camera_offset = (0.0, 0.0)
        state.free()


# --- material previews --------------------------------------------------------------------

def render_preview(material, timeout=60.0):
    """Blender's own preview job for a material (ed.lib_id_generate_preview) with the scene's
    engine; the thumbnail's float RGBA (h, w, 4) once the job has written it."""
    with bpy.context.temp_override(id=material):
        assert bpy.ops.ed.lib_id_generate_preview() == {"FINISHED"}
    end = time.perf_counter() + timeout
    while time.perf_counter() < end:
        preview = material.preview
        w, h = preview.image_size
        if w:
            pixels = np.array(preview.image_pixels_float[:], np.float32)
            if pixels.any():
                return pixels.reshape(h, w, 4)
        time.sleep(0.05)
    pytest.fail("Blender's preview job wrote no thumbnail")


def test_material_preview_thumbnail_renders_with_lumina(monkeypatch):
    module = ensure_lumina().engine.render_engine
    assert module.LuminaRenderEngine.bl_use_preview
    scene = scenes.reset_scene()
    scene.render.engine = "LUMINA"
    rendered = []
    preview = ensure_lumina().engine.preview
    original = preview.render_preview

    def recorded(engine, depsgraph):
        start = time.perf_counter()
        stats = original(engine, depsgraph)
        rendered.append((dict(stats), time.perf_counter() - start))
        return stats

    monkeypatch.setattr(preview, "render_preview", recorded)
    red = scenes.diffuse_material("Preview Red", (0.9, 0.05, 0.05))
    thumbnail = render_preview(red)
    assert rendered, "the thumbnail was not rendered by Lumina"
    stats, seconds = rendered[0]
    assert stats["antialiasing"] in ("ADAPTIVE", "NONE")
    covered = thumbnail[..., 3] > 0.5
    assert 0.05 < covered.mean() < 0.95  # the sphere over a transparent background
    rgb = thumbnail[..., :3][covered]
    # Lit by the preview scene's area lights: a red ball averages 0.71 in red here (an
    # unlit one, before area lights, only reached 0.05).
    assert rgb[:, 0].mean() > 0.4
    assert (rgb[:, 0] > rgb[:, 1]).mean() > 0.9  # red
    blue = scenes.diffuse_material("Preview Blue", (0.05, 0.1, 0.9))
    rgb = render_preview(blue)[..., :3][covered]
    assert (rgb[:, 2] > rgb[:, 0]).mean() > 0.9


def test_an_engine_deleted_after_blender_removed_it_frees_its_viewport_quietly(
        tmp_path, monkeypatch):
    # A Python reference can outlive the engine's StructRNA (here: a new file read while a
    # reference is held); its __del__ then must not touch the engine's attributes (every
    # access raises ReferenceError) and still stop the viewport's thread.
    import gc
    import sys

    from tests.support.cycles import fresh_scene, render_linear
    lumina = ensure_lumina()
    engine_class = lumina.engine.render_engine.LuminaRenderEngine
    kept, freed, unraisable = [], [], []
    render = engine_class.render
    monkeypatch.setattr(engine_class, "render",
                        lambda self, depsgraph: (kept.append(self), render(self, depsgraph)))
    fresh_scene("LUMINA", 8, 6)
    scenes.add_camera((0.0, -4.0, 2.0), (0.0, 0.0, 0.0))
    render_linear(bpy.context.scene, tmp_path / "kept.exr", "LUMINA")
    assert len(kept) == 1
    viewports = lumina.engine.render_engine.VIEWPORTS
    viewports[id(kept[0])] = types.SimpleNamespace(free=lambda: freed.append(True))
    scenes.reset_scene()
    monkeypatch.setattr(sys, "unraisablehook", unraisable.append)
    kept.clear()
    gc.collect()
    assert [u.exc_type for u in unraisable] == []
    assert freed == [True]
