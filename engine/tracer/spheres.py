"""Analytic spheres (and so ellipsoids): exact float64 intersection in object space, behind
an Embree broad phase of enclosing proxies.

embreex has only triangles, so each sphere is enclosed by an icosahedron (20 triangles,
transformed by the sphere's matrix, so it encloses the ellipsoid too) in a second Embree
scene. A ray asks Embree for the nearest proxy face (with no length limit: a ray that starts inside
a proxy, such as one refracted into a glass ball resting on the ground, meets only that
proxy's exit face, which may lie beyond the ground), tests that face's sphere exactly, and
moves past the face to ask again, until the next proxy face lies beyond the nearest hit
found so far. Convex proxies that enclose their spheres mean no sphere is skipped; most
rays need one or two proxy queries, whatever the number of spheres.
"""

from dataclasses import dataclass

import numpy as np

from .vec import aos, dot, gather_unchecked, matrix_times_rows, soa

try:
    from embreex.mesh_construction import TriangleMesh
    from embreex.rtcore_scene import EmbreeScene
except ImportError:  # pragma: no cover - Accelerator reports it
    EmbreeScene = None

def icosahedron(inradius=1.0):
    """Vertices (12, 3) and faces (20, 3) of an icosahedron whose faces are `inradius` from
    its centre, so it encloses the sphere of that radius."""
    phi = (1.0 + 5.0 ** 0.5) / 2.0
    v = np.array([(-1, phi, 0), (1, phi, 0), (-1, -phi, 0), (1, -phi, 0),
                  (0, -1, phi), (0, 1, phi), (0, -1, -phi), (0, 1, -phi),
                  (phi, 0, -1), (phi, 0, 1), (-phi, 0, -1), (-phi, 0, 1)], np.float64)
    f = np.array([(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9),
                  (5, 11, 4), (11, 10, 2), (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2),
                  (3, 2, 6), (3, 6, 8), (3, 8, 9), (4, 9, 5), (2, 4, 11), (6, 2, 10),
                  (8, 6, 7), (9, 8, 1)], np.int32)
    centroid = v[f].mean(axis=1)
    face_distance = np.linalg.norm(centroid, axis=1).min()
    return v * (inradius / face_distance), f


def matrix_rows(matrices):
    """(S, 4, 4) affine matrices as a (12, S) float64 table, row 4 i + j holding m[i, j]:
    a batch gathers its rays' matrices with one np.take and applies them with whole-row
    arithmetic (a (P, 4, 4) gather and einsum cost five times as much)."""
    m = np.asarray(matrices, np.float64)
    return np.ascontiguousarray(m[:, :3, :].reshape(len(m), 12).T)


def transform_rays(rows, origins, directions):
    """Origins (affine) and directions (linear) through the gathered (12, P) matrix rows."""
    o, d = origins, directions
    o_out = np.empty((3, o.shape[1]), np.float64)
    d_out = np.empty((3, o.shape[1]), np.float64)
    term = np.empty(o.shape[1], np.float64)
    # Accumulated in place into the output rows: the sums of the expression form, in its
    # order ((m0 x + m1 y) + m2 z) + m3, without its temporaries.
    for i in range(3):
        m0, m1, m2, m3 = rows[4 * i], rows[4 * i + 1], rows[4 * i + 2], rows[4 * i + 3]
        for out, v in ((d_out[i], d), (o_out[i], o)):
            np.multiply(m0, v[0], out=out)
            out += np.multiply(m1, v[1], out=term)
            out += np.multiply(m2, v[2], out=term)
        o_out[i] += m3
    return o_out, d_out


