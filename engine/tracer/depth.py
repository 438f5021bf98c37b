"""The 8-bit depth map: a float depth encoded in 256 grey levels and decoded back, the
error that costs, and the grey values that survive Blender's colour management exactly.

Pure numpy (no bpy): the render engine, the tests and the benchmark call the same functions.

Depth is the distance along the camera's viewing axis (Cycles' Depth pass: camera-space z
of the hit point, for perspective and orthographic cameras alike). Levels are integers
0..255; by default near is white (255) and far is black (0).

Encodings (x is the normalised value, 1 at near and 0 at far; level = round(255 x)):

    LINEAR   x = (far - z) / (far - near)
    INVERSE  x = (1/z - 1/far) / (1/near - 1/far)

Rounding to the nearest level is off by at most half a quantisation step in x, so after
decode_depth(encode_depth(z)) the error is bounded (docs/depth.md derives and measures it):

    LINEAR   |z' - z| <= (far - near) / 255 / 2                      (scene units, any z)
    INVERSE  |1/z' - 1/z| <= d = (1/near - 1/far) / 255 / 2           (in 1/z), hence
             |z' - z| <= z^2 d / (1 - z d)  ~=  z^2 d                 (grows as z^2)

Misses (no geometry: inf in the film, 1e10 in Blender's Depth pass) and depths beyond far
encode as far (black; white when inverted); depths nearer than near encode as near. A
decoded far level therefore means "at far or beyond"; the Depth pass, or the alpha of a
transparent film, tells a miss apart.
"""

import numpy as np

LEVELS = 255  # the largest 8-bit level
ENCODINGS = ("LINEAR", "INVERSE")

# What Cycles writes in its Depth pass where a pixel sees no geometry (measured with
# bpy 5.0.1: every background pixel holds exactly 1e10, which float32 represents exactly).
BACKGROUND_DEPTH = 1e10


def is_miss(depth):
    """True where a depth is no geometry: not finite, or Blender's background value."""
    depth = np.asarray(depth)
    return ~np.isfinite(depth) | (depth >= BACKGROUND_DEPTH)


def check_range(near, far, encoding):
    """Raise ValueError with a sentence that says what to fix, for an unusable range."""
    if encoding not in ENCODINGS:
        raise ValueError(f"unknown depth encoding {encoding!r}; use one of {ENCODINGS}")
    if not (np.isfinite(near) and np.isfinite(far)):
        raise ValueError("the depth map's near and far must be finite")
    if encoding == "INVERSE" and near <= 0.0:
        raise ValueError(f"the inverse depth map's near ({near:g}) must be greater than 0; "
                         "raise Render Properties > Depth > Near or turn Automatic Range on")
    if far < near:
        raise ValueError(f"the depth map's far ({far:g}) must not be nearer than its near "
                         f"({near:g}); swap them or turn Automatic Range on")


def normalised_depth(depth, near, far, encoding="LINEAR"):
    """x in [0, 1]: 1 at (or nearer than) near, 0 at far, beyond far and on misses; float64.
    A zero-width range (near == far, e.g. one plane facing the camera) maps every depth up to
    near to 1 and the rest to 0."""
    check_range(near, far, encoding)
    z = np.asarray(depth, np.float64)
    miss = is_miss(z)
    z = np.where(miss, far, z)
    if far == near:
        x = (z <= near).astype(np.float64)
    elif encoding == "LINEAR":
        x = (far - z) / (far - near)
    else:
        with np.errstate(divide="ignore"):
            x = (1.0 / np.maximum(z, near) - 1.0 / far) / (1.0 / near - 1.0 / far)
    x = np.clip(x, 0.0, 1.0)
    return np.where(miss, 0.0, x)


def encode_depth(depth, near, far, encoding="LINEAR", invert=False):
    """Depths (any shape) to 8-bit levels (uint8, same shape): round(255 x), x from
    normalised_depth; near is 255 and far 0, or the reverse when invert is True."""
    levels = np.rint(normalised_depth(depth, near, far, encoding) * LEVELS).astype(np.uint8)
    return LEVELS - levels if invert else levels


