"""`make gallery`: one small image per feature of the assignment, each scene built here in
code and rendered by Lumina through Blender (bpy.ops.render.render), into docs/gallery/, and
docs/gallery.md with one line per image: what it shows and a fact measured on it.

Each scene renders once to a float EXR (measured in linear light) and is saved from the same
render as an 8-bit PNG (Standard view transform, no dither, so the files stay small).
Measurements that need another render (coverage with a transparent film, one light at a
time, a reference with many samples) say so.
"""

import argparse
import math
import tempfile
import time
from pathlib import Path

import bpy
import numpy as np
from bpy_extras.object_utils import world_to_camera_view

from tests.support import scenes
from tests.support.blender import latest_render_stats, read_image, register_addon
from tests.support.scenes import (
    add_camera,
    add_light,
    analytic,
    diffuse_material,
    glass_material,
    mesh_object,
    metal_material,
    set_world_color,
    smooth_sphere,
)

ROOT = Path(__file__).resolve().parent.parent

WIDTH, HEIGHT = 400, 300
GALLERY = ROOT / "docs" / "gallery"
PAGE = ROOT / "docs" / "gallery.md"


class Renderer:
    """Renders the current scene to an EXR in a scratch directory and, from the same render,
    a PNG in the gallery; keeps Lumina's statistics of each render."""

    def __init__(self, addon, scratch, gallery):
        self.addon, self.scratch, self.gallery = addon, Path(scratch), Path(gallery)
        self.count = 0

    def stats(self):
        return dict(latest_render_stats())

    def linear(self, scene, name):
        """(linear RGBA (H, W, 4) top to bottom, stats) of one render of `scene`."""
        settings = scene.render.image_settings
        settings.file_format = "OPEN_EXR"
        settings.color_mode = "RGBA"
        settings.color_depth = "32"
        scene.render.filepath = str(self.scratch / f"{name}.exr")
        scene.render.use_file_extension = False
        bpy.ops.render.render(write_still=True)
        self.count += 1
        return read_image(self.scratch / f"{name}.exr"), self.stats()

    def png(self, scene, name):
        """Render `scene`: the gallery PNG, and (linear RGBA, stats) for measuring."""
        image, stats = self.linear(scene, name)
        settings = scene.render.image_settings
        settings.file_format = "PNG"
        settings.color_mode = "RGB"
        settings.color_depth = "8"
        settings.compression = 100
        path = self.gallery / f"{name}.png"
        bpy.data.images["Render Result"].save_render(str(path), scene=scene)
        return image, stats


# --- scene helpers -------------------------------------------------------------------------

def stage(world=(0.0, 0.0, 0.0), width=WIDTH, height=HEIGHT):
    """An empty scene for Lumina: the resolution, the Standard view transform (the PNG holds
    the linear render's sRGB encoding, no filmic curve), no dither, a uniform world."""
    scene = scenes.reset_scene()
    register_addon()
    scene.render.engine = "LUMINA"
    scene.render.resolution_x, scene.render.resolution_y = width, height
    scene.render.resolution_percentage = 100
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    scene.render.dither_intensity = 0.0
    # No metadata (date, render time...) in the files: the same scene gives the same bytes.
    for name in dir(scene.render):
        if name.startswith("use_stamp"):
            setattr(scene.render, name, False)
    set_world_color(scene, world)
    return scene


def checker(name, size, cells, colours, z=0.0, location=(0.0, 0.0, 0.0)):
    """A square of cells x cells quads in two alternating materials."""
    step = size / cells
    h = size / 2.0
    vertices = [(-h + i * step, -h + j * step, z) for j in range(cells + 1)
                for i in range(cells + 1)]
    faces = [(j * (cells + 1) + i, j * (cells + 1) + i + 1, (j + 1) * (cells + 1) + i + 1,
              (j + 1) * (cells + 1) + i) for j in range(cells) for i in range(cells)]
    obj = mesh_object(name, vertices, faces, location=location)
    for k, colour in enumerate(colours):
        obj.data.materials.append(diffuse_material(f"{name} {k}", colour, 0.9, 0.1))
    indices = [(i + j) % 2 for j in range(cells) for i in range(cells)]
    obj.data.polygons.foreach_set("material_index", indices)
    obj.data.update()
    return obj