def intersect_unit_spheres(origins, directions, world_to_object, t_min, t_max):
    """Nearest root t in (t_min, t_max) of |o' + t d'| = 1 per ray, o' and d' the ray in the
    object space of its sphere (d' not renormalised, so t is the world-space distance);
    inf where none. world_to_object: the (12, P) matrix rows (matrix_rows) of each ray's
    sphere, gathered, or (P, 4, 4) matrices; ray i is paired with column i.

    The numerically stable form of Haines, Guenther and Akenine-Moeller, "Precision
    Improvements for Ray/Sphere Intersection" (Ray Tracing Gems, ch. 7): the discriminant
    from the distance of the closest approach, r^2 - |f - (f.d^)d^|^2, instead of b^2 - 4ac,
    and the two roots as c / q and q / a, so neither suffers cancellation.
    """
    if world_to_object.ndim == 3:
        world_to_object = matrix_rows(world_to_object)
    o, d = transform_rays(world_to_object, np.asarray(origins, np.float64),
                          np.asarray(directions, np.float64))
    # In place where a temporary would be dropped: the expression form's operations and
    # operands (IEEE + and * commute), so the same roots.
    a = dot(d, d)
    b = -dot(o, d)  # half of the usual b, sign flipped
    closest = d * (b / a)
    closest += o
    discriminant = dot(closest, closest)
    np.subtract(1.0, discriminant, out=discriminant)
    c = dot(o, o)
    c -= 1.0
    q = np.maximum(discriminant, 0.0)
    q *= a
    np.sqrt(q, out=q)
    np.copysign(q, b, out=q)
    q += b
    with np.errstate(divide="ignore", invalid="ignore"):
        t0 = np.divide(c, q, out=c)
        t1 = q / a
    near = np.minimum(t0, t1)
    t = np.maximum(t0, t1, out=t1)  # the far root
    # NaN roots (q = 0: a ray through the centre's antipode, or a = 0) compare False and
    # become inf below, as a miss.
    np.copyto(t, np.inf, where=~(t > t_min))
    np.copyto(t, near, where=near > t_min)
    np.copyto(t, np.inf, where=~((discriminant >= 0.0) & (t < t_max)))
    return t


@dataclass
class ShadowAim:
    """What every ray of one shadow batch shares, so the spheres' cull needs no per-ray
    float64 geometry: a hard point or spot light's position (`point`: the rays' lines pass
    within `spread` of it, and none ends more than `t_slack` short of it), or a sun's one
    direction (`direction`: the batch's direction rows all equal it)."""

    point: np.ndarray = None
    spread: float = 0.0
    t_slack: float = 0.0
    direction: np.ndarray = None


# Relative slacks of the aimed culls. A float32 w.d is off by at most 2^-22 |w| (w's
# rounding and a 3-term sum: 4 units of 2^-24), d's length by 2^-23, so 2^-19 |w| covers
# the line test four times over; it widens the ball by about 2^-19 |w|^2 / r (0.04 % of r
# for a ball of radius 0.6 at 9 from the light: the test is ill-conditioned near |w.d| =
# |w|). AIM_SLACK, 2^-16, covers the float32 rounding of the linear bounds and of the
# parallel rays' frame, whose errors are a few units of 2^-24 of the coordinates.
LINE_SLACK = 2.0 ** -19
AIM_SLACK = 2.0 ** -16


