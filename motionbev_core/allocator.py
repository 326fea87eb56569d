"""glibc malloc tuning for the per-scan buffers (MB-sized clouds, features and tensors).

By default glibc serves every block above its mmap threshold (128 KiB, then adapting) with a
fresh ``mmap`` and trims freed heap memory back to the kernel, so each scan's buffers fault in
their pages again: serialising one 4.6 MB PointCloud2 took 39 ms that way and 8.6 ms with the
settings below (this machine, medians of 9, measured while other work used the cores).
:func:`tune` keeps blocks up to ``MMAP_THRESHOLD`` on the heap and keeps up to
``TRIM_THRESHOLD`` of freed memory for reuse: the process stays a little larger and stops paying
page faults. ``ARENA_MAX`` (one arena) makes every thread allocate from the same heap, so the
memory that :meth:`Segmenter.warmup` faulted in on the main thread serves the node's worker
threads too: with a thread's own arena, the first 8-9 scans of a stream took 12-16 ms to project
instead of 2-3 (delayed mode, this machine), as that worker's arena grew. Settings the user made
through glibc's own environment variables win; ``MOTIONBEV_MALLOC_TUNING=0`` turns this off.
No-op outside glibc.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os

M_TRIM_THRESHOLD = -1   # mallopt parameters (malloc.h)
M_MMAP_THRESHOLD = -3
M_ARENA_MAX = -8
MMAP_THRESHOLD = 32 << 20    # glibc's upper limit for the mmap threshold on 64-bit
TRIM_THRESHOLD = 256 << 20
ARENA_MAX = 1
USER_SETTINGS = ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_", "MALLOC_TOP_PAD_",
                 "MALLOC_ARENA_MAX")


def tune() -> bool:
    """Apply the thresholds to this process (again is harmless); True when they are in effect."""
    if os.environ.get("MOTIONBEV_MALLOC_TUNING", "1") == "0" or _user_tuned():
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # not glibc
        return False
    return bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and \
        bool(mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD)) and bool(mallopt(M_ARENA_MAX, ARENA_MAX))


def _user_tuned() -> bool:
    return any(v in os.environ for v in USER_SETTINGS) or \
        "glibc.malloc" in os.environ.get("GLIBC_TUNABLES", "")
