"""The film: sample accumulation into pixels and the passes read from it.

Samples are added in strata: one call adds at most one sample to each pixel, so plain fancy
indexing (or a slice, for a whole band) accumulates without np.add.at. Colours are averaged
in linear light; Blender's view transform runs afterwards, on the RenderResult.
"""

import os

import numpy as np

from .depth import BACKGROUND_DEPTH

# Bytes per pixel of the film: colour sums, alpha, count, depth (16 + 12), the adaptive first
# pass (object, material, normal: 20), and the float32 RGBA Blender's result keeps (16).
BYTES_PER_PIXEL = 64


def physical_memory():
    """Bytes of RAM on this machine, or None where the OS does not say."""
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (AttributeError, ValueError, OSError):
        return None


# The Normal pass: its float32 XYZ sums, and Blender's copy of the pass.
NORMAL_BYTES_PER_PIXEL = 24


def check_film_fits(width, height, memory=None, passes=frozenset()):
    """Raise MemoryError with what to change when the film alone would take more than half
    of the machine's memory, before anything is allocated."""
    memory = physical_memory() if memory is None else memory
    per_pixel = BYTES_PER_PIXEL + (NORMAL_BYTES_PER_PIXEL if "NORMAL" in passes else 0)
    need = int(width) * int(height) * per_pixel
    if memory and need > memory // 2:
        raise MemoryError(
            f"a {width} x {height} render needs about {need / 2**30:.1f} GiB for its film, "
            f"more than half of this machine's {memory / 2**30:.1f} GiB; lower the "
            "resolution (or its percentage) or render a region")


