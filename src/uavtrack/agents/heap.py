"""Keep freed memory in the process heap (glibc), so that the learners' per-update tensors do
not page-fault.

A batched update allocates and frees tensors of about 2K x 128 x 64 floats (1 MiB at K=16). glibc
serves blocks above its mmap threshold (128 KiB, raised dynamically up to 32 MiB) with fresh
``mmap`` pages and trims the top of the heap back to the kernel once more than the trim
threshold is free; either way the next update's tensors land on new pages that the kernel must
zero on first touch. At K >= 16 that was 150-270 minor page faults per update and about 12-15%
of its time (benchmarks/train_throughput.py, docs/model.md §4.7); from K = 8 down, none. Fixing
both thresholds stops it: the freed blocks are reused, already mapped. Only where memory is put
changes, never a number (the products and their rounding are the same).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3  # glibc's mallopt parameters (malloc.h)
MMAP_THRESHOLD = 32 << 20  # glibc's largest (DEFAULT_MMAP_THRESHOLD_MAX on 64-bit)
TRIM_THRESHOLD = 256 << 20

_done: bool | None = None


def retain_freed_memory() -> bool:
    """Set glibc's mmap and trim thresholds once per process (Linux with glibc; elsewhere a
    no-op). Returns whether they are set. Costs at most ``TRIM_THRESHOLD`` of freed memory kept
    in the heap instead of returned to the system."""
    global _done
    if _done is not None:
        return _done
    _done = False
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # not glibc (musl has no mallopt)
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    _done = bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(
        mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD))
    return _done
