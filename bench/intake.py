"""The drone node's work per control tick, transport aside (``python -m bench intake``).

One :class:`drone.node.DroneNode` on an idle Zenoh session (nothing published to it);
each tick, one encoded RSSI sample per beacon is queued on the node's intake (the seam
its intake thread writes to), and the tick's own work is timed as the control loop does
it: ``_fold_rssi`` (the intake's key, membership, decode and seq checks, ``observe``),
``DroneCore.step`` and building the DroneState/DroneEstimate messages. m beacons uniform
in a square that grows with m (as ``bench zenoh``'s groups), noise-free RSSI from the
drone's true pose, 10 Hz.
Reported: the median and the 99th percentile over the ticks after the first ``WARMUP``,
of the fold alone and of the whole tick, and the fold per sample. What ``bench zenoh``
adds to this is the transport and the other processes on the same cores.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from bench.groups import group_scenario
from drone.heap import bound_heap
from drone.intake import Raw
from drone.node import DroneNode
from shared import keys
from shared.clock import NS_PER_S, MissionClock
from shared.messages import RssiSample, encode
from shared.radio import RadioModel
from shared.scenario import load_scenario
from shared.session import ZenohOptions, open_session
from shared.stats import percentile

SIZES = (60, 1000)
TICKS = 150
WARMUP = 20
PERIOD_NS = NS_PER_S // 10


def run(m: int, folder: Path) -> tuple[list[float], list[float]]:
    """(fold, whole tick) wall seconds per tick after the warm-up."""
    scenario = load_scenario(
        group_scenario(folder / f"intake{m}.toml", f"intake{m}", m, 600.0, 10.0)
    )
    model = RadioModel.from_config(scenario.radio)
    mission = scenario.mission.name
    beacons = [(b.id, b.position, keys.beacon_rssi(mission, b.id)) for b in scenario.beacons]
    folds: list[float] = []
    ticks: list[float] = []
    with open_session(ZenohOptions()) as session:
        node = DroneNode(session, scenario, MissionClock.starting_in(0.0, 1.0), autostart=True)
        for ident, _, _ in beacons:
            node.intake.admit(ident)  # as their liveliness tokens do
        for tick in range(1, TICKS + 1):
            t_ns = tick * PERIOD_NS
            pose = node.vehicle.pose_at(t_ns)
            for ident, (bx, by), key in beacons:
                d = max(0.1, ((pose.x - bx) ** 2 + (pose.y - by) ** 2 + pose.z**2) ** 0.5)
                sample = RssiSample(
                    beacon=ident, seq=tick, stamp_ns=t_ns, rssi_dbm=model.rssi_dbm(d)
                )
                node.intake.push(Raw(key, encode(sample), t_ns, None, None))
            start = time.perf_counter()
            node._fold_rssi(t_ns)
            folded = time.perf_counter()
            decision = node.core.step(t_ns / NS_PER_S, pose)
            node._messages(t_ns, pose, decision.command, decision)
            done = time.perf_counter()
            node.vehicle.fly(t_ns, decision.command, decision.mode)
            if tick > WARMUP:
                folds.append(folded - start)
                ticks.append(done - start)
    return folds, ticks


def main() -> None:
    bound_heap()  # the drone process's heap (drone.heap)
    head = f"{'beacons':>7} {'fold p50 ms':>11} {'p99':>6} {'µs/sample':>9}"
    print(f"{head} {'tick p50 ms':>11} {'p99':>6}")
    with tempfile.TemporaryDirectory(prefix="bench-intake-") as tmp:
        for m in SIZES:
            folds, ticks = run(m, Path(tmp))
            fold, fold99 = percentile(folds, 50), percentile(folds, 99)
            tick, tick99 = percentile(ticks, 50), percentile(ticks, 99)
            print(
                f"{m:>7} {fold * 1e3:>11.2f} {fold99 * 1e3:>6.2f} {fold / m * 1e6:>9.1f}"
                f" {tick * 1e3:>11.2f} {tick99 * 1e3:>6.2f}"
            )
    print(f"(control period {PERIOD_NS / 1e6:.0f} ms; one sample per beacon per tick)")


if __name__ == "__main__":
    main()
