"""Ray queries against the scene's triangles through one Embree BVH (embreex).

Facts about embreex that shape this module:
- rays are float32 and tnear is fixed at 0; Embree accepts a hit at t = tnear, so the caller's
  origin offset is all that keeps a ray off the surface it starts on;
- `run()` overwrites the `dists` array it is given (it becomes tfar), so we pass a copy;
- the BVH is built lazily on the first `run()`: we build it in the constructor so that two
  threads never race to commit it;
- `run()` releases the GIL, so two threads tracing two chunks use two cores.
"""

import copy
import threading
import time
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from .embree_native import NativeError, NativeInstanceSet, native_library, tell_fallback
from .instances import InstanceSet, prototype_table
from .scene import VISIBLE_CAMERA, VISIBLE_SHADOW, Instances, Spheres
from .spheres import SphereSet
from .vec import aos, cross, gather_unchecked, normalize

try:
    from embreex.mesh_construction import TriangleMesh
    from embreex.rtcore_scene import EmbreeScene
except ImportError as error:  # pragma: no cover - reported to the user by the engine
    EmbreeScene = None
    _EMBREE_IMPORT_ERROR = error
else:
    _EMBREE_IMPORT_ERROR = None

# The longest ray we hand Embree; float32 max would overflow Embree's t * dir.
T_INFINITY = np.float32(1e30)

# The nearest-hit rays of a shadow ray's walk through glass (engine/tracer/transmittance.py),
# counted as their own kind; they see what shadow rays see (objects that cast no shadow
# are passed), so they trace the shadow rays' visibility view.
SHADOW_THROUGH_GLASS = "shadow through glass"
# Pinhole rays that give thin-lens camera samples their depth (integrate.pinhole_depth) see
# what camera rays see.
# Camera rays going on through alpha surfaces (integrate.AlphaPaths) are camera rays too.
TRANSPARENT_CAMERA = "transparent camera"
VIEW_OF_KIND = {SHADOW_THROUGH_GLASS: "shadow", "pinhole depth": "camera",
                TRANSPARENT_CAMERA: "camera"}


@dataclass
class Hits:
    """The nearest hit of each ray: a triangle (prim >= 0), a sphere (sphere >= 0), or
    neither. A triangle of an instance (instance >= 0) has prim = its row in the
    prototypes' table (instances.PrototypeTable); otherwise prim is a SceneData face."""

    t: np.ndarray  # (N,) ray parameter (directions are unit, so a distance)
    prim: np.ndarray  # (N,) int32 triangle index, -1 where no triangle is the nearest hit
    u: np.ndarray  # (N,) float32 barycentric of vertex 1
    v: np.ndarray  # (N,) float32 barycentric of vertex 2
    sphere: np.ndarray = None  # (N,) int32 sphere index, -1 where no sphere is nearest
    instance: np.ndarray = None  # (N,) int32 instance whose triangle prim is, -1: none

    def __post_init__(self):
        if self.sphere is None:
            self.sphere = np.full(len(self.prim), -1, np.int32)
        if self.instance is None:
            self.instance = np.full(len(self.prim), -1, np.int32)

    @property
    def hit(self):
        return (self.prim >= 0) | (self.sphere >= 0)


def row_lengths(rows):
    """|v| of (N, 3) rows: np.linalg.norm(rows, axis=1)'s sum, ((x^2 + y^2) + z^2), by
    columns (its reduction over a length-3 axis cost 5x: 1.04 against 0.19 ms for 40 000)."""
    x, y, z = rows[:, 0], rows[:, 1], rows[:, 2]
    return np.sqrt(x * x + y * y + z * z)


class TriangleTable:
    """Per-triangle corners, unit normals and corner normals as rows of one (k, F) table, so
    a batch of hits gathers all of them with one np.take."""

    def __init__(self, vertices, faces, corner_normals=None):
        # One (12, F) or (21, F) float32 table, so a batch of hits gathers everything with one
        # np.take: rows 0-2 corner 0 xyz, 3-5 corner 1, 6-8 corner 2, 9-11 the unit normal,
        # 12-20 the three corner normals (smooth meshes only). corners, normal and
        # corner_normals are views of its rows.
        corners = np.asarray(vertices, np.float32)[faces].reshape(-1, 9).T
        p0, p1, p2 = corners[0:3], corners[3:6], corners[6:9]
        e1 = p1.astype(np.float64) - p0
        e2 = p2.astype(np.float64) - p0
        parts = [corners, normalize(cross(e1, e2)).astype(np.float32)]
        if corner_normals is not None:
            parts.append(np.asarray(corner_normals, np.float32).reshape(-1, 9).T)
        self.table = np.ascontiguousarray(np.concatenate(parts), np.float32)
        self.corners, self.normal = self.table[0:9], self.table[9:12]
        self.corner_normals = self.table[12:21] if corner_normals is not None else None


