"""Embree's own instancing through the libembree4 that the embreex wheels ship
(docs/instancing.md, "Native instancing").

embreex's Python API builds triangle meshes only, but its wheels carry Embree 4 as a shared
library whose C API has instance geometry (RTC_GEOMETRY_TYPE_INSTANCE): one BVH per
prototype, one instance per placement with its 3x4 matrix, one top-level BVH over the
instances, and Embree walks both levels itself. This module reaches that C API with ctypes:
it finds the library next to the installed embreex package, builds the two levels, and
answers nearest-hit and any-hit queries for rays in packets of 16 (rtcIntersect16 and
rtcOccluded16 on 64-byte aligned structure-of-arrays packets: Embree 4 has no stream API,
so the widest call takes 16 rays and the Python loop runs over packets).

Struct layouts follow Embree 4's include/embree4/rtcore_ray.h (RTCRayHit16): the ray's 12
fields of 16 lanes, then the hit's Ng (3), u, v, primID, geomID, instID[levels][16] (and
instPrimID[levels][16] where instance arrays are built in). instID[0] sits at the same
place whatever the level count, and the packet stride below leaves room for up to 6 levels.
"""

import ctypes
import glob
import os

import numpy as np

from .instances import PlacedInstances
from .spheres import transform_rays
from .vec import aos

LANES = 16
# Float offsets (in lanes) of RTCRayHit16's fields.
RAY_FIELDS = 12  # org xyz, tnear, dir xyz, time, tfar, mask, id, flags
HIT_U, HIT_V, HIT_PRIM, HIT_GEOM, HIT_INST = 15, 16, 17, 18, 19
TFAR = 8
PACKET_FLOATS = 32 * LANES  # 2048 bytes: room for the hit's instance stack
PACKET_BYTES = 4 * PACKET_FLOATS
ALIGN = 64

GEOMETRY_TRIANGLE, GEOMETRY_INSTANCE = 0, 121
BUFFER_INDEX, BUFFER_VERTEX = 0, 1
FORMAT_UINT3, FORMAT_FLOAT3, FORMAT_FLOAT3X4_ROW_MAJOR = 0x5003, 0x9003, 0x9134
SCENE_FLAG_ROBUST = 1 << 2
INVALID_ID = 0xFFFFFFFF

# Where each platform's embreex wheel puts libembree4, relative to site-packages (the
# manylinux and Windows wheels in embreex.libs/, the macOS ones in embreex/.dylibs/).
LIBRARY_PATTERNS = ("embreex.libs/libembree4*.so*", "embreex/.dylibs/libembree4*.dylib",
                    "embreex.libs/embree4*.dll")

_VOID_P = ctypes.c_void_p
_SIGNATURES = {
    "rtcNewDevice": (_VOID_P, [ctypes.c_char_p]),
    "rtcReleaseDevice": (None, [_VOID_P]),
    "rtcGetDeviceError": (ctypes.c_int, [_VOID_P]),
    "rtcNewScene": (_VOID_P, [_VOID_P]),
    "rtcSetSceneFlags": (None, [_VOID_P, ctypes.c_int]),
    "rtcCommitScene": (None, [_VOID_P]),
    "rtcReleaseScene": (None, [_VOID_P]),
    "rtcNewGeometry": (_VOID_P, [_VOID_P, ctypes.c_int]),
    "rtcSetSharedGeometryBuffer": (None, [_VOID_P, ctypes.c_int, ctypes.c_uint, ctypes.c_int,
                                          _VOID_P, ctypes.c_size_t, ctypes.c_size_t,
                                          ctypes.c_size_t]),
    "rtcSetGeometryInstancedScene": (None, [_VOID_P, _VOID_P]),
    "rtcSetGeometryTransform": (None, [_VOID_P, ctypes.c_uint, ctypes.c_int, _VOID_P]),
    "rtcCommitGeometry": (None, [_VOID_P]),
    "rtcAttachGeometryByID": (None, [_VOID_P, _VOID_P, ctypes.c_uint]),
    "rtcReleaseGeometry": (None, [_VOID_P]),
    "rtcIntersect16": (None, [_VOID_P, _VOID_P, _VOID_P, _VOID_P]),
    "rtcOccluded16": (None, [_VOID_P, _VOID_P, _VOID_P, _VOID_P]),
}

_LOADED = {}


def library_path(site_dirs=None):
    """The libembree4 shipped with the installed embreex (None when there is none):
    looked for next to the embreex package, where its wheel puts it."""
    if site_dirs is None:
        try:
            import embreex
        except ImportError:
            return None
        site_dirs = [os.path.dirname(os.path.dirname(os.path.abspath(embreex.__file__)))]
    for site in site_dirs:
        for pattern in LIBRARY_PATTERNS:
            found = sorted(glob.glob(os.path.join(site, pattern)))
            if found:
                return found[0]
    return None