def box(name, centre, size, material, rotation=(0.0, 0.0, 0.0)):
    bpy.ops.mesh.primitive_cube_add(size=1.0, location=centre, rotation=rotation)
    obj = bpy.context.active_object
    obj.name = name
    obj.scale = size
    obj.data.materials.append(material)
    return obj


def ball(name, centre, radius, material):
    """An analytic sphere (object.lumina.primitive = 'SPHERE'): exact, not faceted."""
    return analytic(smooth_sphere(name, centre, radius, material, segments=16, rings=8))


def emitter(name, vertices, colour, strength):
    material = scenes.shader_material(name, "ShaderNodeEmission", Color=(*colour, 1.0),
                                      Strength=strength)
    return mesh_object(name, vertices, [tuple(range(len(vertices)))], material)


def pixel_of(scene, point):
    """(row from the top, column) of the pixel a world point projects into."""
    from mathutils import Vector

    ndc = world_to_camera_view(scene, scene.camera, Vector(point))
    return (int((1.0 - ndc.y) * scene.render.resolution_y),
            int(ndc.x * scene.render.resolution_x))


def projected_area(scene, points):
    """Area in pixels of the polygon the world points project to (shoelace)."""
    from mathutils import Vector

    w, h = scene.render.resolution_x, scene.render.resolution_y
    xy = np.array([(p.x * w, p.y * h) for p in
                   (world_to_camera_view(scene, scene.camera, Vector(q)) for q in points)])
    x, y = xy[:, 0], xy[:, 1]
    return 0.5 * abs(float(x @ np.roll(y, -1) - y @ np.roll(x, -1)))


def coverage(renderer, scene, name, objects):
    """Pixels the given objects cover: the alpha sum of a render with a transparent film in
    which only they are visible (adaptive anti-aliasing refines their edges)."""
    hidden = [o for o in scene.objects if o not in objects and o.type != "CAMERA"
              and not o.hide_render]
    for obj in hidden:
        obj.hide_render = True
    scene.render.film_transparent = True
    image, _ = renderer.linear(scene, name + "_coverage")
    scene.render.film_transparent = False
    for obj in hidden:
        obj.hide_render = False
    return float(image[..., 3].astype(np.float64).sum())


def rays(stats, kind):
    return int(stats["rays"].get(kind, 0))


def luminance(rgb):
    return rgb[..., :3] @ np.array([0.2126, 0.7152, 0.0722])


# --- the features --------------------------------------------------------------------------

def triangle(renderer):
    scene = stage(world=(0.02, 0.025, 0.04))
    corners = [(-1.6, 0.0, 0.0), (1.5, 0.3, 0.25), (-0.2, -0.2, 1.9)]
    tri = mesh_object("Triangle", corners, [(0, 1, 2)],
                      diffuse_material("Orange", (0.9, 0.4, 0.1), 0.5))
    add_light("POINT", "Lamp", (1.5, -3.0, 3.0), 600.0)
    add_camera((0.0, -5.0, 1.2), (0.0, 0.0, 0.85), lens=40.0)
    _, stats = renderer.png(scene, "triangle")
    covered = coverage(renderer, scene, "triangle", [tri])
    exact = projected_area(scene, corners)
    return ("triangle", "One triangle",
            f"One triangle, one point light: the triangle covers {covered:,.1f} pixels, "
            f"{100 * (covered / exact - 1):+.2f} % from its projected area ({exact:,.1f} "
            f"pixels), with {stats['refined_pixels']:,} edge pixels refined by adaptive "
            "anti-aliasing.")


