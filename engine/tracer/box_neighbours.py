"""Where instance boxes reach into one another, so the instance walk can leave a box
without asking Embree (docs/instancing.md, "Leaving a box without a query").

A ray that enters proxy A lies inside A's box until it leaves it, and any other proxy face
on that stretch belongs to a box reaching into A's. `intrusions` bounds, in A's object
space, where the others reach in (empty: A is alone); when the ray's stretch misses that
box, the walk needs no proxy query to confirm a hit found in A, nor to find A's own exit
face. Each box is A's object-space bounding box padded (`padded_boxes`), so that its world
image holds A's proxy with Embree's float32 rounding and the walk's step past a face to
spare.

Measured against pair tests of each ray against each overlapping box (world axis-aligned
boxes, 3.3 a box in the benchmark's grid): a pair test costs about 0.1 us, a proxy query
0.25-0.4 us with its bookkeeping, and with the pairs the walk got slower (0.78 against
0.70 s CPU); one intrusion box a box, tested in its own object space where the walk has
the ray already, replaced them.
"""

import numpy as np

from .spheres import matrix_rows, transform_rays

# Above this many boxes sharing one x interval the sweep is not run (its cost grows with
# it, and a scatter that dense has hardly a lone box): no box is called alone.
SWEEP_MAX_RUN = 128
# Above this many candidate pairs a box (a grid crowd has about 3) the boxes are too
# crowded for shortcuts to pay: no box is called alone.
MAX_PAIRS_PER_BOX = 16
PAIR_CHUNK = 1 << 16


def padded_boxes(low, high, prototype, world_to_object, pad):
    """(low, high) (P, 3) prototype object-space boxes (low, high (P, 3)) grown by `pad`
    world units in every instance's object space (its inverse matrix's largest row norm,
    times sqrt(3) for a pad along any direction; the largest over the prototype's
    instances, so one box a prototype serves all its instances)."""
    linear = world_to_object[:, :3, :3]
    grow = np.zeros(len(low))
    np.maximum.at(grow, prototype, pad * np.sqrt(3.0) * np.linalg.norm(linear, axis=2).max(
        axis=1))
    return low - grow[:, None], high + grow[:, None]


def box_corners(low, high):
    """(I, 8, 3) corners of boxes (I, 3): corner c takes high on axis i where bit i of c."""
    bits = np.array([[(c >> i) & 1 for i in range(3)] for c in range(8)], bool)
    return np.where(bits[None], high[:, None, :], low[:, None, :])


def placed_corners(low, high, object_to_world):
    """(P, 8, 3) world corners of object boxes (low, high (P, 3)) under their matrices
    (the instances' proxies, instances.proxy_corners, and the intrusions' pairs)."""
    m = object_to_world
    # Batched matmul: einsum took 2 s for 100 000 boxes.
    return box_corners(low, high) @ m[:, :3, :3].transpose(0, 2, 1) + m[:, None, :3, 3]


def world_boxes(low, high, object_to_world):
    """(low, high) (I, 3) world axis-aligned boxes of object boxes under their matrices:
    the centre placed, the half size through the matrix's absolute values (exact for a
    parallelepiped, and no (I, 8, 3) corners for a scatter of 100 000)."""
    linear = object_to_world[:, :3, :3]
    centre = (linear * (0.5 * (low + high))[:, None, :]).sum(axis=2) + object_to_world[:, :3, 3]
    half = (np.abs(linear) * (0.5 * (high - low))[:, None, :]).sum(axis=2)
    return centre - half, centre + half


def intrusions(low, high, object_to_world, world_to_object):
    """(low, high) (I, 3): in instance i's object space, the axis-aligned box holding every
    other instance's padded box where it reaches into i's (low, high (I, 3): the padded
    object boxes, placed by their matrices); empty (low > high) for a box that overlaps no
    other. Candidates are the pairs whose world axis-aligned boxes overlap (a sweep along
    x); a pair is apart when one box's corners, taken into the other's object space, have
    an axis-aligned box outside it (a face of either box then separates them); otherwise
    each box's corners taken into the other's space, clipped to it, bound the intrusion.
    Too dense to sweep, or more than MAX_PAIRS_PER_BOX candidates a box: every box's
    intrusion is the whole box (no shortcuts; a scatter that dense has hardly a lone box).
    The pairs are taken PAIR_CHUNK at a time (their corners are 24 floats each)."""
    n = len(low)
    first, second = overlapping_pairs(*world_boxes(low, high, object_to_world),
                                      SWEEP_MAX_RUN)
    if first is None or len(first) > MAX_PAIRS_PER_BOX * n:
        return low.copy(), high.copy()
    in_low, in_high = np.full((n, 3), np.inf), np.full((n, 3), -np.inf)
    rows = matrix_rows(world_to_object)
    corners = placed_corners(low, high, object_to_world)  # once a box, not once a pair
    for s in range(0, len(first), PAIR_CHUNK):
        a, b = first[s:s + PAIR_CHUNK], second[s:s + PAIR_CHUNK]
        into_a = reach_into(corners[b], rows, a, low, high)
        into_b = reach_into(corners[a], rows, b, low, high)
        overlap = nonempty(*into_a) & nonempty(*into_b)
        for box, (lo, hi) in ((a, into_a), (b, into_b)):
            np.minimum.at(in_low, box[overlap], lo[overlap])
            np.maximum.at(in_high, box[overlap], hi[overlap])
    return in_low, in_high