def load_library(path=None):
    """(ctypes library, None) or (None, why not): the embreex package is imported first,
    so that the library and its TBB are the ones embreex already loaded."""
    key = path or "default"
    if key in _LOADED:
        return _LOADED[key]
    try:
        import embreex.rtcore_scene  # noqa: F401 - loads libembree4 and TBB
    except ImportError as error:
        return _LOADED.setdefault(key, (None, f"embreex could not be imported ({error})"))
    path = path or library_path()
    if path is None or not os.path.exists(path):
        return _LOADED.setdefault(key, (None, "no libembree4 next to the embreex package"))
    try:
        lib = ctypes.CDLL(path)
        for name, (restype, argtypes) in _SIGNATURES.items():
            function = getattr(lib, name)
            function.restype, function.argtypes = restype, argtypes
    except (OSError, AttributeError) as error:
        return _LOADED.setdefault(key, (None, f"{os.path.basename(path)}: {error}"))
    return _LOADED.setdefault(key, (lib, None))


def aligned_empty(count, dtype=np.float32):
    """An uninitialised 1-D array whose data starts on a 64-byte boundary (Embree's
    16-wide packets and valid masks must)."""
    itemsize = np.dtype(dtype).itemsize
    raw = np.empty(count * itemsize + ALIGN, np.uint8)
    start = -raw.ctypes.data % ALIGN
    return raw[start:start + count * itemsize].view(dtype)


class NativeError(RuntimeError):
    """Embree reported an error while the native instance scene was built."""


class NativeDevice:
    """An Embree device of our own and the scenes made on it, released together."""

    def __init__(self, lib):
        self.lib = lib
        self.handle = lib.rtcNewDevice(None)
        if not self.handle:
            raise NativeError("rtcNewDevice failed")
        self.scenes = []
        self.keep = []  # numpy buffers Embree shares: alive as long as the device

    def new_scene(self, owned=True):
        """A robust-mode scene; owned: released with the device (else by the caller)."""
        scene = self.lib.rtcNewScene(self.handle)
        if not scene:
            raise NativeError("rtcNewScene failed")
        if owned:
            self.scenes.append(scene)
        self.lib.rtcSetSceneFlags(scene, SCENE_FLAG_ROBUST)
        return scene

    def commit(self, scene):
        self.lib.rtcCommitScene(scene)
        code = self.lib.rtcGetDeviceError(self.handle)
        if code:
            raise NativeError(f"Embree error {code} while building the instance scene")

    def release(self):
        """Free the scenes and the device (also on garbage collection)."""
        lib, scenes = self.lib, self.scenes
        self.scenes = []
        for scene in reversed(scenes):
            lib.rtcReleaseScene(scene)
        if self.handle:
            lib.rtcReleaseDevice(self.handle)
            self.handle = None

    def __del__(self):
        if getattr(self, "lib", None) is not None:
            self.release()


class NativePrototypes:
    """One committed Embree scene per prototype (robust mode, as embreex's), in object
    space, on a device of our own: what every top level of the same prototypes shares."""

    def __init__(self, lib, prototypes):
        self.device = NativeDevice(lib)
        self.scenes = [self._triangle_scene(p.vertices, p.faces) for p in prototypes]

    def _triangle_scene(self, vertices, faces):
        device = self.device
        lib = device.lib
        # Embree reads vertices with 16-byte loads: one float of padding past the last.
        v = np.zeros(3 * len(vertices) + 1, np.float32)
        v[:-1] = np.asarray(vertices, np.float32).ravel()
        f = np.ascontiguousarray(faces, np.uint32)
        device.keep += [v, f]
        scene = device.new_scene()
        geometry = lib.rtcNewGeometry(device.handle, GEOMETRY_TRIANGLE)
        lib.rtcSetSharedGeometryBuffer(geometry, BUFFER_VERTEX, 0, FORMAT_FLOAT3,
                                       v.ctypes.data, 0, 12, len(vertices))
        lib.rtcSetSharedGeometryBuffer(geometry, BUFFER_INDEX, 0, FORMAT_UINT3,
                                       f.ctypes.data, 0, 12, len(f))
        lib.rtcCommitGeometry(geometry)
        lib.rtcAttachGeometryByID(scene, geometry, 0)
        lib.rtcReleaseGeometry(geometry)
        device.commit(scene)
        return scene