def blinn_phong(renderer):
    scene = stage()
    checker("Floor", 12.0, 12, [(0.45, 0.45, 0.45), (0.25, 0.25, 0.25)])
    glossy = diffuse_material("Glossy", (0.45, 0.45, 0.45), 0.3, 0.5)
    for i, x in enumerate((-1.6, 0.0, 1.6)):
        ball(f"Ball {i}", (x, 0.0, 0.7), 0.7, glossy)
    lights = [add_light("POINT", "Red", (-4.0, -2.5, 3.0), 550.0, (1.0, 0.15, 0.1)),
              add_light("POINT", "Green", (0.0, -4.0, 4.5), 550.0, (0.15, 1.0, 0.2)),
              add_light("POINT", "Blue", (4.0, -2.5, 3.0), 550.0, (0.1, 0.3, 1.0))]
    add_camera((0.0, -6.5, 2.6), (0.0, 0.0, 0.6), lens=35.0)
    renderer.png(scene, "blinn_phong")
    # Light adds: one ray per pixel centre (the same rays in every render), all lights
    # against each light alone.
    scene.lumina.antialiasing = "NONE"
    full, _ = renderer.linear(scene, "blinn_phong_all")
    total = np.zeros_like(full)
    for light in lights:
        for other in lights:
            other.hide_render = other is not light
        image, _ = renderer.linear(scene, f"blinn_phong_{light.name}")
        total += image
    for light in lights:
        light.hide_render = False
    error = float(np.abs(total[..., :3] - full[..., :3]).max())
    return ("blinn_phong", "Blinn-Phong, several lights",
            "Three glossy balls under a red, a green and a blue point light: each light adds "
            "its own diffuse term and Blinn-Phong highlight; the image equals the sum of the "
            f"three one-light renders to {error:.1e} (largest difference, linear).")


def shadows(renderer):
    scene = stage(world=(0.05, 0.06, 0.09))
    scenes.mesh_object("Ground", [(-8, -8, 0), (8, -8, 0), (8, 8, 0), (-8, 8, 0)],
                       [(0, 1, 2, 3)], diffuse_material("Ground", (0.7, 0.7, 0.7), 0.9))
    box("Box", (-1.3, 0.4, 0.5), (1.0, 1.0, 1.0), diffuse_material("Blue", (0.2, 0.4, 0.9)),
        rotation=(0.0, 0.0, math.radians(25)))
    ball("Ball", (0.9, -0.3, 0.6), 0.6, diffuse_material("Red", (0.9, 0.2, 0.15)))
    bpy.ops.mesh.primitive_cylinder_add(vertices=32, radius=0.15, depth=2.0,
                                        location=(0.2, 1.6, 1.0))
    bpy.context.active_object.data.materials.append(diffuse_material("Post", (0.9, 0.8, 0.5)))
    # The lamp at the front left throws shadows back to the right, the sun (shining
    # towards -x) back to the left: two shadows per object.
    add_light("POINT", "Lamp", (-2.5, -2.5, 3.5), 350.0, (1.0, 0.9, 0.75))
    add_light("SUN", "Sun", (0.0, 0.0, 5.0), 1.5, (0.8, 0.85, 1.0),
              rotation=(math.radians(45), 0.0, math.radians(70)))
    add_camera((0.5, -6.5, 3.6), (0.0, 0.3, 0.5), lens=35.0)
    _, stats = renderer.png(scene, "shadows")
    return ("shadows", "Hard shadows",
            "A box, an analytic ball and a post under a point light and a sun: two hard "
            f"shadows each; {rays(stats, 'shadow'):,} shadow rays for "
            f"{rays(stats, 'camera'):,} camera rays (one per light per lit point, none for "
            "lights behind a surface).")


def mirror(renderer):
    scene = stage(world=(0.06, 0.07, 0.1))
    checker("Floor", 14.0, 14, [(0.8, 0.8, 0.8), (0.15, 0.15, 0.15)])
    mirror_material = metal_material("Mirror", (0.9, 0.9, 0.9))
    mesh_object("Mirror Wall", [(-3.5, 2.0, 0.0), (3.5, 2.0, 0.0), (3.5, 2.0, 2.6),
                                (-3.5, 2.0, 2.6)], [(0, 1, 2, 3)], mirror_material)
    ball("Mirror Ball", (0.0, -0.2, 0.75), 0.75, mirror_material)
    box("Red Box", (-1.9, -0.6, 0.45), (0.9, 0.9, 0.9), diffuse_material("Red", (0.9, 0.15, 0.1)),
        rotation=(0.0, 0.0, math.radians(20)))
    ball("Green Ball", (1.8, -0.9, 0.5), 0.5, diffuse_material("Green", (0.2, 0.8, 0.25)))
    ball("Blue Ball", (0.9, 0.9, 0.35), 0.35, diffuse_material("Blue", (0.15, 0.3, 0.95)))
    add_light("POINT", "Lamp", (0.5, -4.0, 4.0), 1200.0)
    add_camera((1.2, -6.5, 2.2), (0.0, 0.5, 0.8), lens=32.0)
    scene.lumina.max_depth = 8
    _, stats = renderer.png(scene, "mirror")
    return ("mirror", "Mirrors",
            "A mirror ball in front of a mirror wall (Principled metallic 1, colour 0.9): "
            "reflections of reflections down to depth 8; "
            f"{rays(stats, 'reflection'):,} reflection rays for {rays(stats, 'camera'):,} "
            "camera rays.")


