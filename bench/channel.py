"""Every figure of the field-radio target table in one run (``python -m bench channel``).

The runs of ``python -m groundstation experiment channel`` (the same tasks, seeds and
numbers): both strategies over m ∈ {10, 30, 60} × ``--seeds`` (default 50), Table 3's
setup, 400 s missions, on the paper's channel (σ = 0, 2, 4 dB), the field preset and
``hard``; plus the compute per control step (observe + step) at m = 60 and m = 1000 on
one core, measured as ``python -m bench step`` does (bench.step_time, fastest of its
repeats). The Cramér–Rao bound (groundstation.experiments.crb) is that of (sₓ, s_y,
p_t offset, ε offset) per target for the readings its path collected, under the channel's
correlation, with the readings binned per 0.25 m of path.

``--seeds N`` runs a smaller sweep, ``--channels NAME,…`` some of the channels (their names
as in :data:`~groundstation.experiments.channel_runs.CHANNELS`, e.g. ``"paper σ 2 dB,paper σ 4
dB"``: the target rows of the others are left out), ``--workers W`` / ``--scheduler ADDRESS`` as
for the experiments.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

from bench.strategies import step_means
from groundstation.experiments import channel
from groundstation.experiments.channel_runs import CHANNELS
from groundstation.experiments.common import Settings, num, pct
from groundstation.experiments.executor import Runner
from groundstation.experiments.runs import STRATEGIES
from groundstation.experiments.targets import key_text


def _count(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value}: must be >= 1")
    return value


def _channels(text: str) -> tuple[str, ...]:
    names = tuple(n.strip() for n in text.split(","))
    unknown = [n for n in names if n not in CHANNELS]
    if unknown:
        known = ", ".join(repr(n) for n in CHANNELS)
        raise argparse.ArgumentTypeError(f"{', '.join(map(repr, unknown))}: not one of {known}")
    return names


def _args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="python -m bench channel")
    parser.add_argument("--seeds", type=_count, default=None, metavar="N", help="default 50")
    parser.add_argument("--channels", type=_channels, default=None, metavar="NAME,…")
    parser.add_argument("--workers", type=_count, default=None, metavar="W")
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS")
    return parser.parse_args(argv)


def _lines(data: channel.ChannelData) -> list[str]:
    out = []
    for c in data.plan.channels:
        for s in data.plan.strategies:
            sm = data.summary(s, c)
            bound = "" if sm.bound_median_m is None else f", CRB median {sm.bound_median_m:.2f} m"
            out.append(
                f"  {c:<13} {s:<8} in view {pct(sm.in_view_share):>5}, footprint ratio"
                f" {num(sm.footprint_ratio_median, 3)} / {num(sm.footprint_ratio_p95, 3)},"
                f" ratio {num(sm.ratio_median, 4)}, error median {num(sm.error_median_m, 2)} m"
                + bound
            )
    return out


def main(argv: list[str] | None = None) -> None:
    args = _args(argv)
    start = time.perf_counter()
    settings = Settings(seeds=args.seeds)
    plan = channel.plan(settings)
    if args.channels is not None:
        plan = replace(plan, channels=args.channels)
    with Runner(args.workers, scheduler=args.scheduler) as runner:
        data = channel.compute(plan, runner)
        workers, runs = runner.workers, runner.runs
    simulated = time.perf_counter() - start
    steps = {s: step_means(s) for s in STRATEGIES}
    wall = time.perf_counter() - start
    print(
        "the field-radio targets (python -m bench channel): targets uniform in [0, 10]², start"
        f" (0, 0) heading 3π/2, Table 2 parameters, 10 Hz RSSI, {plan.duration_s:.0f} s,"
        f" m = {', '.join(map(str, plan.sizes))} × {plan.seeds} seeds"
    )
    print(key_text(channel.key_figures(data, steps), STRATEGIES, channel.REFERENCE))
    print(
        "CRB: of (sₓ, s_y, p_t offset, ε offset) per target for the readings its path"
        " collected, correlated shadowing C = σ² exp(−|xᵢ − xⱼ| / L) plus Rician-fading and"
        " quantisation variance per reading, uniform priors on the offsets; readings binned"
        " per 0.25 m of path"
    )
    print("\n".join(_lines(data)))
    print(
        f"wall time {wall:.0f} s: {runs} simulations in {simulated:.0f} s on {workers}"
        f" worker(s), step timing {wall - simulated:.0f} s on one core"
    )