class SphereSet:
    """The spheres of a scene and their Embree proxy scene."""

    PROXY_FACES = 20
    # Up to ALL_PAIRS_MAX spheres every ray is tested against every sphere in one float64
    # pass per sphere (no proxy queries), up to ALL_PAIRS_OVERLAPPING when some proxies
    # overlap (the walk's slow case: nested glass); above, the proxy walk. Measured
    # crossover: docs/spheres.md, "Few spheres: every ray against every sphere".
    ALL_PAIRS_MAX = 4
    ALL_PAIRS_OVERLAPPING = 8

    def __init__(self, spheres, recorded=None, all_pairs_max=None):
        self.spheres = spheres
        self.recorded = recorded  # the Accelerator's list of rays for the benchmark's floor
        self.world_to_object = matrix_rows(spheres.world_to_object)
        self.object_to_world = matrix_rows(spheres.object_to_world)
        vertices, faces = icosahedron(1.0)
        m = spheres.object_to_world
        world = np.einsum("sij,vj->svi", m[:, :3, :3], vertices) + m[:, None, :3, 3]
        world = inflate_for_float32(world, m[:, :3, 3])
        n = len(spheres)
        self.isolated = isolated_proxies(world)
        if all_pairs_max is None:
            all_pairs_max = (self.ALL_PAIRS_MAX if self.isolated.all()
                             else max(self.ALL_PAIRS_MAX, self.ALL_PAIRS_OVERLAPPING))
        self.all_pairs = n <= all_pairs_max
        self.centre, self.radius = proxy_bounds(world)
        # The all-pairs cull's ball: the sphere's own bound (centre T, radius the largest
        # singular value of its linear part, which holds the image of the unit ball), not its
        # proxy's: the icosahedron's bound is 1.26x wider, and 14 % of the showcase's
        # (ray, sphere) pairs passed it only to miss in the exact test.
        self.ball_centre = np.asarray(m[:, :3, 3], np.float64)
        self.ball_radius = np.linalg.norm(np.asarray(m[:, :3, :3], np.float64), ord=2,
                                          axis=(1, 2)) if n else np.zeros(0)
        # Only a proxy that overlaps another needs the brute-force origin test: a ray that
        # starts inside an isolated proxy meets that proxy's exit face first (nothing else
        # lies inside it), and the walk's first query has no length limit.
        large = large_proxies(self.radius)
        self.containing = large[~self.isolated[large]]
        # A convex proxy meets a line in at most two faces: 2 S + 2 queries always finish.
        self.max_queries = 2 * n + 2
        all_faces = (faces[None] + 12 * np.arange(n)[:, None, None]).reshape(-1, 3)
        self._scene = EmbreeScene(robust=True)
        self._mesh = TriangleMesh(self._scene, world.reshape(-1, 3).astype(np.float32),
                                  all_faces.astype(np.int32))
        self._scene.run(np.zeros((1, 3), np.float32), np.ones((1, 3), np.float32),
                        dists=np.full(1, 1e-30, np.float32))

    def nearest_hits(self, origins, directions, t_max, embree_rays=None, first_hit=False):
        """Nearest sphere hit within t_max for (3, N) rays: (t, sphere index, -1 where none)
        and the number of proxy rays traced (sphere_hits, spread over all N rays)."""
        n = origins.shape[1]
        t_max = np.broadcast_to(np.asarray(t_max, np.float64), (n,))
        rows, t, sphere, traced = self.sphere_hits(origins, directions, t_max, embree_rays,
                                                   first_hit)
        t_all = np.array(t_max)
        t_all[rows] = t
        best = np.full(n, -1, np.int32)
        best[rows] = sphere
        return t_all, best, traced

    def sphere_hits(self, origins, directions, t_max, embree_rays=None, first_hit=False):
        """The rays of (3, N) origins and directions (float64 for exact hits; float32 rays
        are widened where a proxy is found) whose nearest sphere hit lies within t_max (N,):
        their indices (ascending), t (float64) and sphere, and the number of proxy rays
        traced. embree_rays: the same rays as float32 (N, 3) rows, if the caller has them,
        for the first query. first_hit: a ray stops at any hit (shadow rays: the hit found
        is then some sphere within t_max, not the nearest).

        Only the rays whose first query meets a proxy are walked; the others cost the query
        and nothing else (no per-ray state for the whole batch). A scene of few spheres
        (all_pairs) tests every ray against every sphere instead."""
        n = origins.shape[1]
        t_max = np.broadcast_to(np.asarray(t_max, np.float64), (n,))
        if self.all_pairs:
            return self._all_pairs_hits(origins, directions, t_max)
        c_t = c_best = None
        queried = None  # None: every ray takes the first query
        if len(self.containing):
            c_t, c_best = np.array(t_max), np.full(n, -1, np.int32)
            self._test_containing(origins, directions, c_t, c_best)
            if first_hit and (c_best >= 0).any():  # blocked already round its origin
                queried = np.flatnonzero(c_best < 0)
        # The first query: no length limit (see the module), Embree's rows where given.
        if queried is None:
            prim, t_face = (self._query_rows(*embree_rays) if embree_rays is not None
                            else self._query(origins, directions))
            traced = n
            found = np.flatnonzero(prim >= 0)
            walked = found
        else:
            prim, t_face = (self._query_rows(*(np.take(a, queried, axis=0) for a in embree_rays))
                            if embree_rays is not None else
                            self._query(gather_unchecked(origins, queried),
                                        gather_unchecked(directions, queried)))
            traced = len(queried)
            found = np.flatnonzero(prim >= 0)
            walked = queried[found]
        t_face, sphere = t_face[found].astype(np.float64), prim[found] // 20
        # State of the walked rays only; pos: the live ones, as positions in `walked`.
        best_t = (t_max if c_t is None else c_t)[walked]
        best = np.full(len(walked), -1, np.int32) if c_best is None else c_best[walked]
        pos = np.arange(len(walked))
        # The walk's gathers skip numpy's bounds check (vec.gather_unchecked): its rows are
        # flatnonzero of its own masks, its spheres proxy ids // 20 of this set's proxies.
        o = gather_unchecked(origins, walked).astype(np.float64)
        d = gather_unchecked(directions, walked).astype(np.float64)
        start = np.zeros(len(walked))
        for query in range(self.max_queries):
            if len(pos) == 0:
                break
            if query:
                prim, t_face = self._query(o + start * d, d)
                traced += len(pos)
                found = np.flatnonzero(prim >= 0)
                pos, t_face, sphere = pos[found], t_face[found].astype(np.float64), \
                    prim[found] // 20
                o, d, start = gather_unchecked(o, found), gather_unchecked(d, found), start[found]
            t = intersect_unit_spheres(o, d, gather_unchecked(self.world_to_object, sphere),
                                       0.0, best_t[pos])
            closer = t < best_t[pos]
            best_t[pos[closer]] = t[closer]
            best[pos[closer]] = sphere[closer]
            # Move just past the face to find the next one (the step covers the float32
            # rounding of the moved origin).
            start = start + t_face + step_past(o + start * d, t_face)
            isolated = self.isolated[sphere]
            # Past an isolated proxy whose sphere the ray missed, the next query starts where
            # the ray leaves the proxy's bounding sphere: no other proxy reaches inside it,
            # and the exact test above covered the whole ray, so the proxy's exit face (a
            # query and a test that would find the same sphere again) is skipped.
            missed = np.flatnonzero(isolated & ~closer)
            if len(missed):
                start[missed] = np.maximum(start[missed], self._bound_exit(
                    gather_unchecked(o, missed), gather_unchecked(d, missed), sphere[missed]))
            # A hit on a sphere whose proxy overlaps no other proxy is final: a nearer sphere
            # would need its proxy to start between this proxy's face and this hit.
            settled = closer if first_hit else closer & isolated
            keep = np.flatnonzero(~settled & (start < best_t[pos]))
            pos, o, d = pos[keep], gather_unchecked(o, keep), gather_unchecked(d, keep)
            start = start[keep]
        hit = np.flatnonzero(best >= 0)
        rows, t, sphere = walked[hit], best_t[hit], best[hit]
        if c_best is not None:  # rays whose only hit is the sphere round their origin
            extra = np.flatnonzero(c_best >= 0)
            extra = extra[~np.isin(extra, walked, assume_unique=True)]
            if len(extra):
                rows = np.concatenate([rows, extra])
                t = np.concatenate([t, c_t[extra]])
                sphere = np.concatenate([sphere, c_best[extra]])
                order = np.argsort(rows, kind="stable")
                rows, t, sphere = rows[order], t[order], sphere[order]
        return rows, t, sphere, traced

    def _all_pairs_hits(self, origins, directions, t_max):
        """sphere_hits by testing each sphere against every ray (the loop is over the few
        spheres): a cheap cull by the sphere's bounding ball, then the exact test of the
        rays that pass it, with the same float64 arithmetic per (ray, sphere) pair as the
        walk (so the same t) and no proxy query; `traced` counts the pairs tested exactly
        (the statistics' 'sphere proxy': the broad phase's work either way)."""
        # Contiguous float64 rows: shadow rays arrive as float32 (N, 3) rows transposed.
        o = np.ascontiguousarray(origins, np.float64)
        d = np.ascontiguousarray(directions, np.float64)
        best_t = np.array(t_max)
        best = np.full(o.shape[1], -1, np.int32)
        inv_a = 1.0 / dot(d, d)
        tested = 0
        for s in range(len(self.spheres)):
            rays = self._bound_candidates(o, d, inv_a, s)
            tested += len(rays)
            if len(rays) == 0:
                continue
            # rays: flatnonzero of the cull's mask over these rays (in range).
            t = intersect_unit_spheres(gather_unchecked(o, rays), gather_unchecked(d, rays),
                                       self.world_to_object[:, s:s + 1], 0.0, best_t[rays])
            closer = t < best_t[rays]
            best_t[rays[closer]] = t[closer]
            best[rays[closer]] = s
        rows = np.flatnonzero(best >= 0)
        return rows, best_t[rows], best[rows], tested

    def _aimed_blocked(self, o_rows, d_rows, t_max, aim):
        """any_hit of float32 (N, 3) shadow rows that obey `aim`, for the all-pairs spheres:
        one cull of every sphere at once (aimed_candidates), then the exact test of the kept
        rays with the same float64 widening of the same rows as the general pass, so the
        same roots; a ray blocked by one sphere is not tested against the next (a shadow ray
        needs one hit). The blocked mask and the pairs the cull examined: every (ray,
        sphere) pair. (Which pairs it keeps depends on the batch, through the aim's spread
        and slack, so their count would differ between band sizes and worker counts where
        the image does not.)"""
        keep = aimed_candidates(self.ball_centre, self.ball_radius * (1.0 + 1e-6), o_rows,
                                d_rows, t_max, aim)
        blocked = np.zeros(len(o_rows), bool)
        for s in range(len(self.spheres)):
            rays = np.flatnonzero(keep[s])
            if s and len(rays):
                rays = rays[~blocked[rays]]
            if len(rays) == 0:
                continue
            reach = t_max[rays]
            t = intersect_unit_spheres(soa(np.take(o_rows, rays, axis=0), np.float64),
                                       soa(np.take(d_rows, rays, axis=0), np.float64),
                                       self.world_to_object[:, s:s + 1], 0.0, reach)
            blocked[rays[t < reach]] = True
        return blocked, len(o_rows) * len(self.spheres)

    def _bound_candidates(self, o, d, inv_a, s):
        """Rays whose line passes within sphere s's bounding ball (grown by a relative 1e-6
        against rounding) and that do not start past it: a conservative cull, the exact test
        decides (a ray it drops has no root in the ball, so the same hits as testing every
        ray: tests/pure/test_perf_equivalence.py)."""
        # In place, three buffers reused (0.47 against 0.58 ms per 65 536 rays as
        # expressions): the same operations in the same order, so the same rays.
        cx, cy, cz = self.ball_centre[s]
        ox, oy, oz = np.subtract(cx, o[0]), np.subtract(cy, o[1]), np.subtract(cz, o[2])
        b = ox * d[0]
        term = np.multiply(oy, d[1])
        b += term
        b += np.multiply(oz, d[2], out=term)
        c = np.multiply(ox, ox, out=ox)
        c += np.multiply(oy, oy, out=oy)
        c += np.multiply(oz, oz, out=oz)
        r2 = (self.ball_radius[s] * (1.0 + 1e-6)) ** 2
        # The squared distance of the centre from the ray's line against the bound.
        line_distance2 = np.multiply(b, b, out=term)
        line_distance2 *= inv_a
        np.subtract(c, line_distance2, out=line_distance2)
        bound = np.multiply(c, 1e-12, out=oy)
        bound += r2
        near_line = line_distance2 <= bound
        near_line &= (b > 0.0) | (c <= r2)
        return np.flatnonzero(near_line)

    def _bound_exit(self, o, d, sphere):
        """Ray parameter where each ray leaves its proxy's bounding sphere (0 where rounding
        says it never met it)."""
        return np.maximum(bound_exit(self.centre, self.radius, o, d, sphere), 0.0)

    def _test_containing(self, origins, directions, best_t, best):
        """Spheres whose proxy holds a ray's origin, tested before the walk: the walk meets
        such a proxy only at its exit face, which may lie past a nearer hit (only proxies
        that overlap another: see `containing`). origins, directions: (3, N)."""
        if len(self.containing) == 0:
            return
        rays, spheres = containing_candidates(self.centre, self.radius, self.containing,
                                              origins)
        if len(rays) == 0:
            return
        take = gather_unchecked  # rays and spheres: containing_candidates' pairs
        t = intersect_unit_spheres(take(origins, rays), take(directions, rays),
                                   take(self.world_to_object, spheres), 0.0, best_t[rays])
        nearest = best_t.copy()
        np.minimum.at(nearest, rays, t)  # a ray may sit inside several proxies
        won = (t == nearest[rays]) & (t < best_t[rays])
        best[rays[won]] = spheres[won]
        best_t[:] = nearest

    def any_hit(self, origins, directions, t_max, aim=None):
        """True where a sphere lies along the rays ((N, 3) float32 rows, Embree's layout)
        within t_max: the walk of sphere_hits, stopping at the first hit. Its first proxy
        query has no length limit, and the first face's sphere is tested exactly (that
        covers a ray that starts inside a proxy whose exit face lies beyond the light); only
        rays that cross a proxy face before t_max search on. aim: a ShadowAim every ray
        obeys, for the all-pairs spheres' cheaper cull (_aimed_blocked)."""
        if aim is not None and self.all_pairs:
            return self._aimed_blocked(origins, directions, np.asarray(t_max), aim)
        rows, _, _, traced = self.sphere_hits(origins.T, directions.T, t_max,
                                              embree_rays=(origins, directions),
                                              first_hit=True)
        blocked = np.zeros(len(origins), bool)
        blocked[rows] = True
        return blocked, traced

    def _query(self, origins, directions):
        return self._query_rows(aos(origins), aos(directions))

    def _query_rows(self, origins, directions):
        """The nearest proxy face along each ray, with no length limit (see the module)."""
        reach = np.full(len(origins), 1e30, np.float32)
        if self.recorded is not None:
            self.recorded.append(("INTERSECT", origins, directions, reach.copy(), self._scene))
        out = self._scene.run(origins, directions, dists=reach, output=1)
        return out["primID"], out["tfar"]  # float32: callers widen the faces they keep