def refraction(renderer):
    from engine.tracer.optics import fresnel_dielectric, fresnel_schlick

    scene = stage(world=(0.3, 0.35, 0.45))
    checker("Floor", 14.0, 14, [(0.85, 0.85, 0.85), (0.2, 0.2, 0.25)])
    stripes = [(-4.0 + i * 0.5, 3.0) for i in range(17)]
    for i, (x, y) in enumerate(stripes[:-1]):
        colour = (0.9, 0.3, 0.1) if i % 2 else (0.95, 0.9, 0.8)
        mesh_object(f"Stripe {i}", [(x, y, 0.0), (x + 0.5, y, 0.0), (x + 0.5, y, 3.0),
                                    (x, y, 3.0)], [(0, 1, 2, 3)],
                    diffuse_material(f"Stripe {i}", colour, 0.9, 0.1))
    ball("Glass Ball", (0.0, 0.0, 0.9), 0.9, glass_material("Glass", 1.5))
    add_light("POINT", "Lamp", (-2.5, -3.5, 4.0), 800.0)
    add_camera((0.0, -5.5, 1.6), (0.0, 0.5, 0.9), lens=40.0)
    scene.lumina.fresnel = "SCHLICK"
    _, stats = renderer.png(scene, "refraction")
    angles = np.radians([0.0, 60.0, 80.0])
    cos_i = np.cos(angles)
    cos_t = np.sqrt(1.0 - (np.sin(angles) / 1.5) ** 2)
    tir = np.zeros(3, bool)
    schlick = fresnel_schlick(cos_i, cos_t, 1.0, 1.5, tir)
    exact = fresnel_dielectric(cos_i, cos_t, 1.0, 1.5, tir)

    def values(r):
        return " / ".join(f"{v:.3f}" for v in r)

    return ("refraction", "Refraction with Schlick's Fresnel",
            "A glass ball (IOR 1.5) turns the stripes and the floor upside down and reflects "
            "the sky at its rim; Schlick's reflectance at 0 / 60 / 80 degrees is "
            f"{values(schlick)} (the exact Fresnel equations: {values(exact)}); "
            f"{rays(stats, 'refraction'):,} refraction rays.")


def critical_angle():
    """The incidence angle (degrees) at which Lumina's refract() starts total internal
    reflection from glass (IOR 1.5) into air, by bisection."""
    from engine.tracer.optics import refract

    low, high = 30.0, 60.0
    normal = np.array([[0.0], [0.0], [1.0]])
    for _ in range(50):
        mid = 0.5 * (low + high)
        a = math.radians(mid)
        d = np.array([[math.sin(a)], [0.0], [-math.cos(a)]])
        _, _, tir = refract(d, normal, 1.5)
        low, high = (low, mid) if tir[0] else (mid, high)
    return 0.5 * (low + high)


def total_internal_reflection(renderer):
    scene = stage(world=(0.2, 0.22, 0.28))
    checker("Floor", 16.0, 16, [(0.8, 0.8, 0.8), (0.3, 0.3, 0.3)])
    s, h = 1.6, 1.4
    # Right angle at (s, 0): light entering the front face (y = 0) meets the hypotenuse
    # y = x at 45 degrees, is totally reflected towards +x and leaves through the side face.
    mesh_object("Prism", [(0, 0, 0), (s, 0, 0), (s, s, 0), (0, 0, h), (s, 0, h), (s, s, h)],
                [(0, 2, 1), (3, 4, 5), (0, 1, 4, 3), (1, 2, 5, 4), (2, 0, 3, 5)],
                glass_material("Prism Glass", 1.5), location=(-0.8, 0.0, 0.002))
    ball("Red Ball", (3.2, 0.8, 0.7), 0.7, diffuse_material("Red", (0.9, 0.12, 0.08)))
    ball("Blue Ball", (0.0, 3.5, 0.7), 0.7, diffuse_material("Blue", (0.1, 0.3, 0.95)))
    add_light("POINT", "Lamp", (1.0, -3.0, 4.0), 900.0)
    add_camera((0.3, -6.0, 1.6), (0.6, 0.8, 0.6), lens=35.0)
    _, stats = renderer.png(scene, "total_internal_reflection")
    angle = critical_angle()
    return ("total_internal_reflection", "Total internal reflection",
            "Through the prism's front face the red ball on the right appears, not the blue "
            "one behind: the hypotenuse meets the rays at 45 degrees, past glass's critical "
            f"angle, where Lumina's refraction turns into total reflection at {angle:.3f} "
            f"degrees (asin(1 / 1.5) = {math.degrees(math.asin(1 / 1.5)):.3f}).")


