"""Node graphs built in Blender for the shader-graph tests, the Cycles parity tests and the
textured benchmark: images with smooth content, emission tiles that show a node's value
as a colour, and the graph Blender's glTF importer builds.

Facts (bpy 5.0.1): setting a generated image's colour space regenerates its buffer, so the
colour space is set before the pixels; image.pack() keeps the bytes (PNG).
"""

import bpy
import numpy as np

from . import scenes


def smooth_rgba(width, height, seed=0):
    """(H, W, 4) float32 smooth colours in (0.05, 0.95), rows from the bottom."""
    y, x = np.mgrid[0:height, 0:width] / np.array([height, width], np.float64)[:, None, None]
    phase = 0.7 * seed
    rgba = np.stack([0.5 + 0.45 * np.sin(6.3 * x + phase), 0.5 + 0.45 * np.cos(4.1 * y + phase),
                     0.3 + 0.6 * x * y, np.ones_like(x)], -1)
    return rgba.astype(np.float32)


def packed_image(name, rgba, colour_space="sRGB", float_buffer=False):
    """A Blender image of (H, W, 4) values (bytes unless float_buffer), packed."""
    height, width = rgba.shape[:2]
    image = bpy.data.images.new(name, width, height, alpha=True, float_buffer=float_buffer)
    image.colorspace_settings.name = colour_space
    image.pixels.foreach_set(np.ascontiguousarray(rgba, np.float32).ravel())
    image.pack()
    return image