def aimed_candidates(centre, radius, o_rows, d_rows, t_max, aim):
    """(S, N) bool: the rays whose segment may meet ball s (centre (S, 3), radius (S,)), a
    conservative cull of shadow rows that obey `aim` (ShadowAim)."""
    if aim.point is not None:
        return point_aim_candidates(centre, radius, d_rows, t_max, aim)
    return direction_aim_candidates(centre, radius, o_rows, aim.direction)


def point_aim_candidates(centre, radius, d_rows, t_max, aim):
    """Rays aimed at one point L: a point x = o + t d of ball s lies within r of c, and x's
    distance from the line L + s d is o's, at most `spread`; so c lies within r + spread of
    that line, whose distance from c is sqrt(|w|^2 - (w.d)^2) for w = c - L and |d| = 1
    (up to float32 rounding). Along the line, c lies at q = -(w.d) from L towards the
    origins, which sit at t_max + t_slack at most: q must lie in [-reach, t_max + reach]. One
    float32 matrix product gives every sphere's w.d; the slacks cover its rounding (a
    3-term float32 sum, whatever its order)."""
    w = centre - np.asarray(aim.point, np.float64)
    w_length = np.sqrt(dot(w.T, w.T))
    reach = radius + aim.spread
    # |w.d| >= k where the line may pass within reach of c (k <= 0: every ray may).
    k = np.sqrt(np.maximum(w_length * w_length - reach * reach, 0.0)) - LINE_SLACK * w_length
    reach = reach + AIM_SLACK * (w_length + reach + np.max(t_max, initial=0.0) + aim.t_slack)
    # With k > reach (the light outside the grown ball), |q| >= k and q >= -reach say
    # q >= k; else q >= -reach alone (a looser cull for a light at a sphere).
    low = np.where(k > reach, k, -reach).astype(np.float32)
    q = matrix_times_rows(-w, d_rows)
    keep = q >= low[:, None]
    q -= (reach + aim.t_slack).astype(np.float32)[:, None]
    keep &= q <= np.asarray(t_max, np.float32)
    return keep