def beer(renderer):
    scene = stage()
    thicknesses = (0.25, 0.5, 1.0, 1.5)
    colour, distance = (0.35, 0.75, 0.55), 0.5
    width = 1.0
    glass = glass_material("Tinted Glass", 1.5)
    glass.lumina.source = "CUSTOM"
    glass.lumina.transmission = True
    glass.lumina.ior = 1.5
    glass.lumina.diffuse_color = (0.0, 0.0, 0.0)
    glass.lumina.specular_color = (0.0, 0.0, 0.0)
    glass.lumina.absorption_color = colour
    glass.lumina.absorption_distance = distance
    centres = []
    for i, d in enumerate(thicknesses):
        x = (i - 1.5) * 1.35
        box(f"Slab {d}", (x, d / 2.0, 0.8), (width, d, 1.2), glass)
        centres.append((x, 0.0, 0.8))
    emitter("Backlight", [(-5, 3, -3), (5, 3, -3), (5, 3, 5), (-5, 3, 5)], (1.0, 1.0, 1.0), 1.0)
    camera = add_camera((0.0, -8.0, 0.8), (0.0, 0.0, 0.8))
    camera.data.type = "ORTHO"
    camera.data.ortho_scale = 6.2
    image, stats = renderer.png(scene, "beer")
    # Straight-on rays cross each slab's thickness d: Beer's law gives colour^(d / distance)
    # times the same Fresnel losses at the same two faces, so the ratio of two slabs is
    # colour^((d2 - d1) / distance).
    samples = []
    for centre in centres:
        row, col = pixel_of(scene, centre)
        samples.append(image[row - 3:row + 4, col - 3:col + 4, :3].reshape(-1, 3).mean(0))
    measured = samples[3] / samples[1]
    predicted = np.array(colour) ** ((thicknesses[3] - thicknesses[1]) / distance)

    def fmt(c):
        return "(" + ", ".join(f"{v:.3f}" for v in c) + ")"

    return ("beer", "Beer's law",
            f"Four slabs of one tinted glass (absorption colour {fmt(colour)} per "
            f"{distance} units), {', '.join(map(str, thicknesses))} thick, against a white "
            f"panel: the 1.5-thick slab passes {fmt(measured)} of the 0.5-thick one's light, "
            f"Beer's law {fmt(predicted)}.")


SMALL = 2  # the anti-aliasing pair renders at 1 / SMALL of the size, shown SMALL x larger


