"""Surface interactions: hit points, their error bounds, normals, and offset ray origins.

The error bound and the offset follow pbrt-v4 (Pharr, Jakob, Humphreys, "Physically Based
Rendering", 4th ed., section 6.8: `Triangle::InteractionFromIntersection` and
`OffsetRayOrigin` in ray.h). A fixed epsilon fails far from the origin and on thin objects,
and an offset that scales only with |p| fails on triangles much larger than |p|; the bound
below grows with the triangle's vertex magnitudes and never drops under one float32 ulp.
"""

from dataclasses import dataclass

import numpy as np

FLOAT32_EPS = np.float64(np.finfo(np.float32).eps) * 0.5  # unit roundoff, 2^-24


def gamma(n):
    """pbrt-v4's gamma(n) = n u / (1 - n u): the bound on n float32 roundings."""
    return n * FLOAT32_EPS / (1.0 - n * FLOAT32_EPS)


@dataclass
class SurfaceInteraction:
    """Where rays hit triangles, one row per hit ray, in float64."""

    p: np.ndarray  # (N, 3) hit point from the barycentrics
    p_error: np.ndarray  # (N, 3) conservative absolute error bound of p
    ng: np.ndarray  # (N, 3) unit geometric normal, facing the incoming ray
    ns: np.ndarray  # (N, 3) unit shading normal, on the same side as ng
    wo: np.ndarray  # (N, 3) unit direction back towards the ray origin
    material: np.ndarray  # (N,) int32
    prim: np.ndarray  # (N,) int32
    t: np.ndarray  # (N,) ray distance


def triangle_interaction(scene, prim, u, v, directions, t):
    """Build interactions for rays that hit triangles `prim` at barycentrics (u, v)."""
    tri = scene.vertices[scene.faces[prim]].astype(np.float64)  # (N, 3 corners, 3)
    b = np.stack([1.0 - u - v, u, v], axis=1).astype(np.float64)  # (N, 3)
    bp = tri * b[:, :, None]
    p = bp.sum(axis=1)
    # pbrt-v4: pAbsSum = |b0 p0| + |b1 p1| + |b2 p2|; pError = gamma(7) * pAbsSum.
    p_error = gamma(7) * np.abs(bp).sum(axis=1)
    ng = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    ng /= np.linalg.norm(ng, axis=1, keepdims=True)
    wo = -np.asarray(directions, np.float64)
    flip = np.einsum("ij,ij->i", ng, wo) < 0.0
    ng[flip] = -ng[flip]
    ns = shading_normals(scene, prim, b, ng)
    return SurfaceInteraction(p=p, p_error=p_error, ng=ng, ns=ns, wo=wo,
                              material=scene.face_material[prim], prim=prim,
                              t=np.asarray(t, np.float64))


def shading_normals(scene, prim, b, ng):
    """Interpolated corner normals (smooth faces) turned to ng's side; ng where flat."""
    if scene.corner_normals is None:
        return ng.copy()
    corners = scene.corner_normals[prim].astype(np.float64)
    ns = (corners * b[:, :, None]).sum(axis=1)
    length = np.linalg.norm(ns, axis=1, keepdims=True)
    ok = length[:, 0] > 1e-12
    ns = np.where(ok[:, None], ns / np.where(length > 0, length, 1.0), ng)
    # A shading normal is on the side the viewer sees; corner normals of a mesh seen from
    # behind point away, so they are flipped with the geometric normal.
    back = np.einsum("ij,ij->i", ns, ng) < 0.0
    ns[back] = -ns[back]
    return ns


def offset_ray_origin(p, p_error, n, w):
    """pbrt-v4 OffsetRayOrigin: move p along n, to w's side, past its error bound, then round
    away from the surface so the float32 origin Embree sees lies strictly outside the bound.
    Returns float32 origins."""
    d = np.einsum("ij,ij->i", np.abs(n), p_error)
    # Floor of one float32 ulp of the point's largest coordinate: the rounding to float32
    # alone can move p by half of that.
    ulp = np.spacing(np.abs(p).max(axis=1).astype(np.float32)).astype(np.float64)
    d = np.maximum(d, ulp)
    offset = d[:, None] * n
    side = np.einsum("ij,ij->i", w, n) < 0.0
    offset[side] = -offset[side]
    po = (p + offset).astype(np.float32)
    # Round each component away from p, as pbrt-v4 does with NextFloatUp/Down.
    up = offset > 0
    down = offset < 0
    po = np.where(up, np.nextafter(po, np.float32(np.inf)), po)
    po = np.where(down, np.nextafter(po, np.float32(-np.inf)), po)
    return po
