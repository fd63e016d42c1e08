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

M_TRIM_THRESHOLD = -1
M_TOP_PAD = -2
M_MMAP_THRESHOLD = -3
M_ARENA_MAX = -8
"""glibc's ``mallopt`` parameters (malloc.h)."""
MMAP_THRESHOLD_BYTES = 256 << 10
"""Blocks from this size up are mapped apart and unmapped when freed (the threshold is
fixed: glibc no longer raises it)."""
ARENA_MAX = 2
"""Arenas the threads share."""
TOP_PAD_BYTES = 16 << 20
TRIM_THRESHOLD_BYTES = 32 << 20
"""A heap grows by 16 MiB at a time and gives memory back once 32 MiB at its top are
free. A fixed mmap threshold also fixes the trim threshold at glibc's 128 KiB, while a
fit of the core makes and frees megabytes of temporaries per pass: without these two
the heap is given back and grown again, its pages faulted in anew, at every pass.
``python -m bench step`` under the mmap threshold and arenas alone (as ``MALLOC_*_``
variables; 2 runs, a shared 2-core machine): m = 60 pursuit 6.5–8.1 ms a step,
m = 1 000 12.2–13.6 ms, a moving group of 60 9.9–10.9 ms; with these two as well
(4 runs) 2.5–3.0, 5.7–7.8 and 3.3–4.1 ms. The cost in memory
(``python -m bench strangers --tokens-only --phase-s 240``): a median of 217 MB, peak
221, against 199 and 207."""


def bound_heap() -> bool:
    """Fix the mmap threshold, the number of arenas, the top pad and the trim threshold;
    True where the C library has glibc's ``mallopt`` and took all four, False elsewhere
    (nothing changed). Call it before the threads start (before the Zenoh session
    opens)."""
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    settings = (
        (M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES),
        (M_ARENA_MAX, ARENA_MAX),
        (M_TOP_PAD, TOP_PAD_BYTES),
        (M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES),
    )
    return all([bool(mallopt(param, value)) for param, value in settings])  # each one tried
