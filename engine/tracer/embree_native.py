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


class NativeInstances:
    """The prototypes' BVHs and one Embree instance per placement under a top-level BVH,
    on a device of our own; the numpy buffers Embree shares are kept alive here."""

    def __init__(self, lib, prototypes, object_to_world, prototype):
        self.lib = lib
        self.device = lib.rtcNewDevice(None)
        if not self.device:
            raise NativeError("rtcNewDevice failed")
        self._keep = []
        self._scenes = []
        try:
            prototype_scenes = [self._triangle_scene(p.vertices, p.faces) for p in prototypes]
            self.scene = self._new_scene()
            matrices = np.ascontiguousarray(np.asarray(object_to_world)[:, :3, :4], np.float32)
            self._keep.append(matrices)
            base, step = matrices.ctypes.data, matrices.strides[0]
            for i, p in enumerate(np.asarray(prototype)):
                self._attach_instance(prototype_scenes[p], base + i * step, i)
            self._commit(self.scene)
        except Exception:
            self.release()
            raise
        self.valid = aligned_empty(LANES, np.int32)
        self.valid[:] = -1

    def _new_scene(self):
        scene = self.lib.rtcNewScene(self.device)
        self._scenes.append(scene)
        self.lib.rtcSetSceneFlags(scene, SCENE_FLAG_ROBUST)
        return scene

    def _commit(self, scene):
        self.lib.rtcCommitScene(scene)
        code = self.lib.rtcGetDeviceError(self.device)
        if code:
            raise NativeError(f"Embree error {code} while building the instance scene")

    def _triangle_scene(self, vertices, faces):
        """One committed scene of a prototype's triangles (robust mode, as embreex's)."""
        lib = self.lib
        # Embree reads vertices with 16-byte loads: one float of padding past the last.
        v = np.zeros(3 * len(vertices) + 1, np.float32)
        v[:-1] = np.asarray(vertices, np.float32).ravel()
        f = np.ascontiguousarray(faces, np.uint32)
        self._keep += [v, f]
        scene = self._new_scene()
        geometry = lib.rtcNewGeometry(self.device, GEOMETRY_TRIANGLE)
        lib.rtcSetSharedGeometryBuffer(geometry, BUFFER_VERTEX, 0, FORMAT_FLOAT3, v.ctypes.data,
                                       0, 12, len(vertices))
        lib.rtcSetSharedGeometryBuffer(geometry, BUFFER_INDEX, 0, FORMAT_UINT3, f.ctypes.data,
                                       0, 12, len(f))
        lib.rtcCommitGeometry(geometry)
        lib.rtcAttachGeometryByID(scene, geometry, 0)
        lib.rtcReleaseGeometry(geometry)
        self._commit(scene)
        return scene

    def _attach_instance(self, prototype_scene, matrix_address, index):
        lib = self.lib
        geometry = lib.rtcNewGeometry(self.device, GEOMETRY_INSTANCE)
        lib.rtcSetGeometryInstancedScene(geometry, prototype_scene)
        lib.rtcSetGeometryTransform(geometry, 0, FORMAT_FLOAT3X4_ROW_MAJOR, matrix_address)
        lib.rtcCommitGeometry(geometry)
        lib.rtcAttachGeometryByID(self.scene, geometry, index)
        lib.rtcReleaseGeometry(geometry)

    def release(self):
        """Free the Embree scenes and device (also on garbage collection)."""
        lib, scenes = self.lib, self._scenes
        self._scenes = []
        for scene in scenes:
            lib.rtcReleaseScene(scene)
        if self.device:
            lib.rtcReleaseDevice(self.device)
            self.device = None

    def __del__(self):
        if getattr(self, "lib", None) is not None:
            self.release()

    def packets(self, origins, directions, t_max):
        """(P, PACKET_FLOATS) float32 packets of (N, 3) float32 rays, lanes past N inactive
        (tfar below tnear), and N."""
        n = len(origins)
        p = -(-n // LANES)
        buffer = aligned_empty(p * PACKET_FLOATS).reshape(p, PACKET_FLOATS)
        ray = buffer[:, :RAY_FIELDS * LANES].reshape(p, RAY_FIELDS, LANES)
        lanes = np.zeros((p * LANES, RAY_FIELDS), np.float32)
        lanes[:n, 0:3] = origins
        lanes[:n, 4:7] = directions
        lanes[:n, TFAR] = t_max
        lanes[n:, TFAR] = -1.0
        lanes[:, 9] = np.array(INVALID_ID, np.uint32).view(np.float32)  # ray mask: all
        ray[:] = lanes.reshape(p, LANES, RAY_FIELDS).transpose(0, 2, 1)
        return buffer, n

    def _run(self, function, buffer):
        valid, scene = self.valid.ctypes.data, self.scene
        base = buffer.ctypes.data
        for address in range(base, base + len(buffer) * PACKET_BYTES, PACKET_BYTES):
            function(valid, scene, address, None)

    def nearest(self, origins, directions, t_max):
        """Nearest hits of (N, 3) float32 rays within t_max (N,): t (float32, t_max where
        none), prototype face (-1: none), instance (-1: none), u, v."""
        buffer, n = self.packets(origins, directions, t_max)
        ints = buffer.view(np.uint32)
        ints[:, HIT_GEOM * LANES:(HIT_GEOM + 1) * LANES] = INVALID_ID
        ints[:, HIT_INST * LANES:(HIT_INST + 1) * LANES] = INVALID_ID
        self._run(self.lib.rtcIntersect16, buffer)

        def field(k, view=buffer):
            return view[:, k * LANES:(k + 1) * LANES].reshape(-1)[:n]

        instance = field(HIT_INST, ints).astype(np.int64)
        instance[instance == INVALID_ID] = -1
        prim = np.where(instance >= 0, field(HIT_PRIM, ints).astype(np.int64), -1)
        return field(TFAR).copy(), prim, instance, field(HIT_U).copy(), field(HIT_V).copy()

    def occluded(self, origins, directions, t_max):
        """True where an instance lies along (N, 3) float32 rays within t_max (Embree sets
        an occluded ray's tfar to -inf)."""
        buffer, n = self.packets(origins, directions, t_max)
        self._run(self.lib.rtcOccluded16, buffer)
        tfar = buffer[:, TFAR * LANES:(TFAR + 1) * LANES].reshape(-1)[:n]
        return np.isneginf(tfar)