def decode_depth(value, near, far, encoding="LINEAR", invert=False):
    """8-bit levels (integers 0..255, or floats on the same scale) back to depths, float64.

    Pass the same near, far, encoding and invert the map was encoded with: invert=True
    undoes the inversion here, so callers never flip levels themselves. The far level
    decodes to far (misses were encoded there too). To decode a PNG read as floats in 0..1
    (bpy image.pixels), pass round(pixels * 255).
    """
    check_range(near, far, encoding)
    level = np.asarray(value, np.float64)
    if invert:
        level = LEVELS - level
    x = np.clip(level / LEVELS, 0.0, 1.0)
    if encoding == "LINEAR":
        return far - x * (far - near)
    return 1.0 / (1.0 / far + x * (1.0 / near - 1.0 / far))


def auto_depth_range(depth):
    """(near, far): the nearest and farthest depth of visible geometry (misses ignored), as
    Python floats, or None when no pixel sees any geometry."""
    z = np.asarray(depth)
    z = z[~is_miss(z)]
    if z.size == 0:
        return None
    return float(z.min()), float(z.max())


def quantisation_step(near, far, encoding="LINEAR"):
    """One level's width: in scene units (LINEAR) or in 1/z (INVERSE)."""
    check_range(near, far, encoding)
    if encoding == "LINEAR":
        return (far - near) / LEVELS
    return (1.0 / near - 1.0 / far) / LEVELS


def error_bound(depth, near, far, encoding="LINEAR"):
    """The largest |decode(encode(z)) - z| any depth z in [near, far] can have (float64,
    the shape of depth); depths outside [near, far] are clamped first.

    Half a step h of the encoded quantity, and a decoded value never leaves [near, far]:
    LINEAR: h = (far - near) / 510 for every z (less within h of either end).
    INVERSE: 1/z' lies within d = (1/near - 1/far) / 510 of 1/z, so z' lies between
    1 / (1/z + d) and 1 / (1/z - d): z - z' <= z^2 d / (1 + z d) and
    z' - z <= z^2 d / (1 - z d) (no bound from this side once z d >= 1).
    """
    z = np.clip(np.asarray(depth, np.float64), near, far)
    h = quantisation_step(near, far, encoding) / 2.0
    if encoding == "LINEAR":
        below = np.full_like(z, h)
        above = np.full_like(z, h)
    else:
        zd = z * h
        below = z * zd / (1.0 + zd)
        with np.errstate(divide="ignore"):
            above = np.where(zd < 1.0, z * zd / np.maximum(1.0 - zd, 1e-300), np.inf)
    return np.maximum(np.minimum(below, z - near), np.minimum(above, far - z))


def sup_error_bound(near, far, encoding="LINEAR"):
    """(absolute, relative): the suprema over z in [near, far] of error_bound(z) and of
    error_bound(z) / z, in closed form.

    LINEAR: h = (far - near) / 510 everywhere, so h, and h / near at z = near.
    INVERSE: z^2 d / (1 - z d) grows until it meets far - z, at z* = far / (1 + far d):
    there the bound is far^2 d / (1 + far d) and the relative bound far d.
    Both relative suprema are (far / near - 1) / 510: LINEAR at near, INVERSE near far.
    """
    if far == near:
        return 0.0, 0.0
    h = quantisation_step(near, far, encoding) / 2.0
    if encoding == "LINEAR":
        return h, h / near
    return far * far * h / (1.0 + far * h), far * h


# --- grey values that survive Blender's view transform ----------------------------------

# The display transfer function a view transform applies to in-range greys, by
# (view transform, display device); measured with bpy 5.0.1 by saving every level through
# the transform and reading the PNG back (docs/depth.md): Raw leaves values alone, Standard
# applies the display's encoding. Anything else (AgX, Filmic, Khronos PBR Neutral, False
# Color, HDR displays) is not a per-channel invertible curve on [0, 1].
IDENTITY, SRGB, GAMMA_24 = "IDENTITY", "SRGB", "GAMMA_2.4"
STANDARD_DISPLAYS = {"sRGB": SRGB, "Display P3": SRGB, "Rec.1886": GAMMA_24,
                     "Rec.2020": GAMMA_24}


