"""The drone node's intake (decode → checks → fold) fed garbage in-process: every
payload is folded or dropped and counted, nothing raises out of the tick, and the stale
limit takes the horizontal part of a command away.

The node is built on a real (idle) Zenoh session; its intake queue is the seam the
intake thread writes to, so the tests push raw (key, payload) pairs there and run the
tick's fold, as the control loop does.
"""

from __future__ import annotations

import json
import random
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drone.node import FUTURE_LIMIT_NS, DroneNode
from drone.vehicle import VehicleCommand
from shared import keys
from shared.clock import NS_PER_S, MissionClock
from shared.messages import RssiSample, encode
from shared.scenario import load_scenario
from shared.session import ZenohOptions, open_session
from tests.mission_harness import write_scenario

MISSION = "fuzz"
BEACONS = ("b01", "b02", "b03")
UNCOUNTED = {"rssi/lost", "rssi/superseded", "tick/stale"}
"""Counters that are not one per dropped payload."""


@pytest.fixture(scope="module")
def session() -> Iterator[zenoh.Session]:
    with open_session(ZenohOptions()) as s:
        yield s


def make_node(session: zenoh.Session, tmp: Path) -> DroneNode:
    scenario = load_scenario(write_scenario(tmp / "s.toml", name=MISSION, count=3))
    return DroneNode(session, scenario, MissionClock.starting_in(0.0, 1.0), autostart=True)


def garbage(rng: random.Random, t_ns: int) -> tuple[str, bytes]:
    beacon = rng.choice([*BEACONS, "zz", "b/1"])
    key = (
        keys.beacon_rssi(MISSION, rng.choice(BEACONS))
        if rng.random() < 0.9
        else f"rangecover/{MISSION}/beacon/x/y/rssi"
    )
    kind = rng.randrange(6)
    fields: dict[str, object] = {
        "beacon": beacon,
        "seq": rng.choice([0, 1, 5, 2**63 - 1, -1, 10**30]),
        "stamp_ns": rng.choice([0, t_ns, t_ns + 2**62, -5, t_ns - 10**12]),
        "rssi_dbm": rng.choice([-50.0, float("nan"), float("inf"), 1e308, "x", None, -300]),
    }
    if kind == 0:
        return key, rng.randbytes(rng.randrange(0, 60))
    if kind == 1:
        return key, json.dumps(rng.choice([[], {}, None, 1, "s", [fields]])).encode()
    return key, json.dumps(fields, allow_nan=True).encode()


def test_ten_thousand_garbage_samples_are_dropped_and_counted(
    session: zenoh.Session, tmp_path: Path
) -> None:
    node = make_node(session, tmp_path)
    rng = random.Random(11)
    pushed = 0
    for tick in range(1, 101):
        t_ns = tick * 100_000_000
        for _ in range(100):
            key, payload = garbage(rng, t_ns)
            node._intake.append((key, payload, t_ns, None))
            pushed += 1
        node._fold_rssi(t_ns, coalesce=tick % 7 == 0)
        node.core.step(t_ns / NS_PER_S, node.vehicle.pose)
    assert pushed == 10_000
    folded = node.stats.received
    # Every payload is accounted for: dropped with a reason, or accepted by seq.
    node_drops = sum(v for k, v in node.dropped.items() if k not in UNCOUNTED)
    assert node_drops + folded == pushed
    assert node.dropped["rssi/decode"] > 1000
    assert node.dropped["rssi/mismatch"] > 0
    assert node.dropped["rssi/key"] > 0
    assert not node._held, "a sample stamped far ahead is dropped, not held for ever"