# A relative nudge of a few float32 ulps, different per axis.
VERTEX_NUDGE = np.array([1.0 + 2.0 ** -20, 1.0 - 2.0 ** -20, 1.0 + 2.0 ** -20])


def vertex_nudged(directions):
    """(N, 3) float32 unit directions nudged by VERTEX_NUDGE: the retry of a ray that
    slipped between the triangles round a vertex (Accelerator._retry_vertex_misses)."""
    nudged = directions.astype(np.float64) * VERTEX_NUDGE
    return (nudged / row_lengths(nudged)[:, None]).astype(np.float32)


class RayStats:
    """Rays traced by kind and the time spent inside Embree, safe to update from threads."""

    def __init__(self):
        self._lock = threading.Lock()
        self.rays = {}
        self.embree_seconds = 0.0

    def add(self, kind, count, seconds):
        with self._lock:
            self.rays[kind] = self.rays.get(kind, 0) + int(count)
            self.embree_seconds += seconds

    @property
    def total(self):
        return sum(self.rays.values())


class Accelerator:
    """One Embree BVH over all triangles of a SceneData (robust mode: watertight edges)."""

    def __init__(self, scene, record_rays=False, stats=None, shared_stats=None, reuse=None):
        """stats: the RayStats to count into (a visibility view shares its parent's);
        shared_stats: a RayStats a whole BVH counts into (motion blur's time slices);
        reuse: a previous Accelerator's InstanceSet whose prototype BVHs this scene may
        share (the viewport, when only instance matrices changed)."""
        if EmbreeScene is None:
            raise RuntimeError(
                "the embreex package (Embree) could not be imported; install the Lumina "
                "extension zip for your platform (make extension), which bundles it for "
                f"Blender 4.2 and newer (import failed: {_EMBREE_IMPORT_ERROR})")
        view = stats is not None
        self.stats = stats if view else shared_stats or RayStats()
        self.recorded = [] if record_rays else None
        self._scene = None
        self.triangles = None
        start = time.perf_counter()
        self.spheres = SphereSet(scene.spheres, self.recorded) if len(scene.spheres) else None
        self.instances = instance_set(scene, self.recorded, reuse)
        # Embree's own instancing traces the flat triangles too: one query a ray.
        self.one_query = isinstance(self.instances, NativeInstanceSet)
        if len(scene.faces):
            if not view:  # a view only finds hits; its parent's table shades them
                self.triangles = TriangleTable(scene.vertices, scene.faces,
                                               scene.corner_normals)
        if len(scene.faces) and not self.one_query:
            self._scene = EmbreeScene(robust=True)
            self._mesh = TriangleMesh(self._scene, scene.vertices, scene.faces)
            self._scene.run(np.zeros((1, 3), np.float32), np.ones((1, 3), np.float32),
                            dists=np.full(1, 1e-30, np.float32))
        # Camera and shadow rays that must skip some objects trace their own BVH.
        self.views = {} if view else visibility_views(scene, self.stats, self.instances)
        self.build_seconds = time.perf_counter() - start

    def with_spheres(self, scene):
        """An Accelerator of `scene`, whose triangles are this one's (its arrays must be the
        same) and whose spheres are its own: motion blur's time slices when only spheres
        move share one triangle BVH."""
        other = copy.copy(self)
        other.spheres = SphereSet(scene.spheres, self.recorded) if len(scene.spheres) else None
        other.views = (visibility_views(scene, self.stats, self.instances) if self.views
                       else {})
        return other

    def intersect(self, origins, directions, t_max, kind="camera"):
        """Nearest hit of a triangle or a sphere along each ray ((3, N) origins and unit
        directions) within t_max. kind names the rays for the statistics, or is a
        {kind: count} dict for a mixed batch; camera rays skip objects hidden from the
        camera, and the glass walk of shadow rays objects hidden from shadow rays."""
        view = self.views.get(VIEW_OF_KIND.get(kind, kind)) if isinstance(kind, str) else None
        if view is not None:
            return view.intersect(origins, directions, t_max, kind)
        if self.one_query:
            hits, embree_rays = self._intersect_one_query(origins, directions, t_max, kind)
        else:
            hits, embree_rays = self._intersect_triangles(origins, directions, t_max, kind)
        if self.instances is not None and not self.one_query and len(hits.t):
            self._intersect_instances(hits, origins, directions, t_max, embree_rays)
        if self.spheres is not None and len(hits.t):
            hits.t = hits.t.astype(np.float64)  # a sphere's t must stay float64
            rows, t, sphere, traced = self.spheres.sphere_hits(
                origins, directions, np.minimum(hits.t, np.asarray(t_max, np.float64)),
                embree_rays)
            self.stats.add("sphere proxy", traced, 0.0)
            hits.t[rows] = t
            hits.prim = hits.prim.astype(np.int32, copy=False)
            hits.prim[rows] = -1
            hits.sphere = np.full(len(hits.t), -1, np.int32)
            hits.sphere[rows] = sphere
            hits.instance[rows] = -1
        return hits

    def _intersect_instances(self, hits, origins, directions, t_max, embree_rays=None):
        """Instanced triangles nearer than the flat triangles' hits, into hits; embree_rays:
        the flat query's float32 (N, 3) rows of the same rays, or None."""
        hits.t = hits.t.astype(np.float64)
        rows, t, instance, prim, u, v, traced = self.instances.nearest_hits(
            origins, directions, np.minimum(hits.t, np.asarray(t_max, np.float64)),
            embree_rays=embree_rays)
        self.stats.add(self.instances.ray_kind, traced, 0.0)
        hits.prim = hits.prim.astype(np.int32)
        hits.u, hits.v = hits.u.astype(np.float32), hits.v.astype(np.float32)
        hits.t[rows], hits.prim[rows], hits.instance[rows] = t, prim, instance
        hits.u[rows], hits.v[rows] = u, v

    def _intersect_one_query(self, origins, directions, t_max, kind):
        """Flat and instanced triangle hits from Embree's own instancing in one query, and
        the float32 (N, 3) rays handed to it. Misses that pass near the flat triangles are
        retried against them alone, as the flat query retries them (_retry_vertex_misses)."""
        n = origins.shape[1]
        o, d = aos(origins), aos(directions)
        limit = np.broadcast_to(np.asarray(t_max, np.float64), (n,))
        start = time.perf_counter()
        t, prim, instance, u, v = self.instances.nearest_all(o, d, limit)
        miss = np.flatnonzero(prim < 0)
        miss = miss[self.instances.may_meet_flat(o[miss], d[miss], t[miss])]
        if len(miss):
            again = self.instances.nearest_all(np.ascontiguousarray(o[miss]),
                                               vertex_nudged(d[miss]), t[miss], flat_only=True)
            found = np.flatnonzero(again[1] >= 0)
            rows = miss[found]
            for field, retried in zip((t, prim, instance, u, v), again):
                field[rows] = retried[found]
        seconds = time.perf_counter() - start
        for name, count in (kind.items() if isinstance(kind, dict) else [(kind, n)]):
            self.stats.add(name, count, seconds * count / max(n, 1))
        self.stats.add(self.instances.ray_kind, n, 0.0)  # the same query found them
        return Hits(t=t, prim=prim, u=u, v=v, instance=instance), (o, d)

    def _intersect_triangles(self, origins, directions, t_max, kind):
        """Triangle hits, and the float32 (N, 3) rays handed to Embree (or None)."""
        n = origins.shape[1]
        if self._scene is None or n == 0:
            return Hits(t=np.array(np.broadcast_to(t_max, (n,)), np.float64),
                        prim=np.full(n, -1, np.int32),
                        u=np.zeros(n, np.float32), v=np.zeros(n, np.float32)), None
        o, d, dists = self._as_embree(origins, directions, t_max)
        if self.recorded is not None:
            self.recorded.append(("INTERSECT", o, d, dists.copy()))
        start = time.perf_counter()
        limit = dists.copy()
        out = self._scene.run(o, d, dists=dists, output=1)
        self._retry_vertex_misses(o, d, limit, out)
        seconds = time.perf_counter() - start
        for name, count in (kind.items() if isinstance(kind, dict) else [(kind, n)]):
            self.stats.add(name, count, seconds * count / n)
        return Hits(t=out["tfar"], prim=out["primID"], u=out["u"], v=out["v"]), (o, d)

    def _retry_vertex_misses(self, o, d, limit, out):
        """Embree's robust mode is watertight across edges but not exactly at vertices: a
        float32 ray aimed at a shared vertex can slip between its triangles (measured: 4 of
        2562 vertices of a closed icosphere seen from inside). Rays that missed are traced
        once more with the direction nudged by a few ulps; a hit there is kept. True misses
        (the sky) pay one more cheap query."""
        miss = np.flatnonzero(out["primID"] < 0)
        if len(miss) == 0:
            return
        retry = (np.ascontiguousarray(o[miss]), vertex_nudged(d[miss]), limit[miss])
        if self.recorded is not None:  # rays Embree traces, so part of the benchmark's floor
            self.recorded.append(("INTERSECT", *retry))
        again = self._scene.run(retry[0], retry[1], dists=retry[2].copy(), output=1)
        found = again["primID"] >= 0
        rows = miss[found]
        for key in ("primID", "geomID", "tfar", "u", "v"):
            out[key][rows] = again[key][found]

    def occluded(self, origins, directions, t_max, kind="shadow", live=None, aim=None):
        """True where anything lies along the ray within t_max. Origins and directions are
        (N, 3) rows here (shadow rays are built in Embree's layout); a ray with t_max < 0 is
        inactive and costs Embree almost nothing; `live` counts the active ones. Shadow rays
        pass objects that cast no shadow. aim: a spheres.ShadowAim every ray obeys, or None."""
        view = self.views.get(kind)
        if view is not None:
            return view.accel.occluded(origins, directions, t_max, kind, live, aim)
        # Embree's layout once: contiguous float32 rows, shared by both scenes.
        o = np.ascontiguousarray(origins, np.float32)
        d = np.ascontiguousarray(directions, np.float32)
        if self.one_query:
            blocked = self._occluded_one_query(o, d, t_max, kind, live)
        else:
            blocked = self._occluded_triangles(o, d, t_max, kind, live)
        instance_kind = getattr(self.instances, "ray_kind", None)
        for name, part, aimed in ((instance_kind, None if self.one_query else self.instances,
                                   {}),
                                  ("sphere proxy", self.spheres, {"aim": aim})):
            if part is None or not len(blocked):
                continue
            rows = np.flatnonzero(~blocked & (np.asarray(t_max) > 0))
            if len(rows):
                by_part, traced = part.any_hit(
                    np.take(o, rows, axis=0), np.take(d, rows, axis=0),
                    gather_unchecked(np.asarray(t_max), rows).astype(np.float64),
                    **aimed)
                self.stats.add(name, traced, 0.0)
                blocked[rows[by_part]] = True
        return blocked

    def _occluded_one_query(self, o, d, t_max, kind, live):
        """Flat and instanced occlusion of contiguous float32 (N, 3) rays in one query."""
        n = len(o)
        start = time.perf_counter()
        blocked = self.instances.occluded_all(o, d, t_max)
        self.stats.add(kind, n if live is None else live, time.perf_counter() - start)
        self.stats.add(self.instances.ray_kind, n if live is None else live, 0.0)
        return blocked

    def _occluded_triangles(self, o, d, t_max, kind, live):
        """Triangle occlusion of contiguous float32 (N, 3) rays."""
        n = len(o)
        if self._scene is None or n == 0:
            self.stats.add(kind, n if live is None else live, 0.0)
            return np.zeros(n, bool)
        dists = np.minimum(t_max, T_INFINITY).astype(np.float32)
        if self.recorded is not None:
            self.recorded.append(("OCCLUDED", o, d, dists.copy()))
        start = time.perf_counter()
        geom = self._scene.run(o, d, dists=dists, query="OCCLUDED")
        self.stats.add(kind, n if live is None else live, time.perf_counter() - start)
        return geom >= 0

    def replay(self, batch):
        """One recorded batch through a bare EmbreeScene.run call (the benchmark's floor)."""
        query, o, d, t = batch[:4]
        scene = batch[4] if len(batch) > 4 else self._scene  # sphere proxies: their scene
        if query == "INTERSECT":
            scene.run(o, d, dists=t.copy(), output=1)
        else:
            scene.run(o, d, dists=t.copy(), query=query)

    @staticmethod
    def _as_embree(origins, directions, t_max):
        n = origins.shape[1]
        dists = np.minimum(np.asarray(t_max, np.float64), T_INFINITY).astype(np.float32)
        return aos(origins), aos(directions), np.array(np.broadcast_to(dists, (n,)))