def direction_aim_candidates(centre, radius, o_rows, direction):
    """Parallel rays along one direction u: ball s may meet a ray when c lies within r of
    its line (the distance in the plane across u, from one float32 matrix product of the
    origins with an orthonormal frame) and not wholly behind its origin. Float32, whose
    rounding (a few units of 2^-24 of the coordinates) AIM_SLACK covers."""
    u = np.asarray(direction, np.float64)
    u = u / np.sqrt(u @ u)
    frame = np.linalg.svd(u[None, :])[2]  # rows: u (up to sign), then two across it
    frame[0] = u
    x = matrix_times_rows(frame, o_rows)  # (3, N): along u, then across
    c = frame @ centre.T
    # fmax ignores NaN rows (they block nothing either way), which would otherwise make
    # every comparison false.
    scale = float(np.fmax.reduce(np.abs(o_rows), axis=None, initial=0.0)) \
        + np.abs(centre).max(axis=1)
    reach = radius * (1.0 + AIM_SLACK) + AIM_SLACK * scale
    keep = np.empty((len(centre), len(o_rows)), bool)
    across = np.empty(len(o_rows), np.float32)
    term = np.empty(len(o_rows), np.float32)
    for s in range(len(centre)):
        np.subtract(x[1], c[1, s], out=across)
        across *= across
        np.subtract(x[2], c[2, s], out=term)
        term *= term
        across += term
        np.less_equal(across, np.float32(reach[s] * reach[s]), out=keep[s])
        keep[s] &= x[0] <= np.float32(c[0, s] + reach[s])
    return keep


