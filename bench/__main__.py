"""Run the benchmarks and print their figures: ``python -m bench [NAME …]``.

Each benchmark is a module of this package with a ``main() -> None`` that prints its
own table. With no NAME, all of them run, in the order below, but those of
:data:`ON_REQUEST` (hours on two cores at their default size). Options after one NAME go
to that benchmark (``python -m bench channel --seeds 5``).
"""

from __future__ import annotations

import importlib
import inspect
import sys

BENCHMARKS: dict[str, str] = {
    "welzl": "bench.welzl",
    "quality": "bench.quality",
    "strategies": "bench.strategies",
    "channel": "bench.channel",
    "coverage_limit": "bench.coverage_limit",
    "stop_evidence": "bench.stop_evidence",
    "field_paths": "bench.field_paths",
    "strangers": "bench.strangers",
    "faults": "bench.faults",
    "localization": "bench.localization",
    "orbit": "bench.orbit",
    "zenoh": "bench.zenoh_bench",
    "mcap": "bench.mcap_bench",
    "sitl": "bench.sitl_bench",
    "live": "bench.live",
    # These two set the heap as the drone process does (drone.heap), for the rest of the
    # process: they run last.
    "step": "bench.step_time",
    "intake": "bench.intake",
}

ON_REQUEST = ("channel", "faults")
"""Run only when named: ``channel`` is 1 500 missions of 400 s at its default 50 seeds;
``faults`` needs root (network namespaces)."""


def main(argv: list[str]) -> int:
    split = next((i for i, a in enumerate(argv) if a.startswith("-")), len(argv))
    names = argv[:split] or [n for n in BENCHMARKS if n not in ON_REQUEST]
    options = argv[split:]
    if options and len(names) != 1:
        print(f"options {options} need exactly one benchmark named first", file=sys.stderr)
        return 2
    unknown = [n for n in names if n not in BENCHMARKS]
    if unknown:
        print(f"unknown benchmark(s) {unknown}; known: {', '.join(BENCHMARKS)}", file=sys.stderr)
        return 2
    for name in names:
        print(f"\n== {name} ==", flush=True)
        module = importlib.import_module(BENCHMARKS[name])
        # A benchmark with options parses its own list (never this program's argv).
        if inspect.signature(module.main).parameters:
            module.main(options)
        elif options:
            print(f"{name} takes no options (given {options})", file=sys.stderr)
            return 2
        else:
            module.main()
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