@settings(
    max_examples=300,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(
    st.lists(
        st.tuples(
            st.sampled_from(BEACONS),
            st.integers(0, 2**63 - 1) | st.integers(0, 20),
            st.integers(0, 2**63 - 1) | st.integers(0, 5 * NS_PER_S),
            st.floats(-200.0, 50.0),
        ),
        max_size=40,
    )
)
def test_valid_looking_samples_with_any_seq_and_stamp(
    session: zenoh.Session,
    tmp_path: Path,
    samples: list[tuple[str, int, int, float]],
) -> None:
    node = make_node(session, tmp_path)
    t_ns = 2 * NS_PER_S
    for beacon, seq, stamp, rssi in samples:
        payload = encode(RssiSample(beacon=beacon, seq=seq, stamp_ns=stamp, rssi_dbm=rssi))
        node._intake.append((keys.beacon_rssi(MISSION, beacon), payload, t_ns, None))
    node._fold_rssi(t_ns)
    node.core.step(t_ns / NS_PER_S, node.vehicle.pose)
    node_drops = sum(v for k, v in node.dropped.items() if k not in UNCOUNTED)
    assert node_drops + node.stats.received == len(samples)
    assert all(s.stamp_ns <= t_ns + FUTURE_LIMIT_NS for _, s in node._held)
    # Seq numbers accepted per beacon strictly increase (old/repeated ones were dropped).
    assert node.dropped["rssi/repeated"] == len(samples) - node.stats.received - sum(
        node.dropped[k] for k in ("rssi/future", "rssi/seq_jump")
    )


def _push(node: DroneNode, seq: int, stamp_ns: int) -> None:
    sample = RssiSample(beacon="b01", seq=seq, stamp_ns=stamp_ns, rssi_dbm=-50.0)
    node._intake.append((keys.beacon_rssi(MISSION, "b01"), encode(sample), stamp_ns, None))


def test_a_forged_huge_seq_does_not_mute_the_beacon(session: zenoh.Session, tmp_path: Path) -> None:
    node = make_node(session, tmp_path)
    period_ns = NS_PER_S // 10  # the scenario's 10 Hz
    for seq in range(10):
        _push(node, seq, (seq + 1) * period_ns)
    _push(node, 2**62, 10 * period_ns)  # one forged sample, seq far ahead
    for seq in range(10, 20):
        _push(node, seq, (seq + 1) * period_ns)
    node._fold_rssi(20 * period_ns)
    assert node.stats.received == 20, dict(node.dropped)
    assert node.dropped["rssi/seq_jump"] == 1
    assert node.dropped["rssi/repeated"] == 0


def test_a_gap_the_stamps_explain_is_lost_samples_not_a_jump(
    session: zenoh.Session, tmp_path: Path
) -> None:
    node = make_node(session, tmp_path)
    _push(node, 0, NS_PER_S)
    _push(node, 100, 11 * NS_PER_S)  # a 10 s outage at 10 Hz: 99 samples never arrived
    node._fold_rssi(11 * NS_PER_S)
    assert node.stats.received == 2
    assert node.dropped["rssi/lost"] == 99
    assert node.dropped["rssi/seq_jump"] == 0


def test_stale_rssi_stops_horizontal_motion_only(session: zenoh.Session, tmp_path: Path) -> None:
    node = make_node(session, tmp_path)
    go = VehicleCommand(0.3, 1.0, 0.0)
    climb = VehicleCommand(0.0, 0.0, 0.5)
    assert node._unless_stale(0, go) == VehicleCommand(0.0, 0.0, 0.0)  # no RSSI yet
    _push(node, 0, NS_PER_S)
    node._fold_rssi(NS_PER_S)
    assert node.newest_rssi_ns == NS_PER_S
    assert node._unless_stale(NS_PER_S + node.stale_limit_ns, go) == go
    assert node._unless_stale(NS_PER_S + node.stale_limit_ns + 1, go) == VehicleCommand(
        0.0, 0.0, 0.0
    )
    assert node._unless_stale(10 * NS_PER_S, climb) == climb
    assert node.dropped["tick/stale"] == 2


def test_the_summary_counts_every_drop_the_states_count(
    session: zenoh.Session, tmp_path: Path
) -> None:
    node = make_node(session, tmp_path)
    _push(node, 0, NS_PER_S)
    _push(node, 0, NS_PER_S)  # repeated
    node._intake.append((keys.beacon_rssi(MISSION, "b01"), b"{", NS_PER_S, None))
    node._overflow = 3  # as the intake thread counts a full queue
    node._fold_rssi(NS_PER_S)
    decision = node.core.step(1.0, node.vehicle.pose)
    state, _ = node._messages(NS_PER_S, node.vehicle.pose, decision.command, decision)
    summary = node.summary()["dropped"]
    assert state.dropped == summary
    assert summary["rssi/overflow"] == 3
    assert summary["rssi/repeated"] == 1 and summary["rssi/decode"] == 1
