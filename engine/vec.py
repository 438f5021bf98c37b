"""Vectors of many rays as (3, N) arrays (structure of arrays).

Row-wise reductions over a length-3 axis are slow in numpy; with x, y and z in three
contiguous rows a dot product is three multiplies and two adds over whole arrays.
"""

import numpy as np


def dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def cross(a, b):
    return np.stack([a[1] * b[2] - a[2] * b[1],
                     a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


def length(a):
    return np.sqrt(dot(a, a))


def normalize(a):
    """Unit vectors; zero vectors stay zero instead of becoming NaN."""
    tiny = np.finfo(a.dtype).tiny if a.dtype.kind == "f" else 1e-300
    return a * (1.0 / np.sqrt(np.maximum(dot(a, a), tiny))).astype(a.dtype)


def soa(rows):
    """(N, 3) rows to a (3, N) array."""
    return np.ascontiguousarray(np.asarray(rows).T)


def aos(vectors, dtype=np.float32):
    """(3, N) to contiguous (N, 3) rows of `dtype`, the layout Embree reads."""
    return np.ascontiguousarray(np.asarray(vectors).T, dtype=dtype)
