"""A mission through faults (``python -m bench faults``; needs root and ``ip``).

Topology (c) in network namespaces (the multi-host harness of the tests): the drone's
relay (``python -m drone.relay``) and the drone in one namespace, the beacons in another
(``--per-process`` to a process), the recorder in a third, the ground station, a client of
the relay over the backhaul. On a schedule, in wall time after the mission's start:

- ``--cuts`` backhaul cuts of ``--cut-s`` each (the ground station's link down);
- the recorder SIGKILLed and started again on a new file (the old one recovered);
- one beacon process SIGSTOPped for 3 s then SIGCONTed, another stopped and restarted;
- a stranger in the beacons' namespace floods 3 s of garbage on every beacon's RSSI key.

Printed: the drone's resident memory (VmRSS) every 5 s; per stream, what the recording
(all its files) lacks of what was published: DroneStates and DroneEstimates by their
seq, RSSI per beacon by its seq within each of its runs (a restart starts a new run) and
the wall seconds its gaps fall in, beside the cuts' starts; the drone's drop counts; and
whether the goal was reached. The defaults finish in a few minutes on two cores; the
full size is ``--beacons 200 --cuts 20``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from collections.abc import Sequence
from pathlib import Path

from mcap.records import Channel, Message
from mcap.stream_reader import StreamReader

from shared import keys
from shared.clock import NS_PER_S, MissionClock
from shared.messages import DroneEstimate, DroneState, RssiSample, decode
from shared.scenario import load_scenario
from tests.netns_harness import CLIENT_RETRY, LOSSY_LINK, Netns, unavailable

MISSION = "faults"
PORT = 7447
DEVICES = ("gs", "drone", "bcn")
MEMORY_EVERY_S = 5.0
SCENARIO = """
[mission]
name = "{mission}"
duration_s = 100000.0
seed = 5
dt_s = 0.1

[drone]
start = [0.0, 0.0]

[radio]
rate_hz = 10.0