def bound_exit(centre, radius, o, d, which):
    """Ray parameter where each (3, P) ray leaves proxy `which`'s bounding sphere (negative
    where that lies behind the origin; the closest approach where rounding says the ray
    never met it); d need not be unit."""
    oc = o - centre[which].T
    a = dot(d, d)
    b = dot(oc, d)
    c = dot(oc, oc) - radius[which] ** 2
    root = np.sqrt(np.maximum(b * b - a * c, 0.0))
    return (root - b) / a


def proxy_bounds(world):
    """Bounding sphere (centre (S, 3), radius (S,)) of each proxy's vertices."""
    centre = world.mean(axis=1)
    return centre, np.linalg.norm(world - centre[:, None], axis=2).max(axis=1)


def isolated_proxies(world, max_run=None):
    """Per sphere: True when its proxy's bounding sphere overlaps no other one's. The
    candidates are the pairs whose bounding spheres' boxes overlap (box_neighbours'
    sweep along x: 10 000 spheres in about 0.1 s, where all pairs took 6 s and 1.5 GB).
    max_run: when more than that many proxies share an x interval (a dense scatter:
    100 000 instances took 61 s here), none is called isolated, which only costs the walk
    its shortcuts."""
    from .box_neighbours import overlapping_pairs  # (box_neighbours imports this module)
    centre, radius = proxy_bounds(world)
    reach = radius[:, None]
    first, second = overlapping_pairs(centre - reach, centre + reach, max_run)
    if first is None:
        return np.zeros(len(world), bool)
    touch = np.linalg.norm(centre[first] - centre[second], axis=1) < radius[first] + radius[second]
    isolated = np.ones(len(world), bool)
    isolated[first[touch]] = False
    isolated[second[touch]] = False
    return isolated