class VisibilityView:
    """The objects one kind of ray sees, in a BVH of their own; hits are mapped back to the
    scene's triangle and sphere indices, so shading never knows a view was used."""

    def __init__(self, scene, faces, spheres, instances, stats, shared=None):
        self.faces, self.spheres, self.instances = faces, spheres, instances
        subset = SimpleNamespace(
            vertices=scene.vertices, faces=scene.faces[faces], corner_normals=None,
            spheres=Spheres(scene.spheres.object_to_world[spheres],
                            scene.spheres.material[spheres],
                            scene.spheres.object_id[spheres]),
            prototypes=getattr(scene, "prototypes", []), shared_instances=shared,
            instances=scene_instances(scene).take(instances))
        self.accel = Accelerator(subset, stats=stats)

    def intersect(self, origins, directions, t_max, kind):
        hits = self.accel.intersect(origins, directions, t_max, kind)
        instanced = hits.instance >= 0
        # An instanced hit's prim is a prototype table row, the same in the view.
        flat = scene_index(np.where(instanced, -1, hits.prim), self.faces)
        hits.prim = np.where(instanced, hits.prim, flat).astype(np.int32)
        hits.sphere = scene_index(hits.sphere, self.spheres)
        hits.instance = scene_index(hits.instance, self.instances)
        return hits


