"""Both strategies against the strategy targets, in one run (``python -m bench strategies``).

Every figure of the strategy targets (README), for ``paper`` and ``pursuit``, measured by the
experiments' own runners (the same runs as ``python -m groundstation experiment``):

- static noise-free groups, m = 10…60 × 50 seeds (``table3``): share converged, ratio
  median / p95 / max, time to converge / lower bound (median);
- shadowing σ = 2 and 4 dB, m ∈ {10, 30, 60} × 50 seeds (``noise``): ratio median / p95;
- the Fig. 7 moving group (``fig7``): mean gap 60–120 s noise-free and at 2 dB (mean
  over 20 noise draws);
- compute per control step at m = 60 and m = 1000, one core: ``bench.step_time``'s
  measurement (observe of the step's samples + step, mean over the flight, fastest of
  its repeats).

Runs on 2 worker processes with a progress bar; prints one table, the target beside
each figure, and the wall time.
"""

from __future__ import annotations

import time

from bench.step_time import CASES, best
from groundstation.experiments import fig7, noise, table3
from groundstation.experiments.common import Settings
from groundstation.experiments.executor import Runner
from groundstation.experiments.runs import STRATEGIES
from groundstation.experiments.targets import key_figures, key_text


def step_means(strategy: str) -> tuple[float, float]:
    """Mean seconds of a control step's work (its ``observe`` calls + ``step``) at m = 60
    and m = 1000, as ``python -m bench step`` measures it (fastest of its repeats)."""
    (m1, n1), (m2, n2) = CASES
    return (best(m1, n1, strategy).mean_ms() / 1e3, best(m2, n2, strategy).mean_ms() / 1e3)


def main() -> None:
    start = time.perf_counter()
    settings = Settings()
    with Runner() as runner:
        t3 = table3.compute(table3.plan(settings), runner)
        nz = noise.compute(noise.plan(settings), runner)
        f7 = fig7.compute(fig7.plan(settings), runner)
        workers = runner.workers
        runs = runner.runs
    simulated = time.perf_counter() - start
    steps = {s: step_means(s) for s in STRATEGIES}
    wall = time.perf_counter() - start
    print(
        "paper vs pursuit against the strategy targets (python -m bench strategies): targets"
        " uniform in [0, 10]², start (0, 0) heading 3π/2, Table 2 parameters, 10 Hz RSSI;"
        f" static runs {t3.plan.duration_s:.0f} s noise-free, {nz.plan.duration_s:.0f} s noisy"
    )
    print(key_text(key_figures(t3, nz, f7, steps), STRATEGIES))
    print(
        f"wall time {wall:.0f} s: {runs} simulations in {simulated:.0f} s on {workers}"
        f" worker(s), step timing {wall - simulated:.0f} s on one core"
    )
