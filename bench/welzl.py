"""Welzl's smallest enclosing circle: time per call at m = 60, 1 000 and 100 000 points.

``python -m bench welzl`` prints the median over repeats (points uniform in [0, 10]²,
a new shuffle seed each repeat) of the default path and of each of its two loops:
plain Python floats, and numpy-vectorised containment scans (the default switches at
``shared.geometry.NUMPY_THRESHOLD`` points).
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from shared import geometry

SIZES: tuple[tuple[int, int], ...] = ((60, 501), (1_000, 101), (100_000, 15))
"""(points, repeats)."""


def _median_ms(points: np.ndarray, repeats: int, threshold: int | None) -> float:
    saved = geometry.NUMPY_THRESHOLD
    if threshold is not None:
        geometry.NUMPY_THRESHOLD = threshold
    try:
        times: list[float] = []
        for seed in range(repeats):
            start = time.perf_counter()
            geometry.smallest_enclosing_circle(points, seed=seed)
            times.append(time.perf_counter() - start)
    finally:
        geometry.NUMPY_THRESHOLD = saved
    return statistics.median(times) * 1e3


def main() -> None:
    print("smallest enclosing circle (Welzl, iterative), median ms per call")
    print(f"{'m':>8} {'repeats':>8} {'default':>10} {'python':>10} {'numpy':>10}")
    for m, repeats in SIZES:
        points = np.random.default_rng(m).uniform(0.0, 10.0, (m, 2))
        default = _median_ms(points, repeats, None)
        python = _median_ms(points, repeats, 1 << 62)
        vectorised = _median_ms(points, repeats, 1)
        print(f"{m:>8} {repeats:>8} {default:>10.3f} {python:>10.3f} {vectorised:>10.3f}")
    print(f"(default: python below {geometry.NUMPY_THRESHOLD} points, numpy from there on)")


if __name__ == "__main__":
    main()
