"""Keep freed host memory mapped, so large CPU tensors do not page-fault on every allocation.

glibc serves allocations above its mmap threshold (at most 32 MB) with a fresh ``mmap`` and gives
them back with ``munmap`` when freed. An MPI at 256×256 with 64 planes is 67 MB per tensor, and a
rendered view or a training step allocates dozens of such tensors: each one is mapped again, and
the kernel zero-fills it page by page on first touch. Measured on the 2-core benchmark machine
(docs/benchmarks.md): 136 000 page faults and 0.32 s of system time per novel view against 0.22 s
of actual work. Serving every allocation from the heap and never trimming it back keeps the pages
mapped for the next tensor of the same size (the resident memory grows to what the largest live
set needs, fragmentation included, and stays there until the process ends). "Never" matters: at 256×256,
64 planes, batch 4 a training step frees more than 2 GB at the top of the heap at once, and a
finite threshold (the largest ``mallopt`` takes is 2**31 − 1) gave it back and faulted it in again,
up to 1.3 million page faults and 6–13 s of system time per 20–26 s step; with trimming off, a
handful per step once the heap has grown to its size (within the first few steps).

Importing ``mononerf`` applies it (glibc on Linux only; elsewhere nothing changes). Set
``MONONERF_SYSTEM_MALLOC=1`` to keep the C library's defaults.
"""

import ctypes
import ctypes.util
import logging
import os
import sys

log = logging.getLogger(__name__)

M_TRIM_THRESHOLD, M_MMAP_MAX = -1, -4  # mallopt parameters, <malloc.h>
NEVER_TRIM = -1  # M_TRIM_THRESHOLD of -1 disables trimming (mallopt(3))


def keep_freed_memory() -> bool:
    """Disable glibc's mmap for large blocks and its heap trimming; True if applied."""
    if not sys.platform.startswith("linux") or os.environ.get("MONONERF_SYSTEM_MALLOC") == "1":
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # not glibc (musl has no mallopt)
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    applied = mallopt(M_MMAP_MAX, 0) == 1 and mallopt(M_TRIM_THRESHOLD, NEVER_TRIM) == 1
    if not applied:
        log.warning("mallopt refused the allocator settings; large tensors page-fault on every allocation")
    return applied