[targets]
count = {beacons}
area = [10.0, 10.0, 40.0, 40.0]
"""


def _args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="python -m bench faults")
    parser.add_argument("--beacons", type=int, default=20)
    parser.add_argument("--per-process", type=int, default=10, help="beacons per process")
    parser.add_argument("--cuts", type=int, default=3, help="backhaul cuts")
    parser.add_argument("--cut-s", type=float, default=5.0, help="length of each cut (wall)")
    parser.add_argument("--every-s", type=float, default=12.0, help="a cut every S (wall)")
    parser.add_argument("--time-scale", type=float, default=10.0)
    parser.add_argument(
        "--reopen-after", default="10", help="the recorder's --reopen-after (0: never)"
    )
    args = parser.parse_args(list(argv or []))
    if args.beacons < 2 or args.per_process < 1 or args.cuts < 0:
        parser.error("--beacons >= 2, --per-process >= 1, --cuts >= 0")
    if not 0 < args.cut_s < args.every_s:
        parser.error("0 < --cut-s < --every-s")
    return args


def _rss_mb(pid: int) -> float:
    with contextlib.suppress(OSError):
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def _read(path: Path) -> dict[str, list[bytes]]:
    """Every message of a recording by topic, also of one whose writer was killed (the
    complete chunks: StreamReader stops at the truncated end)."""
    topics: dict[str, list[bytes]] = {}
    channels: dict[int, str] = {}
    if not path.exists():  # a recorder that never opened its session writes no file
        return topics
    with path.open("rb") as f, contextlib.suppress(Exception):
        for record in StreamReader(f, skip_magic=False).records:
            if isinstance(record, Channel):
                channels[record.id] = record.topic
            elif isinstance(record, Message):
                topics.setdefault(channels[record.channel_id], []).append(record.data)
    return topics


def _missing(seqs: list[int]) -> int:
    unique = set(seqs)
    return max(unique) - min(unique) + 1 - len(unique) if unique else 0


def _rssi_missing(samples: list[RssiSample], gaps: Counter[int]) -> tuple[int, int]:
    """(missing seqs within the runs of one beacon, runs): a run restarts where the seq
    falls back (the beacon process restarted). Each gap's samples are added to ``gaps``
    under the mission second of the sample before it."""
    missing, runs, last_ns = 0, 0, 0
    run: list[int] = []
    for s in sorted(samples, key=lambda s: (s.stamp_ns, s.seq)):
        if run and s.seq < run[-1]:
            missing += _missing(run)
            runs += 1
            run = []
        elif run and s.seq > run[-1] + 1:
            gaps[int(last_ns // NS_PER_S)] += s.seq - run[-1] - 1
        run.append(s.seq)
        last_ns = s.stamp_ns
    if run:
        missing += _missing(run)
        runs += 1
    return missing, runs


def _when(gaps: Counter[int], time_scale: float) -> str:
    """The wall seconds after the start with the most missing samples."""
    top = sorted(gaps.items(), key=lambda kv: -kv[1])[:6]
    return ", ".join(f"{t / time_scale:.0f}s {n}" for t, n in sorted(top))


def _print_rssi(
    topics: dict[str, list[bytes]],
    ids: Sequence[str],
    events: list[tuple[float, str]],
    time_scale: float,
) -> None:
    """What the recording lacks of each beacon's RSSI, and when (beside the cuts)."""
    missing, runs, total, gaps = Counter[str](), 0, 0, Counter[int]()
    for b in ids:
        samples = [decode(RssiSample, d) for d in topics.get(keys.beacon_rssi(MISSION, b), [])]
        lost, r = _rssi_missing(samples, gaps)
        missing[b] = lost
        runs += r
        total += len(samples)
    worst = ", ".join(f"{b} {c}" for b, c in missing.most_common(3) if c)
    print(
        f"RSSI: {total} recorded in {runs} runs of {len(ids)} beacons,"
        f" {sum(missing.values())} missing within runs{f' (most: {worst})' if worst else ''}"
    )
    if gaps:
        cuts = [f"{t:.0f}" for t, what in events if what == "cut"]
        print(f"  missing RSSI by wall second: {_when(gaps, time_scale)}")
        print(f"  backhaul cuts began at (wall s): {', '.join(cuts)}")


def _flood(n: Netns, ids: Sequence[str], client: list[str], seconds: float) -> None:
    code = (
        "import sys, time, zenoh\n"
        "from shared.session import ZenohOptions, open_session\n"
        f"ids, keys = {list(ids)!r}, []\n"
        f"opts = ZenohOptions(mode='client', connect=({client[3]!r},))\n"
        "with open_session(opts) as s:\n"
        f"    end = time.monotonic() + {seconds}\n"
        "    i = 0\n"
        "    while time.monotonic() < end:\n"
        "        for b in ids:\n"
        f"            s.put(f'rangecover/{MISSION}/beacon/{{b}}/rssi', b'\\xff{{[' * (i % 50))\n"
        "        i += 1\n"
        "        time.sleep(0.01)\n"
    )
    argv = ["ip", "netns", "exec", n.names["bcn"], sys.executable, "-c", code]
    subprocess.run(argv, capture_output=True, check=False, timeout=seconds + 30)


def main(argv: list[str] | None = None) -> None:
    args = _args(argv)
    reason = unavailable()
    if reason is not None:
        print(f"bench faults: skipped ({reason})")
        return
    with tempfile.TemporaryDirectory(prefix="bench-faults-") as tmp:
        folder = Path(tmp)
        _run(args, folder)


def _run(args: argparse.Namespace, folder: Path) -> None:
    scenario = folder / "s.toml"
    scenario.write_text(SCENARIO.format(mission=MISSION, beacons=args.beacons), encoding="utf-8")
    ids = load_scenario(scenario).beacon_ids()
    n = Netns(folder, tag=f"bf{os.getpid() % 10000}", devices=DEVICES)
    n.open()
    try:
        mission = _Mission(args, n, folder, scenario, ids)
        memory: list[tuple[float, float]] = []
        done = threading.Event()
        watch = threading.Thread(
            target=_watch_memory, args=(mission.drone.pid, memory, done), daemon=True
        )
        watch.start()
        while mission.clock.now_ns() < 0:
            time.sleep(0.05)
        plan, end_s = _plan(args)
        events = _inflict(mission, plan, end_s)
        n.link("gs", up=True)
        done.set()
        mission.stop()
        _report(args, n, mission.files, ids, memory, events, mission.clock, end_s)
    finally:
        n.close()


