"""Keep freed memory mapped, so that large pools do not fault their buffers in afresh at every call.

A cost of B = 1000 hypotheses allocates and frees temporaries of tens of MB each (nodes, normals,
the pool's z-buffer: 77 MB at a quarter of 640 × 480). glibc's malloc serves each from a fresh
``mmap`` and returns it with ``munmap`` when torch frees it, so every call touches its buffers'
pages for the first time again: on a CPU the page faults cost as much as some of the arithmetic
(filling the z-buffer alone took 33 ms at B = 1000, session 25). ``keep_freed_memory(True)`` sets
``M_MMAP_MAX = 0`` (large blocks come from the heap too) and a trim threshold of 2 GiB (freed heap
is kept, not returned), so that the next call reuses pages already mapped. It is process-wide:
the process's resident size then stays at its peak. The ``torchtrack`` command turns it on (set
``TORCHTRACK_KEEP_MEMORY=0`` to leave malloc alone); a library user calls it where a process runs
large pools. Measured by ``python scripts/memory_bench.py`` (README, *Benchmarks*).
"""
from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys

M_TRIM_THRESHOLD, M_MMAP_MAX = -1, -4                 # mallopt parameters (malloc.h)
DEFAULT_TRIM_THRESHOLD, DEFAULT_MMAP_MAX = 128 * 1024, 65536
KEPT_TRIM_THRESHOLD = 2 ** 31 - 1

_libc = None
_state = {"kept": False}


def _glibc():
    global _libc
    if _libc is None:
        _libc = False
        if sys.platform.startswith("linux"):
            try:
                lib = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
                if hasattr(lib, "mallopt") and hasattr(lib, "gnu_get_libc_version"):
                    _libc = lib
            except OSError:
                pass
    return _libc or None


def keep_freed_memory(enable: bool = True) -> bool:
    """Keep (``enable``) or return (glibc's defaults) freed memory; True where it took effect
    (Linux with glibc), False elsewhere (nothing is changed there)."""
    lib = _glibc()
    if lib is None:
        return False
    if enable:
        ok = lib.mallopt(M_MMAP_MAX, 0) == 1 and lib.mallopt(M_TRIM_THRESHOLD, KEPT_TRIM_THRESHOLD) == 1
    else:
        ok = lib.mallopt(M_MMAP_MAX, DEFAULT_MMAP_MAX) == 1 and lib.mallopt(M_TRIM_THRESHOLD, DEFAULT_TRIM_THRESHOLD) == 1
        if ok and hasattr(lib, "malloc_trim"):
            lib.malloc_trim(0)
    if ok:
        _state["kept"] = bool(enable)
    return bool(ok)


def memory_kept() -> bool:
    """Whether ``keep_freed_memory(True)`` is in effect."""
    return _state["kept"]


def keep_freed_memory_from_env() -> bool:
    """``keep_freed_memory(True)`` unless ``TORCHTRACK_KEEP_MEMORY`` is ``0`` (what the
    ``torchtrack`` command does at start); True where it took effect."""
    if os.environ.get("TORCHTRACK_KEEP_MEMORY", "1").strip() == "0":
        return False
    return keep_freed_memory(True)
