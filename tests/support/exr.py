"""A small OpenEXR reader for the tests (checked against Blender's own reader by
tests/blender/test_depth_exr.py), and the output settings that write EXR and PNG files.

bpy.data.images.load of a multilayer EXR exposes only one pass through image.pixels, and no
EXR library is among the development dependencies, so the tests parse the files Blender
writes: scanline images, single-part or multi-part (Blender 5.0 writes a multilayer EXR as
one part per pass), HALF / FLOAT / UINT channels, compression NONE, ZIPS or ZIP (the
OpenEXR file layout: openexr.com/en/latest/OpenEXRFileLayout.html; ZIP is zlib over
bytes split into even and odd halves with a delta predictor).
"""

import struct
import zlib

import numpy as np

MAGIC = 20000630
MULTIPART, TILED = 0x1000, 0x200
LINES_PER_CHUNK = {0: 1, 2: 1, 3: 16}  # NONE, ZIPS, ZIP
PIXEL_TYPES = {0: np.dtype("<u4"), 1: np.dtype("<f2"), 2: np.dtype("<f4")}


def _string(buf, pos):
    end = buf.index(b"\0", pos)
    return buf[pos:end].decode("latin-1"), end + 1


def _header(buf, pos):
    attributes = {}
    while buf[pos] != 0:
        name, pos = _string(buf, pos)
        _, pos = _string(buf, pos)  # the attribute's type name
        (size,) = struct.unpack_from("<i", buf, pos)
        attributes[name] = buf[pos + 4:pos + 4 + size]
        pos += 4 + size
    return attributes, pos + 1


def _channels(raw):
    channels, pos = [], 0
    while raw[pos] != 0:
        name, pos = _string(raw, pos)
        (pixel_type,) = struct.unpack_from("<i", raw, pos)
        channels.append((name, PIXEL_TYPES[pixel_type]))
        pos += 16  # type, pLinear + 3 reserved bytes, x and y sampling
    return channels


def _unzip(data):
    """Undo ZIP / ZIPS: inflate, undo the delta predictor, re-interleave the two halves."""
    raw = np.frombuffer(zlib.decompress(data), np.uint8).astype(np.int64)
    raw[1:] -= 128
    t = (np.cumsum(raw) & 0xFF).astype(np.uint8)
    half = (len(t) + 1) // 2
    out = np.empty_like(t)
    out[0::2], out[1::2] = t[:half], t[half:]
    return out.tobytes()


def read_exr(path):
    """Every channel of a scanline OpenEXR file as float32 (H, W) arrays, rows top to
    bottom, keyed by the full channel name (a multilayer file's 'ViewLayer.Depth.Z')."""
    buf = open(path, "rb").read()
    magic, version = struct.unpack_from("<ii", buf, 0)
    if magic != MAGIC:
        raise ValueError(f"{path} is not an OpenEXR file")
    if version & TILED:
        raise ValueError("tiled OpenEXR files are not supported")
    multipart = bool(version & MULTIPART)
    pos, headers = 8, []
    while True:
        attributes, pos = _header(buf, pos)
        headers.append(attributes)
        if not multipart or buf[pos] == 0:
            break
    pos += 1 if multipart else 0
    parts = []
    for attributes in headers:
        window = struct.unpack("<iiii", attributes["dataWindow"])
        compression = attributes["compression"][0]
        if compression not in LINES_PER_CHUNK:
            raise ValueError(f"OpenEXR compression {compression} is not supported")
        lines = LINES_PER_CHUNK[compression]
        height = window[3] - window[1] + 1
        count = (struct.unpack("<i", attributes["chunkCount"])[0] if "chunkCount" in attributes
                 else -(-height // lines))
        offsets = struct.unpack_from(f"<{count}Q", buf, pos)
        pos += 8 * count
        parts.append((attributes, window, compression, lines, offsets))
    images = {}
    for attributes, (x0, y0, x1, y1), _, lines, offsets in parts:
        width = x1 - x0 + 1
        channels = _channels(attributes["channels"])
        row_bytes = width * sum(dtype.itemsize for _, dtype in channels)
        planes = {name: np.empty((y1 - y0 + 1, width), dtype) for name, dtype in channels}
        for offset in offsets:
            start = offset + (4 if multipart else 0)  # multi-part chunks begin with the part
            y, size = struct.unpack_from("<ii", buf, start)
            data = buf[start + 8:start + 8 + size]
            rows = min(lines, y1 + 1 - y)
            if size < rows * row_bytes:  # a chunk that did not compress is stored raw
                data = _unzip(data)
            cursor = 0
            for row in range(y - y0, y - y0 + rows):
                for name, dtype in channels:
                    planes[name][row] = np.frombuffer(data, dtype, width, cursor)
                    cursor += width * dtype.itemsize
        for name, plane in planes.items():
            images[name] = plane.astype(np.float32)
    return images


def set_multilayer_exr(scene, codec="ZIP"):
    """Output settings for a 32-bit multilayer OpenEXR (Blender 5.0: a media type first)."""
    settings = scene.render.image_settings
    if hasattr(settings, "media_type"):
        settings.media_type = "MULTI_LAYER_IMAGE"
    settings.file_format = "OPEN_EXR_MULTILAYER"
    settings.color_depth = "32"
    settings.exr_codec = codec


def render_layers(scene, path):
    """F12 into a 32-bit multilayer EXR; every channel, rows top to bottom."""
    import bpy

    set_multilayer_exr(scene)
    scene.render.filepath = str(path)
    scene.render.use_file_extension = False
    bpy.ops.render.render(write_still=True)
    return read_exr(path)


def set_single_layer_exr(scene):
    """32-bit single-layer OpenEXR output (the Combined pass), after any media type."""
    from .cycles import set_exr_output

    if hasattr(scene.render.image_settings, "media_type"):
        scene.render.image_settings.media_type = "IMAGE"
    set_exr_output(scene)


def set_png_output(scene, mode="RGB"):
    """8-bit PNG output (after a multilayer EXR the media type must go back to IMAGE, and
    the colour depth to 8: a '16' left over would write a 16-bit PNG)."""
    settings = scene.render.image_settings
    if hasattr(settings, "media_type"):
        settings.media_type = "IMAGE"
    settings.file_format = "PNG"
    settings.color_mode = mode
    settings.color_depth = "8"


def compositor_output(scene, name, socket_of):
    """Composite `scene`'s renders through a new tree: a Render Layers node, whose output
    socket_of(node) picks, sent to the composited image. Returns (tree, Render Layers node).
    Blender 5.0 composites through a node group in scene.compositing_node_group, its Image
    output the result; Blender 4.2 has no such property: the scene's own tree
    (scene.node_tree once use_nodes is on, emptied) and a Composite node."""
    import bpy

    if hasattr(scene, "compositing_node_group"):
        tree = bpy.data.node_groups.new(name, "CompositorNodeTree")
        scene.compositing_node_group = tree
    else:
        scene.use_nodes = True
        tree = scene.node_tree
        tree.nodes.clear()
    node = tree.nodes.new("CompositorNodeRLayers")
    if socket_of is None:
        return tree, node
    if hasattr(scene, "compositing_node_group"):
        tree.interface.new_socket("Image", in_out="OUTPUT", socket_type="NodeSocketColor")
        output = tree.nodes.new("NodeGroupOutput")
    else:
        output = tree.nodes.new("CompositorNodeComposite")
    tree.links.new(socket_of(node), output.inputs[0])
    return tree, node
