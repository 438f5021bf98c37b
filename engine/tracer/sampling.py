"""Where camera samples go: jittered strata inside pixels, and the edges that earn them.

Random numbers come from a counter-based hash of (seed, pixel, stratum, dimension), not from
a generator's state, so a sample's position depends only on which sample it is: the image is
the same bit for bit whatever the thread count, the band size or the order bands finish in.
"""

import numpy as np

_MASK = np.uint64(0xFFFFFFFFFFFFFFFF)


def mix64(x):
    """SplitMix64's finaliser (Steele, Lea and Flood, "Fast splittable pseudorandom number
    generators", OOPSLA 2014) on uint64 arrays or scalars: every output bit depends on every
    input bit. The one finaliser of the tracer's counter-based hashes."""
    with np.errstate(over="ignore"):
        x = x ^ (x >> np.uint64(30))
        x = (x * np.uint64(0xBF58476D1CE4E5B9)) & _MASK
        x ^= x >> np.uint64(27)
        x = (x * np.uint64(0x94D049BB133111EB)) & _MASK
        x ^= x >> np.uint64(31)
    return x


def hash64(seed, pixel, stratum, dimension):
    """A 64-bit mix of the four integers (mix64 of their weighted sum), uint64."""
    with np.errstate(over="ignore"):
        x = (np.uint64(seed) * np.uint64(0x9E3779B97F4A7C15)
             + np.asarray(pixel, np.uint64) * np.uint64(0xBF58476D1CE4E5B9)
             + np.asarray(stratum, np.uint64) * np.uint64(0x94D049BB133111EB)
             + np.uint64(dimension) * np.uint64(0xD6E8FEB86659FD93)) & _MASK
    return mix64(x)


def top_fraction(x):
    """The top 24 bits of uint64 hashes as a float32-exact fraction: strictly below 1."""
    return (x >> np.uint64(40)).astype(np.float64) * (1.0 / (1 << 24))


def hash_uniform(seed, pixel, stratum, dimension):
    """Uniform floats in [0, 1) from a 64-bit mix of the four integers (hash64)."""
    return top_fraction(hash64(seed, pixel, stratum, dimension))


def frame_seed(seed, frame):
    """The seed of one frame of an animation: (seed, frame) mixed by mix64, so consecutive
    frames get unrelated jitter and a frame renders the same whenever it is rendered.
    Negative frames wrap to 64 bits."""
    mask = (1 << 64) - 1
    x = (int(seed) * 0x9E3779B97F4A7C15 + (int(frame) & mask) * 0xD1B54A32D192ED03) & mask
    return int(mix64(np.uint64(x)))


def jittered_positions(px0, py0, pixel_ids, n, seed):
    """Film positions of n x n jittered samples in each pixel (lower-left corner px0, py0,
    pixel_ids identifying the pixel in the frame), one per stratum: stratum (i, j) covers
    [i/n, (i+1)/n) x [j/n, (j+1)/n) of the pixel (Cook, "Stochastic sampling in computer
    graphics", 1986). Returns (px, py, stratum), each (n*n*len(pixels),), stratum-major."""
    count = len(pixel_ids)
    strata = np.repeat(np.arange(n * n), count)
    ids = np.tile(pixel_ids, n * n)
    i, j = strata % n, strata // n
    jx = hash_uniform(seed, ids, strata, 0)
    jy = hash_uniform(seed, ids, strata, 1)
    px = np.tile(px0, n * n) + (i + jx) / n
    py = np.tile(py0, n * n) + (j + jy) / n
    return px, py, strata


# Hash dimensions of the lens sample (issue 18's reservation): 0 and 1 are the pixel jitter.
LENS_DIMENSIONS = (2, 3)