class _Mission:
    """The mission's processes in their namespaces, started in turn: the relay, the
    recorder, the beacons (``per_process`` to a process), the drone; and the recording's
    files, one for each recorder started."""

    def __init__(
        self,
        args: argparse.Namespace,
        n: Netns,
        folder: Path,
        scenario: Path,
        ids: Sequence[str],
    ) -> None:
        self.args = args
        self.n = n
        self.folder = folder
        self.scenario = scenario
        self.ids = ids
        endpoint = f"tcp/{n.addresses['drone']}:{PORT}"
        self.relay = n.spawn(
            "drone", "drone.relay", ["--listen", endpoint, *LOSSY_LINK], name="relay"
        )
        deadline = time.monotonic() + 15
        while " up" not in n.log("relay") and time.monotonic() < deadline:
            time.sleep(0.05)
        if self.relay.poll() is not None:
            raise SystemExit(n.log("relay"))
        self.client = ["--mode", "client", "--connect", endpoint, *LOSSY_LINK, *CLIENT_RETRY]
        self.clock = MissionClock.starting_in(6.0, args.time_scale)
        self.files = [folder / "rec-0.mcap"]
        self.rec = self._recorder(self.files[0])
        self.common = ["--scenario", str(scenario), *self.clock.to_argv(), *self.client]
        per = args.per_process
        self.groups = [ids[i : i + per] for i in range(0, len(ids), per)]
        self.beacons = [
            n.spawn("bcn", "beacon", ["--ids", ",".join(g), *self.common], name=f"bcn{i}")
            for i, g in enumerate(self.groups)
        ]
        self.drone = n.spawn("drone", "drone", [*self.common, "--autostart"], name="drone")

    def _recorder(self, path: Path) -> subprocess.Popen[bytes]:
        return self.n.spawn(
            "gs",
            "groundstation",
            [
                "record",
                *("--mission", MISSION, "--out", str(path), "--scenario", str(self.scenario)),
                *self.client,
                *self.clock.to_argv(),
                *("--reopen-after", self.args.reopen_after),
            ],
            name=path.stem,
        )

    def inflict(self, what: str) -> None:
        """One fault of the schedule (``_plan``), or its end."""
        n, beacons = self.n, self.beacons
        if what == "cut":
            n.link("gs", up=False)
        elif what == "up":
            n.link("gs", up=True)
        elif what == "stop-beacons":
            beacons[0].send_signal(signal.SIGSTOP)
        elif what == "cont-beacons":
            beacons[0].send_signal(signal.SIGCONT)
        elif what == "kill-recorder":
            self.rec.send_signal(signal.SIGKILL)
            self.rec.wait()
            self.files.append(self.folder / f"rec-{len(self.files)}.mcap")
            self.rec = self._recorder(self.files[-1])
        elif what == "restart-beacons":
            last = len(beacons) - 1
            n.stop(beacons[last])
            beacons[last] = n.spawn(
                "bcn", "beacon", ["--ids", ",".join(self.groups[last]), *self.common], name="bcn-re"
            )
        elif what == "flood":
            flood = (n, self.ids, self.client, 3.0)
            threading.Thread(target=_flood, args=flood, daemon=True).start()

    def stop(self) -> None:
        """The drone first, the recorder a second later (it records the drone's last
        states), then the beacons and the relay."""
        n = self.n
        n.stop(self.drone)
        time.sleep(1.0)
        n.stop(self.rec)
        for p in self.beacons:
            n.stop(p)
        n.stop(self.relay)