class Film:
    """Pixel buffers of a rectangle (x0, y0, x1, y1) of the frame, rows bottom to top.

    passes: the optional passes to accumulate (Settings.passes); "NORMAL" keeps the sum of
    the camera samples' shading normals."""

    def __init__(self, region, passes=frozenset()):
        self.region = tuple(int(c) for c in region)
        x0, y0, x1, y1 = self.region
        self.width, self.height = x1 - x0, y1 - y0
        check_film_fits(self.width, self.height, passes=passes)
        n = self.width * self.height
        self.rgb_sum = np.zeros((3, n), np.float32)
        self.alpha_sum = np.zeros(n, np.float32)
        self.count = np.zeros(n, np.float32)
        self.depth = np.full(n, np.inf, np.float32)
        # Cycles' Normal pass (kernel/film/data_passes.h) adds each sample's world-space
        # shading normal at the first hit and nothing for a miss, then divides by the
        # sample count: averaged over anti-aliasing samples, shorter than 1 at silhouettes.
        self.normal_sum = np.zeros((3, n), np.float32) if "NORMAL" in passes else None
        # The first pass of adaptive sampling, what edge detection compares (allocated by
        # keep_first_pass only when anti-aliasing is adaptive).
        self.object_id = None
        self.normal = None
        self.material = None

    @property
    def pixel_count(self):
        return self.width * self.height

    def indices(self, pixels):
        """Film indices of `pixels` (a slice or an index array), without a frame-sized
        arange."""
        if isinstance(pixels, slice):
            return np.arange(*pixels.indices(self.pixel_count))
        return np.asarray(pixels)

    def frame_pixel_ids(self, pixels):
        """Frame-wide pixel numbers (y * frame width + x) of film pixels: what seeds their
        jitter, so sample positions do not depend on the region or the band layout."""
        x0, y0 = self.region[:2]
        index = self.indices(pixels)
        return (index // self.width + y0) * 65536 + index % self.width + x0

    def pixel_corners(self, pixels):
        """Film coordinates of the lower-left corners of film pixels."""
        x0, y0 = self.region[:2]
        index = self.indices(pixels)
        return (index % self.width + x0).astype(np.float64), \
            (index // self.width + y0).astype(np.float64)

    def allocate_first_pass(self):
        """Buffers of the adaptive first pass; allocated once, before threads write bands
        (a lazy allocation from the first worker raced with the second)."""
        self.object_id = np.full(self.pixel_count, -1, np.int32)
        self.normal = np.zeros((3, self.pixel_count), np.float32)
        self.material = np.full(self.pixel_count, -1, np.int32)

    def keep_first_pass(self, pixels, samples):
        self.object_id[pixels] = samples.object_id
        self.material[pixels] = samples.material
        self.normal[:, pixels] = samples.normal

    def reset(self, pixels):
        """Forget the samples of `pixels` (adaptive refinement replaces the first-pass sample
        with n x n stratified ones, so the estimate stays unbiased). Depth is kept: it is the
        nearest sample's, and refinement only adds samples to compare with."""
        self.rgb_sum[:, pixels] = 0.0
        self.alpha_sum[pixels] = 0.0
        self.count[pixels] = 0.0
        if self.normal_sum is not None:
            self.normal_sum[:, pixels] = 0.0

    def mean_rgb(self):
        return self.rgb_sum / np.maximum(self.count, 1.0)

    def pixel_index(self, px, py):
        """Row-major index of the pixel containing each film point."""
        x0, y0 = self.region[:2]
        ix = np.clip(np.floor(px).astype(np.int64) - x0, 0, self.width - 1)
        iy = np.clip(np.floor(py).astype(np.int64) - y0, 0, self.height - 1)
        return iy * self.width + ix

    def band(self, y0, y1):
        """The pixels of frame rows [y0, y1) across the whole film width, as a slice."""
        oy = self.region[1]
        return slice((y0 - oy) * self.width, (y1 - oy) * self.width)

    def add_stratum(self, pixels, samples):
        """Add one sample to each pixel in `pixels` (an index array that does not repeat, or
        a slice)."""
        for c in range(3):  # row by row: a 2-D fancy add costs three times as much
            self.rgb_sum[c][pixels] += samples.rgb[c]
        self.alpha_sum[pixels] += samples.alpha
        self.count[pixels] += 1.0
        if self.normal_sum is not None:
            self.normal_sum[:, pixels] += samples.normal
        # A pixel's depth is its nearest sample: never a blend of a foreground and a
        # background depth into a value that is neither (docs/depth.md).
        self.depth[pixels] = np.minimum(self.depth[pixels], samples.depth)

    def alpha(self, pixels=slice(None)):
        """Averaged alpha (N,) float32 of the given pixels."""
        return self.alpha_sum[pixels] / np.maximum(self.count[pixels], 1.0)

    def depth_pass(self, pixels=slice(None)):
        """Blender's Depth pass of the given pixels, (N, 1) float32: distance along the
        camera axis, and BACKGROUND_DEPTH (1e10, what Cycles writes) where nothing was hit."""
        depth = self.depth[pixels]
        return np.where(np.isfinite(depth), depth, np.float32(BACKGROUND_DEPTH))[:, None]

    def normal_pass(self, pixels=slice(None)):
        """Blender's Normal pass of the given pixels, (N, 3) float32: the mean world-space
        shading normal of the pixel's samples, a miss counting as zero (as Cycles)."""
        inv = 1.0 / np.maximum(self.count[pixels], 1.0)
        return np.ascontiguousarray((self.normal_sum[:, pixels] * inv).T)

    def samples_pass(self, pixels=slice(None)):
        """The `Lumina Samples` pass: samples each pixel received, (N, 1) float32."""
        return self.count[pixels][:, None].copy()

    def rgba(self, pixels=slice(None)):
        """Averaged RGBA as float32 (N, 4) of the given pixels (all by default)."""
        inv = 1.0 / np.maximum(self.count[pixels], 1.0)
        out = np.empty((len(inv), 4), np.float32)
        # A channel at a time into its column: the (3, N) product and its transposed copy
        # took 4x as long, and F12 writes every band this way in Blender's process.
        for c in range(3):
            np.multiply(self.rgb_sum[c, pixels], inv, out=out[:, c])
        np.multiply(self.alpha_sum[pixels], inv, out=out[:, 3])
        return out