def nonempty(low, high):
    """Whether each box (P, 3) holds a point."""
    return (low <= high).all(axis=1)


def reach_into(corners, rows, into, low, high):
    """The axis-aligned box (P, 3) low and high of each pair's world corners (P, 8, 3)
    taken into the object space of instance `into` (P,) (world-to-object rows,
    matrix_rows), clipped to that instance's box (low, high (I, 3)): empty where apart."""
    p = len(into)
    o = corners.transpose(2, 0, 1).reshape(3, -1)  # (3, P * 8), pair-major
    m = np.repeat(np.take(rows, into, axis=1), 8, axis=1)
    local = transform_rays(m, o, np.zeros_like(o))[0].reshape(3, p, 8)
    return (np.maximum(local.min(axis=2).T, low[into]),
            np.minimum(local.max(axis=2).T, high[into]))


def overlapping_pairs(low, high, max_run=None):
    """(first, second) indices of every pair of overlapping boxes (low, high (I, 3)), boxes
    that touch included; (None, None) when more than max_run (None: no limit) boxes share
    one x interval. The instance boxes' intrusions and the spheres' isolated proxies
    (spheres.isolated_proxies) both start from it. Sort and sweep along
    x: only pairs whose x intervals overlap are compared, one whole-array test per
    distance k in the sorted order."""
    n = len(low)
    order = np.argsort(low[:, 0], kind="stable")
    # Sorted by low x, the boxes i + 1 ... reach[i] - 1 start before box i ends in x.
    reach = np.searchsorted(low[order, 0], high[order, 0], side="right")
    longest = int((reach - np.arange(n)).max(initial=1))
    if max_run is not None and longest > max_run:
        return None, None
    lo, hi = low[order], high[order]
    firsts, seconds = [np.zeros(0, np.int64)], [np.zeros(0, np.int64)]
    ly, lz, hy, hz = (np.ascontiguousarray(a) for a in (lo[:, 1], lo[:, 2], hi[:, 1],
                                                         hi[:, 2]))
    for k in range(1, longest):
        # Box i against box i + k, for every i whose x interval reaches that far.
        m = n - k
        touch = (np.arange(m) + k < reach[:m]) & (ly[k:] <= hy[:m]) & (hy[k:] >= ly[:m]) \
            & (lz[k:] <= hz[:m]) & (hz[k:] >= lz[:m])
        i = np.flatnonzero(touch)
        firsts.append(order[i])
        seconds.append(order[i + k])
    return np.concatenate(firsts), np.concatenate(seconds)


def slab_crossings(low, high, o, d):
    """(nearer, farther) (3, P): per axis, the ray parameters where each (3, P) ray
    o + t d crosses the two planes of its box [low, high] ((3, P), (3, 1) or one box
    (3,)) on that axis, the nearer first. An axis the ray runs parallel to gives -inf and
    inf with the origin inside its slab, the same infinity twice outside it, and NaN with
    the origin on a face (0 * inf), which np.minimum / np.maximum keep."""
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        a = (np.reshape(low, (3, -1)) - o) * inv
        b = (np.reshape(high, (3, -1)) - o) * inv
    return np.minimum(a, b), np.maximum(a, b)


def box_span(low, high, o, d):
    """Ray parameters (near, far) where each (3, P) ray o + t d enters and leaves its box
    [low, high] ((3, P), (3, 1) or one box (3,)): the slab test; far < near: a miss. An
    axis the ray runs parallel to bounds nothing with the origin inside its slab (on a
    face too: fmax / fmin pass over slab_crossings' NaN) and misses with it outside."""
    nearer, farther = slab_crossings(low, high, o, d)
    near = np.fmax(np.fmax(np.fmax(nearer[0], nearer[1]), nearer[2]), -np.inf)
    far = np.fmin(np.fmin(np.fmin(farther[0], farther[1]), farther[2]), np.inf)
    far[near == np.inf] = -np.inf  # outside a parallel slab: far may be inf too
    return near, far


def segment_meets(low, high, o, d, t0, t1):
    """Whether the stretch [t0, t1] of each (3, P) ray o + t d meets its box [low, high]
    ((3, P); an empty box, low > high, is met by none). NaN (an axis the ray runs
    parallel to, its origin on a face: 0 * inf) propagates through maximum and minimum
    and counts as met: the answer errs on the side of a query."""
    nearer, farther = slab_crossings(low, high, o, d)
    near = np.maximum(np.maximum(np.maximum(t0, nearer[0]), nearer[1]), nearer[2])
    far = np.minimum(np.minimum(np.minimum(t1, farther[0]), farther[1]), farther[2])
    return ~(near > far) & (low <= high).all(axis=0)
