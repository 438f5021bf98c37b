"""Keep freed memory in the process between numpy operations (glibc's malloc).

A batch of 64k rays makes every numpy temporary 256-512 KiB. glibc returns freed memory at
the top of its heap to the kernel once more than its trim threshold (dynamic: about 1 MiB
after the first large free) is free, and maps blocks above its mmap threshold one by one, so
nearly every temporary was fresh pages: a page fault per 4 KiB, which cost the showcase's
sphere cull 15 ms where its arithmetic took 2.4 ms (docs/benchmarks.md, issue 17 item 2).
Raising both thresholds keeps a render's working set mapped; the memory a render peaks at
is the same, and up to RETAIN_BYTES of it stays with the process between renders.

Other C libraries (macOS, Windows, musl) have no mallopt and keep their own policy.
"""

import ctypes
import ctypes.util

# mallopt parameters (glibc malloc.h).
M_TRIM_THRESHOLD = -1
M_TOP_PAD = -2
M_MMAP_THRESHOLD = -3

# Free memory a process keeps instead of returning it to the kernel, and the block size
# from which glibc maps blocks of their own (its dynamic ceiling on 64-bit systems).
RETAIN_BYTES = 64 * 1024 * 1024
MMAP_BYTES = 32 * 1024 * 1024
TOP_PAD_BYTES = 16 * 1024 * 1024

_applied = None  # None: not tried yet; then whether mallopt took the settings


def retain_freed_memory():
    """Set glibc's thresholds once per process; False where there is no glibc mallopt."""
    global _applied
    if _applied is None:
        _applied = _mallopt_all(((M_MMAP_THRESHOLD, MMAP_BYTES),
                                 (M_TRIM_THRESHOLD, RETAIN_BYTES),
                                 (M_TOP_PAD, TOP_PAD_BYTES)))
    return _applied


def _mallopt_all(settings):
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError, TypeError):
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    return all(mallopt(param, value) == 1 for param, value in settings)