def fence():
    scene = stage(world=(0.55, 0.65, 0.8), width=WIDTH // SMALL, height=HEIGHT // SMALL)
    checker("Floor", 40.0, 40, [(0.9, 0.9, 0.9), (0.1, 0.1, 0.1)])
    post = diffuse_material("Post", (0.6, 0.35, 0.2))
    for i in range(14):
        box(f"Post {i}", (-3.25 + 0.5 * i, 1.0, 0.6), (0.04, 0.04, 1.2), post)
    box("Rail", (0.0, 1.0, 1.05), (7.0, 0.03, 0.03), post)
    add_light("SUN", "Sun", (0, 0, 5), 2.5, rotation=(math.radians(35), 0, math.radians(30)))
    add_camera((0.0, -4.5, 1.3), (0.0, 2.0, 0.6), lens=30.0)
    return scene


def enlarge(path, factor):
    """Blow a PNG up `factor` times with square pixels (nearest neighbour), so that each
    rendered pixel shows."""
    image = bpy.data.images.load(str(path), check_existing=False)
    w, h = image.size
    pixels = np.empty(w * h * 4, np.float32)
    image.pixels.foreach_get(pixels)
    bpy.data.images.remove(image)
    big = pixels.reshape(h, w, 4).repeat(factor, axis=0).repeat(factor, axis=1)
    out = bpy.data.images.new("enlarged", w * factor, h * factor, alpha=False)
    out.pixels.foreach_set(big.ravel())
    out.filepath_raw = str(path)
    out.file_format = "PNG"
    out.save()
    bpy.data.images.remove(out)


def supersampling(renderer):
    scene = fence()
    pixels = scene.render.resolution_x * scene.render.resolution_y
    scene.lumina.antialiasing = "UNIFORM"
    scene.lumina.samples = 8
    reference, _ = renderer.linear(scene, "supersampling_reference")
    lines = []
    for mode, name in (("NONE", "supersampling_off"), ("ADAPTIVE", "supersampling_on")):
        scene.lumina.antialiasing = mode
        scene.lumina.samples = 4
        image, stats = renderer.png(scene, name)
        enlarge(renderer.gallery / f"{name}.png", SMALL)
        error = float(np.abs(luminance(image) - luminance(reference)).mean())
        lines.append((error, rays(stats, "camera") / pixels, stats["refined_pixels"]))
    (e_off, r_off, _), (e_on, r_on, refined) = lines
    size = f"{scene.render.resolution_x} x {scene.render.resolution_y}"
    return [("supersampling_off", "Supersampling off",
             f"A fence of posts 1 pixel wide over a checker floor, {size} pixels shown "
             f"{SMALL}x: one ray through each pixel centre ({r_off:.2f} camera rays per "
             "pixel) breaks up the posts and the far checker; mean error against an 8 x "
             f"8-sample reference {e_off:.4f} (linear luminance)."),
            ("supersampling_on", "Supersampling on",
             f"The same with adaptive anti-aliasing: 4 x 4 jittered samples in the {refined:,} "
             f"edge pixels ({100 * refined / pixels:.0f} %), {r_on:.2f} camera rays per "
             f"pixel; mean error {e_on:.4f}, {e_off / e_on:.1f}x less.")]


def transformed(renderer):
    scene = stage(world=(0.08, 0.08, 0.1))
    scenes.mesh_object("Ground", [(-8, -8, 0), (8, -8, 0), (8, 8, 0), (-8, 8, 0)],
                       [(0, 1, 2, 3)], diffuse_material("Ground", (0.6, 0.6, 0.6), 0.9))
    egg = ball("Ellipsoid", (-1.6, 0.0, 0.7), 1.0, diffuse_material("Gold", (0.9, 0.6, 0.15),
                                                                      0.3))
    egg.scale = (1.0, 0.45, 0.7)
    egg.rotation_euler = (math.radians(20), math.radians(-30), math.radians(40))
    # A rotated child of a non-uniformly scaled parent: a sheared matrix, still an exact
    # (sheared) sphere, i.e. another ellipsoid.
    parent = bpy.data.objects.new("Stretch", None)
    parent.scale = (1.6, 0.6, 1.0)
    parent.location = (1.4, 0.2, 0.7)
    scene.collection.objects.link(parent)
    sheared = ball("Sheared", (0.0, 0.0, 0.0), 0.65, diffuse_material("Teal", (0.1, 0.7, 0.6),
                                                                       0.3))
    sheared.parent = parent
    sheared.rotation_euler = (0.0, math.radians(35), math.radians(45))
    cube = box("Cube", (0.0, 1.8, 0.6), (1.4, 0.5, 0.9), diffuse_material("Plum",
                                                                            (0.6, 0.2, 0.6)))
    cube.rotation_euler = (math.radians(15), math.radians(25), math.radians(-35))
    add_light("POINT", "Lamp", (2.0, -3.0, 4.0), 350.0)
    add_light("SUN", "Sun", (0, 0, 5), 1.0, rotation=(math.radians(30), 0, math.radians(-40)))
    camera = add_camera((2.0, -6.0, 4.5), (0.0, 0.5, 0.5))
    camera.data.type = "ORTHO"
    camera.data.ortho_scale = 6.5
    _, stats = renderer.png(scene, "transformed")
    bpy.context.view_layer.update()
    matrix = np.array(sheared.matrix_world, np.float64)[:3, :3] * 0.65
    view = -np.array(camera.matrix_world, np.float64)[:3, 2]
    pixels_per_unit = WIDTH / camera.data.ortho_scale
    exact = math.pi * abs(np.linalg.det(matrix)) * np.linalg.norm(
        np.linalg.solve(matrix, view)) * pixels_per_unit ** 2
    covered = coverage(renderer, scene, "transformed", [sheared])
    return ("transformed", "Transformed primitives",
            "An analytic sphere scaled and rotated into an ellipsoid, another rotated under a "
            "non-uniformly scaled parent (a sheared matrix) and a rotated, scaled box; the "
            f"sheared sphere covers {covered:,.1f} pixels, {100 * (covered / exact - 1):+.2f} % "
            f"from its analytic orthographic outline ({exact:,.1f}).")


def depth(renderer):
    scene = stage(world=(0.1, 0.1, 0.1))
    scenes.mesh_object("Ground", [(-6, -3, 0), (6, -3, 0), (6, 24, 0), (-6, 24, 0)],
                       [(0, 1, 2, 3)], diffuse_material("Ground", (0.6, 0.6, 0.6), 0.9))
    grey = diffuse_material("Grey", (0.7, 0.7, 0.7))
    for i in range(6):
        ball(f"Ball {i}", (-1.8 + 1.4 * (i % 2) * 2.0, 1.0 + 3.6 * i, 0.8), 0.8, grey)
    box("Box", (1.6, 2.0, 0.6), (1.2, 1.2, 1.2), grey, rotation=(0, 0, math.radians(30)))
    add_light("SUN", "Sun", (0, 0, 5), 2.0, rotation=(math.radians(30), 0, 0))
    add_camera((0.0, -5.0, 2.2), (0.0, 6.0, 0.5), lens=32.0)
    scene.lumina.output = "DEPTH"
    scene.lumina.depth_auto = True
    _, stats = renderer.png(scene, "depth")
    near, far = stats["depth_range"]
    return ("depth", "Depth map",
            "Render Properties > Depth > Output: Depth Map: an 8-bit map, near white and far "
            f"black, with the automatic range from the nearest visible point ({near:.2f} m) to "
            f"the farthest ({far:.2f} m); only camera rays "
            f"({rays(stats, 'camera'):,}) are traced.")


FEATURES = (triangle, blinn_phong, shadows, mirror, refraction, total_internal_reflection,
            beer, supersampling, transformed, depth)


def page(entries, seconds, renders):
    lines = ["# Gallery", "",
             "One image per feature of the assignment, each scene built in code and rendered "
             "by Lumina through Blender at "
             f"{WIDTH} x {HEIGHT}: `make gallery` (scripts/gallery.py) makes them and this page "
             f"({renders} renders in {seconds:.0f} s here). The numbers are measured on the "
             "renders each time.", ""]
    for name, title, line in entries:
        lines += [f"## {title}", "", f"![{title}](gallery/{name}.png)", "", line, ""]
    return "\n".join(lines)


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--only", nargs="*", help="feature functions to render")
    parser.add_argument("--output-dir", type=Path, default=GALLERY,
                        help="where the PNGs go (default docs/gallery); the page is written "
                             "only for the default")
    args = parser.parse_args()
    addon = register_addon()
    gallery = args.output_dir
    gallery.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    entries = []
    with tempfile.TemporaryDirectory() as scratch:
        renderer = Renderer(addon, scratch, gallery)
        for feature in FEATURES:
            if args.only and feature.__name__ not in args.only:
                continue
            t0 = time.perf_counter()
            result = feature(renderer)
            for entry in result if isinstance(result, list) else [result]:
                entries.append(entry)
                size = (gallery / f"{entry[0]}.png").stat().st_size / 1024
                print(f"{entry[0]:28s} {size:6.1f} KiB  {entry[2]}")
            print(f"  ({time.perf_counter() - t0:.1f} s)")
        seconds = time.perf_counter() - start
        if not args.only and gallery == GALLERY:
            PAGE.write_text(page(entries, seconds, renderer.count))
            print(f"{PAGE.relative_to(ROOT)}: {len(entries)} images, {renderer.count} renders "
                  f"in {seconds:.1f} s")


if __name__ == "__main__":
    main()