def normal_map_rgba(width, height):
    """A tangent-space normal map of smooth bumps: n = normalize(-dh/du, -dh/dv, 1) of
    h = 0.08 sin(2 pi 3 u) sin(2 pi 2 v), encoded as n / 2 + 1/2."""
    v, u = np.mgrid[0:height, 0:width] / np.array([height, width], np.float64)[:, None, None]
    dhu = 0.08 * 6 * np.pi * np.cos(6 * np.pi * u) * np.sin(4 * np.pi * v)
    dhv = 0.08 * 4 * np.pi * np.sin(6 * np.pi * u) * np.cos(4 * np.pi * v)
    n = np.stack([-dhu, -dhv, np.ones_like(u)], -1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return np.concatenate([n * 0.5 + 0.5, np.ones_like(u)[..., None]], -1).astype(np.float32)


def node(tree, kind, **settings):
    n = tree.nodes.new(kind)
    for key, value in settings.items():
        setattr(n, key, value)
    return n


def set_inputs(n, **values):
    for key, value in values.items():
        n.inputs[key.replace("_", " ")].default_value = value
    return n


def principled_material(name, **inputs):
    """A Principled material without a specular layer (Specular IOR Level 0), roughness 1
    unless given: Lambert diffuse in Cycles, as the parity tests use."""
    material = scenes.diffuse_material(name, (0.8, 0.8, 0.8), 1.0, 0.0)
    set_inputs(material.node_tree.nodes["Principled BSDF"], **inputs)
    return material


def link(tree, output, target):
    tree.links.new(output, target)


def emission_material(name, build):
    """A material whose surface is Emission of Strength 1 with Color = build(tree, a, b, uv)
    (an output socket), where a = 4 u - 2 and b = 4 v - 2 run over the UV square."""
    material = bpy.data.materials.new(name)
    scenes.ensure_node_tree(material)
    tree = material.node_tree
    tree.nodes.clear()
    output = node(tree, "ShaderNodeOutputMaterial")
    emission = node(tree, "ShaderNodeEmission")
    link(tree, emission.outputs["Emission"], output.inputs["Surface"])
    coords = node(tree, "ShaderNodeTexCoord")
    split = node(tree, "ShaderNodeSeparateXYZ")
    link(tree, coords.outputs["UV"], split.inputs["Vector"])
    ab = []
    for axis in ("X", "Y"):
        scaled = node(tree, "ShaderNodeMath", operation="MULTIPLY_ADD")
        link(tree, split.outputs[axis], scaled.inputs[0])
        scaled.inputs[1].default_value, scaled.inputs[2].default_value = 4.0, -2.0
        ab.append(scaled.outputs[0])
    link(tree, build(tree, ab[0], ab[1], coords.outputs["UV"]), emission.inputs["Color"])
    return material


def tile_grid(materials, columns, tile=1.0, gap=0.25, pixels=24):
    """One UV-mapped square per material in rows of `columns`, seen from above by an
    orthographic camera, `pixels` per tile; the scene's resolution is set to fit."""
    rows = (len(materials) + columns - 1) // columns
    pitch = tile + gap
    for i, material in enumerate(materials):
        bpy.ops.mesh.primitive_plane_add(size=tile, location=(
            (i % columns) * pitch, -(i // columns) * pitch, 0.0))
        bpy.context.active_object.data.materials.append(material)
    width, height = columns * pitch, rows * pitch
    camera = scenes.add_camera(((columns - 1) * pitch / 2, -(rows - 1) * pitch / 2, 5.0),
                               ((columns - 1) * pitch / 2, -(rows - 1) * pitch / 2, 0.0))
    camera.data.type = "ORTHO"
    camera.data.ortho_scale = max(width, height)
    scene = bpy.context.scene
    scene.render.resolution_x = int(round(columns * pitch / tile * pixels))
    scene.render.resolution_y = int(round(rows * pitch / tile * pixels))
    return scene


def tile_window(index, count, shape, columns, pixels):
    """Pixel rows and columns (image top to bottom) of tile `index`'s inside, 2 px in from
    its edges, in tile_grid's render of `count` tiles (1 unit at `pixels` per unit, 1.25
    units apart, the camera on the grid's centre)."""
    rows = (count + columns - 1) // columns
    row, column = divmod(index, columns)
    centre_x = (column - (columns - 1) / 2.0) * 1.25 * pixels + shape[1] / 2.0
    centre_y = (row - (rows - 1) / 2.0) * 1.25 * pixels + shape[0] / 2.0
    half = pixels // 2 - 2
    return (slice(int(centre_y) - half, int(centre_y) + half),
            slice(int(centre_x) - half, int(centre_x) + half))


def gltf_material(name, base, metallic_roughness, normal, emission, occlusion,
                  alpha_mode="OPAQUE", alpha_cutoff=0.5):
    """The graph Blender's glTF importer builds (io_import_scene_gltf2, blender/imp/
    gltf2_blender_pbrMetallicRoughness.py): Base Color from an sRGB image, Metallic (B) and
    Roughness (G) from a Non-Color image through Separate Color, Normal through a
    tangent-space Normal Map, Emission Color from an sRGB image at Strength 1, occlusion
    (R) into a 'glTF Material Output' group that no shader reads; Specular IOR Level 0
    (the comparable model: specular off). alpha_mode 'BLEND' links the base image's Alpha to
    Alpha, 'MASK' through the importer's clip, 1 - (alpha < cutoff)."""
    material = principled_material(name, Specular_IOR_Level=0.0, Emission_Strength=1.0)
    tree = material.node_tree
    bsdf = tree.nodes["Principled BSDF"]
    images = {}
    for key, image in (("base", base), ("mr", metallic_roughness), ("normal", normal),
                       ("emission", emission), ("occlusion", occlusion)):
        images[key] = node(tree, "ShaderNodeTexImage", image=image)
    link(tree, images["base"].outputs["Color"], bsdf.inputs["Base Color"])
    if alpha_mode == "BLEND":
        link(tree, images["base"].outputs["Alpha"], bsdf.inputs["Alpha"])
    elif alpha_mode == "MASK":
        clip = node(tree, "ShaderNodeMath", operation="SUBTRACT")
        clip.inputs[0].default_value = 1.0
        below = node(tree, "ShaderNodeMath", operation="LESS_THAN")
        below.inputs[1].default_value = alpha_cutoff
        link(tree, images["base"].outputs["Alpha"], below.inputs[0])
        link(tree, below.outputs[0], clip.inputs[1])
        link(tree, clip.outputs[0], bsdf.inputs["Alpha"])
    separate = node(tree, "ShaderNodeSeparateColor")
    link(tree, images["mr"].outputs["Color"], separate.inputs["Color"])
    link(tree, separate.outputs["Blue"], bsdf.inputs["Metallic"])
    link(tree, separate.outputs["Green"], bsdf.inputs["Roughness"])
    normal_map = node(tree, "ShaderNodeNormalMap")
    link(tree, images["normal"].outputs["Color"], normal_map.inputs["Color"])
    link(tree, normal_map.outputs["Normal"], bsdf.inputs["Normal"])
    link(tree, images["emission"].outputs["Color"], bsdf.inputs["Emission Color"])
    group = bpy.data.node_groups.get("glTF Material Output") or gltf_output_group()
    settings = node(tree, "ShaderNodeGroup", node_tree=group)
    occlusion_split = node(tree, "ShaderNodeSeparateColor")
    link(tree, images["occlusion"].outputs["Color"], occlusion_split.inputs["Color"])
    link(tree, occlusion_split.outputs["Red"], settings.inputs["Occlusion"])
    return material


def gltf_output_group():
    group = bpy.data.node_groups.new("glTF Material Output", "ShaderNodeTree")
    group.interface.new_socket("Occlusion", in_out="INPUT", socket_type="NodeSocketFloat")
    group.nodes.new("NodeGroupInput")
    return group