def display_transfer(view_transform, display_device):
    """IDENTITY, SRGB or GAMMA_2.4 for the view transforms that an 8-bit level survives
    exactly, or None."""
    if view_transform == "Raw":
        return IDENTITY
    if view_transform == "Standard":
        return STANDARD_DISPLAYS.get(display_device)
    return None


def levels_to_scene_linear(levels, transfer):
    """The scene-linear grey that the view transform with this transfer turns back into
    exactly level / 255 (the centre of the 8-bit rounding interval), float32."""
    v = np.asarray(levels, np.float64) / LEVELS
    if transfer == SRGB:
        linear = np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)
    elif transfer == GAMMA_24:
        linear = v ** 2.4
    else:
        linear = v
    return linear.astype(np.float32)


def exact_output_problems(view_transform, display_device, look="None", exposure=0.0,
                          gamma=1.0, use_curve_mapping=False, dither=0.0):
    """What stops an 8-bit file of the depth map from holding exactly the encoded levels:
    (label, sentence) pairs, a short label for the panel and a sentence naming the setting
    to change for the render's warning; empty when nothing does."""
    problems = []
    if display_transfer(view_transform, display_device) is None:
        problems.append((f"View Transform {view_transform} ({display_device})",
                         f"the view transform '{view_transform}' on the '{display_device}' "
                         "display changes the grey levels; set Color Management > View "
                         "Transform to Standard"))
    if look not in ("None", ""):
        problems.append((f"Look {look}", f"the look '{look}' changes the grey levels; set "
                                         "Color Management > Look to None"))
    if exposure != 0.0 or gamma != 1.0:
        problems.append(("Exposure / Gamma", "set Color Management > Exposure to 0 and "
                                             "Gamma to 1"))
    if use_curve_mapping:
        problems.append(("Curves", "Color Management curves change the grey levels; turn "
                                   "them off"))
    if dither > 0.0:
        problems.append((f"Dither {dither:g}", f"dither ({dither:g}) adds noise to 8-bit "
                                               "files; set Output Properties > Post "
                                               "Processing > Dither to 0"))
    return problems


class DepthMapEncoder:
    """Turns film depths into the Combined pass of the 'DEPTH' output: grey RGBA whose 8-bit
    file holds the encoded levels. With an automatic range, the range is the visible
    geometry's over the pixels seen so far (observe), final once every band is done."""

    def __init__(self, settings, transfer=SRGB):
        self.encoding = settings.depth_encoding
        self.invert = bool(settings.depth_invert)
        self.auto = bool(settings.depth_auto)
        self.transfer = transfer or SRGB
        self.fixed = (float(settings.depth_near), float(settings.depth_far))
        self._seen = None
        if not self.auto:
            check_range(*self.fixed, self.encoding)

    def observe(self, depth):
        """Widen the automatic range by the geometry in these depths."""
        found = auto_depth_range(depth)
        if found is not None:
            lo, hi = found if self._seen is None else (min(self._seen[0], found[0]),
                                                       max(self._seen[1], found[1]))
            self._seen = (lo, hi)

    @property
    def range(self):
        """(near, far) in use: the fixed one, or the visible geometry's (the fixed one while
        nothing has been seen)."""
        if self.auto and self._seen is not None:
            return self._seen
        return self.fixed if not self.auto else (1.0, 1.0)

    def levels(self, depth):
        near, far = self.range
        return encode_depth(depth, near, far, self.encoding, self.invert)

    def rgba(self, depth, alpha=None):
        """(N, 4) float32: r = g = b = the scene-linear grey of each pixel's level, alpha 1
        (or the film's alpha, where film_transparent leaves misses at 0: transparent
        black, premultiplied)."""
        grey = levels_to_scene_linear(self.levels(depth), self.transfer)
        out = np.empty((len(grey), 4), np.float32)
        a = np.ones(len(grey), np.float32) if alpha is None else np.asarray(alpha, np.float32)
        out[:, :3] = (grey * a)[:, None]
        out[:, 3] = a
        return out