class NativeInstances:
    """One Embree instance per placement (its float32 3x4 matrix) of the prototypes'
    scenes, under a top-level scene, answering queries in packets of 16 rays."""

    def __init__(self, prototypes, object_to_world, prototype):
        self.prototypes = prototypes  # NativePrototypes: alive as long as this level
        device = prototypes.device
        lib = self.lib = device.lib
        # Its own scene, released with it (a viewport makes a new level per update).
        self.scene = device.new_scene(owned=False)
        matrices = np.ascontiguousarray(np.asarray(object_to_world)[:, :3, :4], np.float32)
        base, step = matrices.ctypes.data, matrices.strides[0]
        for i, p in enumerate(np.asarray(prototype)):
            geometry = lib.rtcNewGeometry(device.handle, GEOMETRY_INSTANCE)
            lib.rtcSetGeometryInstancedScene(geometry, prototypes.scenes[p])
            lib.rtcSetGeometryTransform(geometry, 0, FORMAT_FLOAT3X4_ROW_MAJOR, base + i * step)
            lib.rtcCommitGeometry(geometry)
            lib.rtcAttachGeometryByID(self.scene, geometry, i)
            lib.rtcReleaseGeometry(geometry)
        device.commit(self.scene)
        self.valid = aligned_empty(LANES, np.int32)
        self.valid[:] = -1

    def __del__(self):
        scene, self.scene = getattr(self, "scene", None), None
        if scene:
            self.lib.rtcReleaseScene(scene)

    def _run(self, function, buffer):
        """One Embree call per packet (the chunk loop: about 0.9 us a packet)."""
        valid, scene = self.valid.ctypes.data, self.scene
        base = buffer.ctypes.data
        for address in range(base, base + len(buffer) * PACKET_BYTES, PACKET_BYTES):
            function(valid, scene, address, None)

    def nearest(self, origins, directions, t_max):
        """Nearest hits of (N, 3) float32 rays within t_max (N,) float32: t (float32,
        t_max where none), prototype face (-1: none), instance (-1: none), u, v."""
        parts = [self._nearest_chunk(*chunk) for chunk in chunks(origins, directions, t_max)]
        return tuple(np.concatenate(p) for p in zip(*parts))

    def _nearest_chunk(self, origins, directions, t_max):
        buffer, n = packets(origins, directions, t_max)
        ints = buffer.view(np.uint32)
        ints[:, HIT_GEOM * LANES:(HIT_GEOM + 1) * LANES] = INVALID_ID
        ints[:, HIT_INST * LANES:(HIT_INST + 1) * LANES] = INVALID_ID
        self._run(self.lib.rtcIntersect16, buffer)
        instance = lane_field(ints, HIT_INST, n).astype(np.int64)
        instance[instance == INVALID_ID] = -1
        prim = np.where(instance >= 0, lane_field(ints, HIT_PRIM, n).astype(np.int64), -1)
        return (lane_field(buffer, TFAR, n), prim, instance, lane_field(buffer, HIT_U, n),
                lane_field(buffer, HIT_V, n))

    def occluded(self, origins, directions, t_max):
        """True where an instance lies along (N, 3) float32 rays within t_max (Embree sets
        an occluded ray's tfar to -inf)."""
        parts = []
        for o, d, t in chunks(origins, directions, t_max):
            buffer, n = packets(o, d, t)
            self._run(self.lib.rtcOccluded16, buffer)
            parts.append(np.isneginf(lane_field(buffer, TFAR, n)))
        return np.concatenate(parts) if parts else np.zeros(0, bool)


# Rays packed at a time: 4096 packets, 8 MB.
CHUNK_RAYS = 4096 * LANES


def chunks(origins, directions, t_max):
    """(origins, directions, t_max) slices of at most CHUNK_RAYS rays."""
    n = len(origins)
    return [(origins[i:i + CHUNK_RAYS], directions[i:i + CHUNK_RAYS], t_max[i:i + CHUNK_RAYS])
            for i in range(0, max(n, 1), CHUNK_RAYS)]


def lane_field(buffer, k, n):
    """Field k (in lanes) of every packet, as a fresh (n,) array."""
    return buffer[:, k * LANES:(k + 1) * LANES].reshape(-1)[:n].copy()