def _watch_memory(pid: int, memory: list[tuple[float, float]], done: threading.Event) -> None:
    """The resident memory of process ``pid`` into ``memory`` now, then every
    ``MEMORY_EVERY_S`` until ``done``: (seconds since the first, MB)."""
    start = time.monotonic()
    while not done.wait(MEMORY_EVERY_S if memory else 0.0):
        memory.append((time.monotonic() - start, _rss_mb(pid)))


def _plan(args: argparse.Namespace) -> tuple[list[tuple[float, str]], float]:
    """The faults (wall seconds after the mission's start, what), and the end."""
    plan: list[tuple[float, str]] = []
    for k in range(args.cuts):
        plan += [(5.0 + k * args.every_s, "cut"), (5.0 + k * args.every_s + args.cut_s, "up")]
    end_s = 5.0 + max(args.cuts, 4) * args.every_s + 8.0
    plan += [
        (end_s * 0.2, "stop-beacons"),
        (end_s * 0.2 + 3.0, "cont-beacons"),
        (end_s * 0.45, "kill-recorder"),
        (end_s * 0.6, "restart-beacons"),
        (end_s * 0.75, "flood"),
    ]
    return plan, end_s


def _inflict(
    mission: _Mission, plan: list[tuple[float, str]], end_s: float
) -> list[tuple[float, str]]:
    """Each fault of ``plan`` at its time from now, then wait till ``end_s``; the faults
    as inflicted (wall seconds from now, what)."""
    t0 = time.monotonic()

    def at(s: float) -> None:
        time.sleep(max(0.0, t0 + s - time.monotonic()))

    events: list[tuple[float, str]] = []
    for when, what in sorted(plan):
        at(when)
        events.append((time.monotonic() - t0, what))
        mission.inflict(what)
    at(end_s)
    return events


def _report(
    args: argparse.Namespace,
    n: Netns,
    files: list[Path],
    ids: Sequence[str],
    memory: list[tuple[float, float]],
    events: list[tuple[float, str]],
    clock: MissionClock,
    end_s: float,
) -> None:
    topics: dict[str, list[bytes]] = {}
    for path in files:
        for topic, data in _read(path).items():
            topics.setdefault(topic, []).extend(data)
    states = [decode(DroneState, d) for d in topics.get(keys.drone_state(MISSION, "d1"), [])]
    estimates = [
        decode(DroneEstimate, d) for d in topics.get(keys.drone_estimate(MISSION, "d1"), [])
    ]
    print(
        f"{args.beacons} beacons ({args.per_process} a process), time scale"
        f" {args.time_scale:g}, {args.cuts} backhaul cuts of {args.cut_s:g} s, mission"
        f" {end_s:.0f} s wall; events: "
        + ", ".join(f"{what} {t:.0f}s" for t, what in events if what not in ("cut", "up"))
    )
    print("drone memory (VmRSS MB): " + "  ".join(f"{t:.0f}s {mb:.0f}" for t, mb in memory))
    seqs = [s.seq for s in states]
    print(
        f"DroneState: {len(set(seqs))} recorded, {_missing(seqs)} missing"
        f" (seq {min(seqs, default=0)}-{max(seqs, default=0)}),"
        f" {len(seqs) - len(set(seqs))} twice"
    )
    eseqs = [e.seq for e in estimates]
    print(f"DroneEstimate: {len(set(eseqs))} recorded, {_missing(eseqs)} missing")
    _print_rssi(topics, ids, events, clock.time_scale)
    for path in files:
        tail = n.log(path.stem).strip().splitlines()[-3:] or ["(no log)"]
        state = "" if path.exists() else " (no file)"
        print(f"{path.name}{state}: " + " | ".join(line[:300] for line in tail))
    drone_log = n.log("drone")
    if "drone: stats " in drone_log:
        stats = json.loads(drone_log.split("drone: stats ")[1].splitlines()[0])
        print(f"drone dropped: {stats['dropped']}")
    goal = next((s for s in states if s.goal_reached), None)
    print(
        "goal reached"
        + (f" at {goal.stamp_ns / NS_PER_S:.1f} s mission" if goal else ": NO")
        + f" ({clock.time_scale:g}x)"
    )