def scene_index(view_index, table):
    """View indices (-1: none) to the scene's indices through table."""
    if len(table) == 0:
        return view_index
    return np.where(view_index >= 0, table[np.maximum(view_index, 0)], -1).astype(np.int32)


def visibility_views(scene, stats, instance_set=None):
    """{"camera": view, "shadow": view} for the ray kinds that some object is hidden from;
    empty (nothing to build, nothing to pay per ray) when every object is visible."""
    visibility = getattr(scene, "object_visibility", None)
    if visibility is None:
        return {}
    bits = [visibility[scene.face_object], visibility[scene.spheres.object_id],
            visibility[scene_instances(scene).object_id]]
    views = {}
    for kind, bit in (("camera", VISIBLE_CAMERA), ("shadow", VISIBLE_SHADOW)):
        if all((b & bit).all() for b in bits):
            continue
        views[kind] = VisibilityView(scene, *(np.flatnonzero(b & bit) for b in bits), stats,
                                     instance_set)
    return views


def scene_instances(scene):
    """A scene's Instances (none for the bare namespaces of views and motion slices)."""
    return getattr(scene, "instances", None) or Instances.empty()


def instance_set(scene, recorded, reuse=None):
    """The instance query of a scene's instances, or None when it has none: Embree's own
    instancing (embree_native.NativeInstanceSet) where the library loads, else Lumina's
    walk (instances.InstanceSet). Its prototype BVHs are a visibility view's parent's (the
    subset names it: shared_instances), or reuse's when that was built for the very same
    prototypes by the same kind of query. Embree's instancing takes the scene's flat
    triangles into its top level too (Accelerator.one_query)."""
    instances = scene_instances(scene)
    if not len(instances):
        return None
    shared = getattr(scene, "shared_instances", None)
    if shared is None and reuse is not None and reuse.same_prototypes(scene.prototypes):
        shared = reuse
    table = prototype_table(scene, None if shared is None else shared.table)
    lib = native_library()
    if lib is not None and (shared is None or isinstance(shared, NativeInstanceSet)):
        flat = (scene.vertices, scene.faces) if len(scene.faces) else None
        try:
            return NativeInstanceSet(lib, scene.prototypes, instances, shared, table, flat)
        except NativeError as error:
            tell_fallback(str(error))
    walk_shared = shared if isinstance(shared, InstanceSet) else None
    return InstanceSet(scene.prototypes, instances, recorded, walk_shared, table)