def packets(origins, directions, t_max):
    """(P, PACKET_FLOATS) float32 RTCRayHit16 packets of (N, 3) float32 rays, lanes past N
    inactive (tfar below tnear), and N."""
    n = len(origins)
    p = -(-n // LANES)
    buffer = aligned_empty(p * PACKET_FLOATS).reshape(p, PACKET_FLOATS)
    lanes = np.zeros((p * LANES, RAY_FIELDS), np.float32)
    lanes[:n, 0:3] = origins
    lanes[:n, 4:7] = directions
    lanes[:n, TFAR] = t_max
    lanes[n:, TFAR] = -1.0
    lanes[:, 9] = np.array(INVALID_ID, np.uint32).view(np.float32)  # ray mask: every geometry
    ray = buffer[:, :RAY_FIELDS * LANES].reshape(p, RAY_FIELDS, LANES)
    ray[:] = lanes.reshape(p, LANES, RAY_FIELDS).transpose(0, 2, 1)
    return buffer, n


# Set to "walk" to trace instances with Lumina's own two-level walk (instances.py).
INSTANCING_VARIABLE = "LUMINA_INSTANCING"
_TOLD = set()


def native_library():
    """The loaded libembree4 for Embree's own instancing, or None: when the variable
    LUMINA_INSTANCING says "walk", or the library cannot be loaded (said once a process,
    with what is used instead)."""
    if os.environ.get(INSTANCING_VARIABLE, "").strip().lower() == "walk":
        return None
    lib, why = load_library()
    if lib is None:
        tell_fallback(why)
    return lib


def tell_fallback(why):
    """One message a process for each reason the walk replaces Embree's instancing."""
    if why not in _TOLD:
        _TOLD.add(why)
        print(f"Lumina: Embree's own instancing is not available ({why}); instances are "
              "traced by Lumina's two-level walk instead (slower)")


class NativeInstanceSet(PlacedInstances):
    """A SceneData's instances traced by Embree's own instancing: the interface of the
    walk's InstanceSet (instances.py), hits in the same terms (instance, prototype table
    row, u, v, world t), so shading reads them as it reads the walk's."""

    kind = "Embree instances"
    ray_kind = "instance (Embree)"

    def __init__(self, lib, prototypes, instances, shared=None, table=None):
        """shared: a NativeInstanceSet of the same prototypes whose BVHs and table this
        one uses (a visibility view, the viewport when only matrices changed)."""
        super().__init__(prototypes, instances, shared, table)
        self.native_prototypes = (shared.native_prototypes if shared is not None
                                  else NativePrototypes(lib, prototypes))
        self.native = NativeInstances(self.native_prototypes, instances.object_to_world,
                                      instances.prototype)

    @property
    def scenes(self):
        """The prototypes' Embree scenes (shared with views and the viewport's rebuilds)."""
        return self.native_prototypes.scenes

    def nearest_hits(self, origins, directions, t_max):
        """The rays of (3, N) origins and unit directions whose nearest instance hit lies
        within t_max (N,): their indices (ascending), t (float64), instance, prototype
        table row, barycentrics u and v, and the number of rays traced."""
        n = origins.shape[1]
        t, face, instance, u, v = self.native.nearest(aos(origins), aos(directions),
                                                      embree_limit(t_max, n))
        rows = np.flatnonzero(instance >= 0)
        inst = instance[rows].astype(np.int32)
        return (rows, t[rows].astype(np.float64), inst, self.row_offset[inst] + face[rows],
                u[rows], v[rows], n)

    def any_hit(self, origins, directions, t_max):
        """True where an instance lies along (N, 3) float32 rows within t_max (shadow
        rays), and the number of rays traced."""
        o = np.ascontiguousarray(origins, np.float32)
        d = np.ascontiguousarray(directions, np.float32)
        return self.native.occluded(o, d, embree_limit(t_max, len(o))), len(o)

    def placement_rounding(self, instance, magnitude):
        """Embree takes the float32 world origin into object space itself, in float32, by
        its float32 inverse of the float32 matrix: a few float32 roundings of
        |M^-1| (|M| |p| + |T|) + |T^-1| in object space (pbrt-v4's Transform of a Point3fi),
        carried back to world space by |M|."""
        from .interaction import gamma
        zero = np.zeros_like(magnitude)
        inverse = np.abs(np.take(self.to_object, instance, axis=1))
        local = gamma(PLACEMENT_ROUNDINGS) * transform_rays(inverse, magnitude, zero)[0]
        return transform_rays(np.abs(np.take(self.to_world, instance, axis=1)), zero, local)[1]


# Float32 roundings between the world origin and Embree's object-space origin: the matrix
# rounded (1), its inverse (a cofactor and a division each: 4), the point transform (3).
PLACEMENT_ROUNDINGS = 8
T_INFINITY = np.float32(1e30)


def embree_limit(t_max, n):
    """(n,) float32 tfar of float64 t_max (a scalar or (n,)), capped where Embree's
    t * dir cannot overflow."""
    return np.minimum(np.broadcast_to(np.asarray(t_max, np.float64), (n,)),
                      T_INFINITY).astype(np.float32)
