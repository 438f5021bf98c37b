"""Objects that cross a process boundary: their numpy arrays ride apart from the rest.

`pack` pickles any object (a SceneData, a Film, whatever fields they gain) with each numpy
array left out: pickle's persistent_id hook sees every array at any depth of dataclasses,
lists, dicts and plain objects, so nothing here names a field. `SharedArrays` lays the
arrays out in one multiprocessing.shared_memory segment for worker processes (one copy on
the machine, however many workers); a Dask cluster ships them as they are. `unpack` puts
the arrays back, as views of the segment.

Module names in the pickle are the sending process's (lumina.engine.tracer.scene, or
bl_ext.user_default.lumina... inside Blender); a worker imports the tracer under a name of
its own, so unpack maps the sender's tracer package onto the receiver's.
"""

import hashlib
import io
import pickle
from dataclasses import dataclass
from multiprocessing import shared_memory

import numpy as np

# Byte alignment of each array in a segment (a cache line; numpy's SIMD loops like it).
ALIGN = 64
TRACER_PACKAGE = __package__


@dataclass
class Packed:
    """An object pickled without its arrays (`skeleton`), the arrays in the order the
    skeleton refers to them, and the tracer package the skeleton's classes live in."""

    skeleton: bytes
    arrays: list
    package: str = TRACER_PACKAGE

    def digest(self, memo=None):
        """A hash of the whole object, arrays included: equal objects, equal digests.
        memo: {id(array): (array, its digest)} shared by digests of objects that share
        arrays (a scene and its geometry), so each array is hashed once."""
        memo = {} if memo is None else memo
        # SHA-1 for speed, not security (the CPU's SHA instructions: 0.68 s/GB measured,
        # blake2b 1.85): it tells one export from the next, nobody forges a scene.
        h = hashlib.sha1(self.skeleton, usedforsecurity=False)
        for a in self.arrays:
            if id(a) not in memo:
                part = hashlib.sha1(f"{a.dtype.str}{a.shape}".encode(), usedforsecurity=False)
                part.update(np.ascontiguousarray(a).reshape(-1).view(np.uint8))
                memo[id(a)] = (a, part.digest())
            h.update(memo[id(a)][1])
        return h.hexdigest()


class _ArrayPickler(pickle.Pickler):
    def __init__(self, file):
        super().__init__(file, protocol=pickle.HIGHEST_PROTOCOL)
        self.arrays = []
        self._index = {}  # id(array) -> its number: an array referred to twice stays one

    def persistent_id(self, obj):
        if type(obj) is not np.ndarray or obj.dtype.hasobject:
            return None
        key = id(obj)
        if key not in self._index:
            self._index[key] = len(self.arrays)
            self.arrays.append(obj)
        return self._index[key]


class _ArrayUnpickler(pickle.Unpickler):
    def __init__(self, file, arrays, package):
        super().__init__(file)
        self.arrays = arrays
        self.package = package

    def persistent_load(self, pid):
        return self.arrays[pid]

    def find_class(self, module, name):
        if module == self.package or module.startswith(self.package + "."):
            module = TRACER_PACKAGE + module[len(self.package):]
        return super().find_class(module, name)


def pack(obj):
    buffer = io.BytesIO()
    pickler = _ArrayPickler(buffer)
    pickler.dump(obj)
    return Packed(buffer.getvalue(), pickler.arrays)


def unpack(packed, arrays=None):
    """The object back; `arrays` (default: packed.arrays) replace the packed ones, e.g.
    views of a shared segment."""
    arrays = packed.arrays if arrays is None else arrays
    return _ArrayUnpickler(io.BytesIO(packed.skeleton), arrays, packed.package).load()


def array_layout(arrays):
    """(offset, shape, dtype, Fortran order) of each array in a segment, and its size."""
    layout, offset = [], 0
    for a in arrays:
        fortran = bool(a.flags.f_contiguous and not a.flags.c_contiguous)
        layout.append((offset, a.shape, a.dtype.str, fortran))
        offset += -(-a.nbytes // ALIGN) * ALIGN
    return layout, offset


def segment_views(buffer, layout, writable):
    views = []
    for offset, shape, dtype, fortran in layout:
        dtype = np.dtype(dtype)
        count = int(np.prod(shape, dtype=np.int64))
        view = np.frombuffer(buffer, dtype, count, offset).reshape(shape,
                                                                   order="F" if fortran else "C")
        view.flags.writeable = writable
        views.append(view)
    return views


def attach_segment(name):
    """Open an existing segment without handing it to this process's resource tracker
    (Python 3.11 registers every attached segment and unlinks it when the attaching
    process exits: CPython issue 82300); its creator owns it."""
    try:
        return Segment(name=name, track=False)  # Python 3.13+
    except TypeError:
        from multiprocessing import resource_tracker
        register = resource_tracker.register
        resource_tracker.register = lambda *args: None
        try:
            return Segment(name=name)
        finally:
            resource_tracker.register = register


class Segment(shared_memory.SharedMemory):
    """A SharedMemory that, garbage collected while arrays still view it (a Film kept past
    its render, at interpreter exit), leaves the unmapping to the process's end instead of
    printing a BufferError."""

    def __del__(self):
        try:
            super().__del__()
        except BufferError:
            pass


class SharedArrays:
    """The arrays of a Packed object copied into one shared-memory segment, and what a
    worker needs to map them back: the segment's name and the layout."""

    def __init__(self, packed):
        self.layout, size = array_layout(packed.arrays)
        self.segment = Segment(create=True, size=max(size, 1))
        self.name = self.segment.name
        self.fill(packed)

    def fill(self, packed):
        """Copy packed's arrays (this segment's layout) into the segment; they and its
        skeleton are what the segment holds now."""
        views = segment_views(self.segment.buf, self.layout, True)
        for view, array in zip(views, packed.arrays):
            view[...] = array
        views = view = None  # no view may outlive the copy: close() needs none left
        self.skeleton = Packed(packed.skeleton, [], packed.package)

    def spec(self):
        """What crosses the pipe, in builtin types only (the receiver's pickle knows none
        of the sender's module names): segment name, layout, skeleton, its package."""
        return self.name, self.layout, self.skeleton.skeleton, self.skeleton.package

    def unlink(self):
        """Remove the segment's name (its memory lives while a process maps it)."""
        try:
            self.segment.unlink()
        except FileNotFoundError:
            pass

    def views(self):
        """The object again, its arrays writable views of the segment (the scheduling
        process's Film)."""
        return unpack(self.skeleton, segment_views(self.segment.buf, self.layout, True))


def open_shared(spec, writable=False, segment=None):
    """(segment, object) of a SharedArrays.spec(): the object's arrays view the segment
    (`segment`: one this process maps already), read-only unless writable (a Film the
    workers write into)."""
    name, layout, skeleton, package = spec
    segment = attach_segment(name) if segment is None else segment
    views = segment_views(segment.buf, layout, writable)
    return segment, unpack(Packed(skeleton, views, package))


def close_when_unused(segments):
    """Close the segments no array views any longer; return those still in use."""
    still = []
    for segment in segments:
        try:
            segment.close()
        except BufferError:
            still.append(segment)
    return still