def large_proxies(radius, all_below=64, factor=8.0, limit=64):
    """The proxies whose origin-containment is tested by brute force: all of them in a
    scene of up to `all_below` spheres, else those `factor` times larger than the median
    (a ground or a dome among many small spheres), at most `limit`. A ray starting inside
    a small proxy of a crowd is one leaving that small sphere, which the walk handles."""
    n = len(radius)
    if n <= all_below:
        return np.arange(n)
    big = np.flatnonzero(radius > factor * np.median(radius))
    return big[np.argsort(-radius[big])][:limit]


def containing_candidates(centre, radius, candidates, origins):
    """(ray, sphere) pairs where a ray's origin ((3, N)) lies inside a candidate proxy's
    bounding sphere: brute force over the few candidates (at most large_proxies' limit),
    one whole-row distance test each."""
    if len(candidates) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    inside = np.empty((len(candidates), origins.shape[1]), bool)
    for k, s in enumerate(candidates):
        dx, dy, dz = (origins[i] - centre[s, i] for i in range(3))
        np.less_equal(dx * dx + dy * dy + dz * dz, radius[s] ** 2, out=inside[k])
    which, rays = np.nonzero(inside)
    order = np.argsort(rays, kind="stable")
    return rays[order], np.asarray(candidates)[which[order]]


def step_past(origins, t_face):
    """A distance past a proxy face that survives the float32 origin Embree sees."""
    scale = np.abs(origins).max(axis=0) + np.abs(t_face)
    return 4.0 * np.spacing(scale.astype(np.float32)).astype(np.float64) + 1e-7 * t_face


def inflate_for_float32(world, centres):
    """Grow each proxy about its centre by a few float32 ulps of its coordinates: Embree sees
    float32 vertices and origins, and a tiny sphere far from the origin (radius 1e-3 at 1e4,
    where an ulp is 1e-3) would otherwise poke out of its rounded proxy."""
    offset = world - centres[:, None, :]
    magnitude = np.abs(world).max(axis=(1, 2))
    margin = 8.0 * np.spacing(magnitude.astype(np.float32)).astype(np.float64)
    size = np.linalg.norm(offset, axis=2, keepdims=True)
    grow = 1.0 + margin[:, None, None] / np.maximum(size, 1e-300) + 1e-6
    return centres[:, None, :] + offset * grow