def lens_positions(pixel_ids, n, seed):
    """Lens samples (u, v) in [0, 1)^2 for the n x n strata of each pixel, in
    jittered_positions' order (stratum-major): the lens square is cut into n x n strata as
    well, and each pixel deals its lens strata to its pixel strata in an order of its own,
    so every pixel covers the whole lens once per n x n samples while its pixel position
    and its lens position stay uncorrelated (Cook 1986; pbrt's decorrelated 2-D strata).
    The order is a per-pixel sort of the low 40 bits of the dimension-2 hashes; the jitter
    inside a lens stratum is the top 24 bits of dimensions 2 and 3."""
    count = len(pixel_ids)
    strata = np.repeat(np.arange(n * n), count)
    ids = np.tile(np.asarray(pixel_ids, np.int64), n * n)
    x = hash64(seed, ids, strata, LENS_DIMENSIONS[0])
    jv = hash_uniform(seed, ids, strata, LENS_DIMENSIONS[1])
    keys = (x & np.uint64((1 << 40) - 1)).reshape(n * n, count)
    lens_stratum = np.argsort(keys, axis=0, kind="stable").reshape(-1)
    u = (lens_stratum % n + top_fraction(x)) / n
    v = (lens_stratum // n + jv) / n
    return u, v


def dilate(mask, radius):
    """A (rows, columns) boolean mask grown by `radius` pixels in x and y (a square
    structuring element), by running sums along each axis: O(pixels) whatever the radius."""
    radius = int(radius)
    if radius <= 0 or not mask.any():
        return mask
    grown = mask
    for axis in (0, 1):
        size = grown.shape[axis]
        sums = np.cumsum(grown, axis=axis, dtype=np.int32)
        sums = np.concatenate([np.zeros_like(np.take(sums, [0], axis=axis)), sums], axis=axis)
        index = np.arange(size)
        upper = np.take(sums, np.minimum(index + radius, size - 1) + 1, axis=axis)
        lower = np.take(sums, np.maximum(index - radius, 0), axis=axis)
        grown = upper > lower
    return grown


# Neighbour pairs compared: right, up, and both diagonals (8-connected), so a pixel that an
# edge crosses only at a corner is refined too.
NEIGHBOUR_OFFSETS = ((0, 1), (1, 0), (1, 1), (1, -1))


def pair_slices(dy, dx):
    """Slices a, b of a (rows, columns) grid such that b is a's neighbour at (dy, dx)."""
    def axis(d):
        if d > 0:
            return slice(None, -d), slice(d, None)
        if d < 0:
            return slice(-d, None), slice(None, d)
        return slice(None), slice(None)
    (ya, yb), (xa, xb) = axis(dy), axis(dx)
    return (ya, xa), (yb, xb)


# Rows of the first pass compared at a time: the window's buffers stay in the cache, and
# edge detection of a 3840 x 2160 frame needs a few megabytes, not a gigabyte.
EDGE_WINDOW_ROWS = 64


def edge_pixels(width, height, colour, object_id, depth, normal, threshold,
                material=None, depth_ratio=0.1, normal_cos=0.9, count=None):
    """Pixels (width x height, rows bottom to top) that lie next to an edge of the first
    pass: an 8-connected neighbour hit a different object or material, or a depth that
    differs by more than depth_ratio of the nearer one, or a normal turned by more than
    acos(normal_cos), or a colour differing by more than `threshold` in any channel
    (Mitchell, "Generating antialiased images at low sampling densities", SIGGRAPH 1987,
    per-channel contrast). Both pixels of such a pair are marked. Colours are compared
    after clipping to [0, 1], in the linear light the film holds.

    Windows of EDGE_WINDOW_ROWS + 1 rows overlapping by one row: every vertical and
    diagonal pair lies in exactly one window, so the result is the whole frame's. With
    `count`, colour holds the film's sums and is averaged window by window (no frame-sized
    mean colour)."""
    c = colour.reshape(3, height, width)
    samples = count.reshape(height, width) if count is not None else None
    obj = object_id.reshape(height, width)
    mat = material.reshape(height, width) if material is not None else None
    z = depth.reshape(height, width)
    nrm = normal.reshape(3, height, width)
    edge = np.zeros((height, width), bool)
    for y0 in range(0, max(1, height - 1), EDGE_WINDOW_ROWS):
        rows = slice(y0, min(y0 + EDGE_WINDOW_ROWS + 1, height))
        window = c[:, rows]
        if samples is not None:
            window = window / np.maximum(samples[rows], np.float32(1.0))
        edge[rows] |= _window_edges(np.clip(window, 0.0, 1.0), obj[rows],
                                    None if mat is None else mat[rows], z[rows],
                                    nrm[:, rows], threshold, depth_ratio, normal_cos)
    return edge.reshape(-1)


def _window_edges(c, obj, mat, z, nrm, threshold, depth_ratio, normal_cos):
    """edge_pixels' criteria on one window of rows (arrays (rows, width), (3, rows, width))."""
    edge = np.zeros(obj.shape, bool)
    hit = obj >= 0
    for dy, dx in NEIGHBOUR_OFFSETS:
        a, b = pair_slices(dy, dx)
        if obj[a].size == 0:
            continue
        differs = obj[a] != obj[b]
        if mat is not None:
            differs |= mat[a] != mat[b]
        za, zb = z[a], z[b]
        with np.errstate(invalid="ignore"):
            differs |= np.abs(za - zb) > depth_ratio * np.minimum(za, zb)
        turned = (nrm[0][a] * nrm[0][b] + nrm[1][a] * nrm[1][b] + nrm[2][a] * nrm[2][b]
                  ) < normal_cos
        differs |= turned & hit[a] & hit[b]
        for k in range(3):
            differs |= np.abs(c[k][a] - c[k][b]) > threshold
        edge[a] |= differs
        edge[b] |= differs
    return edge
