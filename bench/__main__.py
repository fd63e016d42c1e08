"""Run the benchmarks and print their figures: ``python -m bench [NAME …]``.

Each benchmark is a module of this package with a ``main() -> None`` that prints its
own table. With no NAME, all of them run, in the order below.
"""

from __future__ import annotations

import importlib
import sys

BENCHMARKS: dict[str, str] = {
    "welzl": "bench.welzl",
    "quality": "bench.quality",
    "strategies": "bench.strategies",
    "step": "bench.step_time",
    "intake": "bench.intake",
    "strangers": "bench.strangers",
    "localization": "bench.localization",
    "orbit": "bench.orbit",
    "zenoh": "bench.zenoh_bench",
    "mcap": "bench.mcap_bench",
    "sitl": "bench.sitl_bench",
    "live": "bench.live",
}


def main(argv: list[str]) -> int:
    names = argv or list(BENCHMARKS)
    unknown = [n for n in names if n not in BENCHMARKS]
    if unknown:
        print(f"unknown benchmark(s) {unknown}; known: {', '.join(BENCHMARKS)}", file=sys.stderr)
        return 2
    for name in names:
        print(f"\n== {name} ==", flush=True)
        module = importlib.import_module(BENCHMARKS[name])
        module.main()
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
