"""Large buffers from the heap: glibc malloc settings for vsrl's long-running processes.

glibc serves an allocation larger than its mmap threshold (128 KiB at start) with a fresh
``mmap`` and hands it back to the kernel on ``free``. A 640 x 480 rgb frame is 0.9 MB, and each
iteration makes several such buffers (the renderer's read-back, the lens remap, an image
message serialised into DDS and the one taken out of it), so every frame's buffers were new
pages, each faulted in and zeroed by the kernel. On the 2-core VMs this project runs on, that
was about 2 ms of a ROS lockstep round trip (an image one way, a twist back: 2.6 to 3.1 ms
before, 1.0 to 1.1 ms after, docs/bench/ros.md) and a visible share of an in-process iteration.

:func:`keep_large_buffers` raises the mmap threshold (which also stops glibc from adjusting it)
and the trim threshold, so freed frames stay in the heap and the next frame reuses them. It
changes where memory comes from, never what is computed. Entry points call it (``vsrl.run``,
the ``vsrl ros`` commands, the benchmarks); importing vsrl as a library changes nothing.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

#: mallopt parameters (glibc's malloc.h)
M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
#: allocations up to this size come from the heap: above a 4K rgb frame (25 MB); glibc accepts
#: at most 32 MiB here on 64-bit machines.
MMAP_THRESHOLD = 32 << 20
#: free memory at the heap's top kept for reuse before glibc gives it back to the kernel
TRIM_THRESHOLD = 128 << 20

_applied: bool | None = None


def keep_large_buffers() -> bool:
    """Apply the settings above to this process (once); whether they are in force.

    False where the C library is not glibc (macOS, musl) or refuses them: nothing changes then.
    """
    global _applied
    if _applied is None:
        _applied = _mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD) and _mallopt(M_TRIM_THRESHOLD,
                                                                           TRIM_THRESHOLD)
    return _applied


def _mallopt(param: int, value: int) -> bool:
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # not glibc
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    return mallopt(param, value) == 1
