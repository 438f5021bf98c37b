"""Scenes of the benchmark suite (docs/benchmarks.md) beyond the showcase and Suzanne of
tests/support/scenes.py: a deep-glass scene and a diffuse-only one, built with bpy."""

import math

import bpy

from tests.support.scenes import (
    add_camera,
    add_light,
    add_showcase_lights_and_camera,
    analytic,
    diffuse_material,
    glass_material,
    lumina_scene,
    mesh_object,
    smooth_sphere,
)


def _box(name, location, size, material, rotation_z=0.0):
    bpy.ops.mesh.primitive_cube_add(size=1.0, location=location)
    box = bpy.context.active_object
    box.name = name
    box.scale = size
    box.rotation_euler = (0.0, 0.0, rotation_z)
    box.data.materials.append(material)
    return box


# Concentric hollow glass shells: (outer, inner) radii. Each shell is two analytic spheres
# of one glass material with air between shells, so every interface is glass against air,
# which Lumina models exactly (it decides entering or leaving by the medium a ray travels
# in; glass inside glass is not modelled: camera rays are assumed to start outside).
SHELLS = ((1.0, 0.93), (0.8, 0.73), (0.6, 0.53))


def build_deep_glass(width=1280, height=720, max_depth=12):
    """Three concentric hollow glass shells round a diffuse core (analytic spheres: six glass
    interfaces each way, twelve along a ray through the centre), a stack of five thin glass
    panes (boxes of triangles, ten interfaces) in front of coloured boxes, on a diffuse
    ground under two point lights and a sun; max_depth 12, ADAPTIVE n = 4.

    What it stresses: every interface splits a ray into a Fresnel reflection and a
    refraction, so the ray tree widens bounce after bounce into many small batches (the
    later bounces of issue 9's GIL contention); rays start inside nested sphere proxies
    (the broad phase's origin-containment tests and multi-face walks); Beer's law on every
    segment inside the absorbing panes."""
    scene = lumina_scene(width, height, (0.06, 0.07, 0.09))
    scene.lumina.max_depth = max_depth
    mesh_object("Ground", [(-12, -12, 0), (12, -12, 0), (12, 12, 0), (-12, 12, 0)],
                [(0, 1, 2, 3)], diffuse_material("Ground", (0.55, 0.55, 0.55), 0.9,
                                                 specular=0.0))
    shell_glass = glass_material("Shell Glass", 1.5)
    centre = (-1.3, 0.0, 1.05)
    for i, (outer, inner) in enumerate(SHELLS):
        for j, radius in enumerate((outer, inner)):
            analytic(smooth_sphere(f"Shell{i}.{j}", centre, radius, shell_glass,
                                   segments=16, rings=8))
    analytic(smooth_sphere("Core", centre, 0.3,
                           diffuse_material("Core", (0.9, 0.3, 0.1), 0.4, specular=0.0),
                           segments=16, rings=8))
    pane_glass = glass_material("Pane Glass", 1.5, absorption=(0.8, 0.95, 0.9), density=2.0)
    for k in range(5):
        _box(f"Pane{k}", (1.6, -1.6 + 0.35 * k, 1.0), (1.8, 0.06, 2.0), pane_glass)
    for k, colour in enumerate(((0.9, 0.2, 0.2), (0.2, 0.8, 0.3), (0.2, 0.3, 0.9))):
        _box(f"Block{k}", (0.9 + 0.7 * k, 1.2, 0.35), (0.5, 0.5, 0.7),
             diffuse_material(f"Block{k}", colour, 0.6, specular=0.0), math.radians(15 * k))
    add_light("POINT", "Key", (3.0, -4.0, 5.0), 900.0, (1.0, 0.8, 0.6))
    add_light("POINT", "Fill", (-4.0, -3.0, 3.0), 400.0, (0.5, 0.6, 1.0))
    add_light("SUN", "Sun", (0, 0, 10), 0.6, rotation=(math.radians(35), 0, math.radians(20)))
    add_camera((0.0, -7.5, 2.6), (0.0, 0.0, 1.0), lens=35.0)
    return scene


def build_diffuse(width=1280, height=720):
    """The showcase's opaque geometry with every material diffuse (no specular lobe, no
    mirror, no glass, no analytic sphere): a ground, a smooth subdivided Suzanne, a box,
    two pillars and a faceted ball of triangles, two point lights and a sun. Only camera
    rays, shadow rays and Lambertian shading are needed."""
    scene = lumina_scene(width, height, (0.05, 0.07, 0.10))
    mesh_object("Ground", [(-12, -12, 0), (12, -12, 0), (12, 12, 0), (-12, 12, 0)],
                [(0, 1, 2, 3)], diffuse_material("Ground", (0.6, 0.6, 0.6), 0.9,
                                                 specular=0.0))
    bpy.ops.mesh.primitive_monkey_add(size=2.0, location=(0.0, 0.0, 1.2))
    suzanne = bpy.context.active_object
    suzanne.rotation_euler = (math.radians(-15), 0.0, math.radians(20))
    modifier = suzanne.modifiers.new("Subdivision", "SUBSURF")
    modifier.levels = modifier.render_levels = 2
    bpy.ops.object.shade_smooth()
    suzanne.data.materials.append(diffuse_material("Suzanne", (0.8, 0.35, 0.1), 0.3,
                                                   specular=0.0))
    _box("Box", (2.6, 0.8, 0.6), (1.2, 1.2, 1.2),
         diffuse_material("Box", (0.2, 0.5, 0.9), 0.6, specular=0.0), math.radians(30))
    for i, x in enumerate((-5.0, 5.0)):
        bpy.ops.mesh.primitive_cylinder_add(vertices=24, radius=0.25, depth=2.0,
                                            location=(x, 4.0, 1.0))
        bpy.context.active_object.data.materials.append(
            diffuse_material(f"Pillar{i}", (0.9, 0.85, 0.7), 0.4, specular=0.0))
    smooth_sphere("Ball", (-1.7, -2.3, 0.65), 0.65,
                  diffuse_material("Ball", (0.7, 0.7, 0.75), 0.5, specular=0.0))
    add_showcase_lights_and_camera()
    return scene
