"""The drone process's heap: glibc's malloc set to give back what the drone frees.

The drone frees large blocks at a high rate (an estimate of 2 000 members encodes to
≈ 386 KB, ten times a mission second at time scale 10; the static fit's histories are
numpy arrays of megabytes) from several threads (Zenoh's runtime and the Python ones).
By default glibc raises its mmap threshold to the largest block freed (up to 32 MiB),
after which such blocks come from the heaps and stay resident, and it gives each thread
contending for a heap one of up to 8 × cores arenas. Under a stranger's flood
(``python -m bench strangers --tokens-only --phase-s 240``) the same settings given
through ``GLIBC_TUNABLES`` held the drone at a median of 271 MB (peak 343), against
305 MB (peak 381, over 150 s) without them.
"""

from __future__ import annotations

import ctypes

M_MMAP_THRESHOLD = -3
M_ARENA_MAX = -8
"""glibc's ``mallopt`` parameters (malloc.h)."""
MMAP_THRESHOLD_BYTES = 256 << 10
"""Blocks from this size up are mapped apart and unmapped when freed (the threshold is
fixed: glibc no longer raises it)."""
ARENA_MAX = 2
"""Arenas the threads share."""


def bound_heap() -> bool:
    """Fix the mmap threshold and the number of arenas; True where the C library has
    glibc's ``mallopt`` and took both, False elsewhere (nothing changed). Call it before
    the threads start (before the Zenoh session opens)."""
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    return bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)) & bool(
        mallopt(M_ARENA_MAX, ARENA_MAX)
    )
