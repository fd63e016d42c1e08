"""How soon the readings can tell that a walking group stopped: ``python -m bench
stop_evidence [--seeds N]``.

``scenarios/stop_and_go.toml`` at σ = 2 dB (the Fig. 7 group walks 40 s, stops 40 s,
walks on), noise seeds 1…N. The motion detector (drone.motion_state) calls the group
standing once rest beats the walk it held by ``stop_nats`` (8 nats), no one target
counting for more than ``beacon_nats_max`` where two or more walk. The most evidence the
readings can give it: the walk held exactly as each target walked before the stop, each
target's position and p_t offset free (profiled), readings at 10 Hz from a drone that
hovers where it was when the group stopped. Per target, T seconds after the stop,

    LLR(T) = |(I − P_N) d|² / (2 σ²),   dᵢ = gᵢ · v (tᵢ − t_stop),   N = [gᵢ, 1]

(gᵢ the RSSI gradient with respect to the target's position at reading i; the same at
every reading from a hovering drone, so (I − P_N) d is the ramp less its mean). ``T8`` is the
least T at which the capped sum over the group reaches 8 nats: on expectation, no test of
rest over the walk at that threshold finds the stop sooner from there. Printed per seed
from the drone's pose at the stop in that run (the altitude it followed at), from a drone
at 2 m over the group's centre, and the stop the detector found in the run.
"""

from __future__ import annotations

import argparse
import math
import statistics

import numpy as np

from drone.motion_state import MotionStateConfig
from groundstation.experiments.runs import CaseTask, case_scenario
from groundstation.simulate import simulate

SIGMA_DB = 2.0
STOP_S = 40.0
RATE_HZ = 10.0
TIMES_S = np.arange(1.0, 40.5, 0.5)


def evidence(drone: np.ndarray, targets: np.ndarray, walk: np.ndarray, eps: float) -> np.ndarray:
    """(len(TIMES_S),) the capped best-case log likelihood ratio of rest over the walk
    ``walk`` (m, 2) for targets standing at ``targets`` (m, 2), read from ``drone``
    (x, y, z), at each of :data:`TIMES_S` after the stop. From a hovering drone each
    target's gradient g is the same at every reading, so its position and offset absorb
    only a constant: the residual of d = (g · v) τ is the ramp less its mean."""
    cfg = MotionStateConfig()
    gain = -10.0 * eps / math.log(10.0)
    ground = targets - drone[None, 0:2]
    g = gain * ground / ((ground**2).sum(axis=1) + drone[2] ** 2)[:, None]
    rate = (g * walk).sum(axis=1)  # dB per second of walk, per target
    walkers = int((np.hypot(walk[:, 0], walk[:, 1]) >= cfg.min_speed_mps).sum())
    cap = cfg.beacon_nats_max if walkers > 1 else math.inf
    out = []
    for horizon in TIMES_S:
        tau = np.arange(0.0, horizon, 1.0 / RATE_HZ)
        spread = float(((tau - tau.mean()) ** 2).sum())
        total = rate**2 * spread / (2.0 * SIGMA_DB**2)
        out.append(float(np.minimum(total, cap).sum()))
    return np.array(out)


def first_time(values: np.ndarray, level: float) -> float:
    above = np.nonzero(values >= level)[0]
    return float(TIMES_S[above[0]]) if len(above) else math.inf


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m bench stop_evidence")
    parser.add_argument("--seeds", type=int, default=10, help="noise seeds (default 10)")
    args = parser.parse_args(argv)
    if args.seeds < 1:
        parser.error("--seeds must be at least 1")
    nats = MotionStateConfig().stop_nats
    print(f"How soon the readings can tell a stop (stop_and_go, σ = {SIGMA_DB:g} dB, 10 Hz)")
    print(f"T8: seconds after the stop until the best-case evidence reaches {nats:g} nats")
    print(f"{'seed':>4} {'z m':>5} {'T8 s':>6} {'T8 at 2 m':>10} {'found s':>8}")
    rows = []
    for seed in range(1, args.seeds + 1):
        scenario = case_scenario(CaseTask("stop_and_go.toml", "pursuit", SIGMA_DB, seed))
        run = simulate(scenario)
        eps = scenario.radio.path_loss_exponent
        i = int(np.searchsorted(run.times, STOP_S))
        targets, before = run.targets[i], run.targets[i - 10]
        walk = (run.targets[i - 1] - before) / (run.times[i - 1] - run.times[i - 10])
        here = run.poses[i, :3]
        low = np.array([*targets.mean(axis=0), 2.0])
        t8 = first_time(evidence(here, targets, walk, eps), nats)
        t8_low = first_time(evidence(low, targets, walk, eps), nats)
        standing = [
            t for t, m in zip(run.times, run.modes, strict=True) if t > STOP_S and m != "FOLLOWING"
        ]
        found = standing[0] - STOP_S if standing and standing[0] < 2 * STOP_S else math.inf
        rows.append((t8, t8_low, found))
        print(f"{seed:>4} {here[2]:>5.1f} {t8:>6.1f} {t8_low:>10.1f} {found:>8.1f}")
    for name, k in (("T8", 0), ("T8 at 2 m", 1), ("found", 2)):
        values = [r[k] for r in rows]
        print(f"median {name}: {statistics.median(values):.1f} s")
