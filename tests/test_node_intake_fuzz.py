"""The drone's intake (decode → checks → membership → seq) fed garbage: every payload
is accepted or dropped and counted, nothing raises out of a tick; a stranger never
joins and no table grows with made-up ids; sequence numbers are per session; and the
stale limit takes the horizontal part of a command away.

:class:`drone.intake.RssiIntake` is pure: most tests feed it raw samples directly, no
Zenoh session. The last tests build the node on a real (idle) session to check its
fold and its summary.
"""

from __future__ import annotations

import json
import logging
import random
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drone.intake import (
    FUTURE_LIMIT_NS,
    INTAKE_BUDGET_BYTES,
    MAX_PAYLOAD_BYTES,
    SESSIONS_PER_BEACON,
    Raw,
    RssiIntake,
)
from drone.node import DroneNode
from drone.vehicle import VehicleCommand
from shared import keys
from shared.clock import NS_PER_S, MissionClock
from shared.drops import DropLog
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
    node = DroneNode(session, scenario, MissionClock.starting_in(0.0, 1.0), autostart=True)
    for beacon in BEACONS:
        node.intake.admit(beacon)
    return node


def make_intake(max_beacons: int = 2000, members: tuple[str, ...] = BEACONS) -> RssiIntake:
    intake = RssiIntake(
        keys.rssi_key_reader(MISSION),
        DropLog(logging.getLogger("rangecover.test")),
        max_beacons=max_beacons,
        rate_hz=10.0,
        time_scale=1.0,
    )
    for beacon in members:
        assert intake.admit(beacon)
    return intake


def raw(key: str, payload: bytes, t_ns: int, source: str | None = "s1") -> Raw:
    return Raw(key, payload, t_ns, None, source)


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


def test_ten_thousand_garbage_samples_are_dropped_and_counted() -> None:
    intake = make_intake()
    rng = random.Random(11)
    pushed = 0
    for tick in range(1, 101):
        t_ns = tick * 100_000_000
        for _ in range(100):
            key, payload = garbage(rng, t_ns)
            intake.push(raw(key, payload, t_ns, rng.choice(["s1", "s2", None])))
            pushed += 1
        intake.take(t_ns, coalesce=tick % 7 == 0)
    assert pushed == 10_000
    folded = intake.stats.received
    # Every payload is accounted for: dropped with a reason, or accepted by seq.
    drops = sum(v for k, v in intake.dropped.items() if k not in UNCOUNTED)
    assert drops + folded == pushed
    assert intake.dropped["rssi/decode"] > 1000
    assert intake.dropped["rssi/mismatch"] > 0
    assert intake.dropped["rssi/key"] > 0
    assert not intake.held, "a sample stamped far ahead is dropped, not held for ever"


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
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
    samples: list[tuple[str, int, int, float]],
) -> None:
    intake = make_intake()
    t_ns = 2 * NS_PER_S
    for beacon, seq, stamp, rssi in samples:
        payload = encode(RssiSample(beacon=beacon, seq=seq, stamp_ns=stamp, rssi_dbm=rssi))
        intake.push(raw(keys.beacon_rssi(MISSION, beacon), payload, t_ns))
    intake.take(t_ns)
    drops = sum(v for k, v in intake.dropped.items() if k not in UNCOUNTED)
    assert drops + intake.stats.received == len(samples)
    assert all(s.stamp_ns <= t_ns + FUTURE_LIMIT_NS for _, s in intake.held)
    # Seq numbers accepted per beacon strictly increase (old/repeated ones were dropped).
    assert intake.dropped["rssi/repeated"] == len(samples) - intake.stats.received - sum(
        intake.dropped[k] for k in ("rssi/future", "rssi/seq_jump")
    )


def _push(
    target: DroneNode | RssiIntake, seq: int, stamp_ns: int, source: str = "s1", b: str = "b01"
) -> None:
    intake = target.intake if isinstance(target, DroneNode) else target
    sample = RssiSample(beacon=b, seq=seq, stamp_ns=stamp_ns, rssi_dbm=-50.0)
    intake.push(raw(keys.beacon_rssi(MISSION, b), encode(sample), stamp_ns, source))


def test_a_forged_huge_seq_does_not_mute_the_beacon() -> None:
    intake = make_intake()
    period_ns = NS_PER_S // 10  # the scenario's 10 Hz
    for seq in range(10):
        _push(intake, seq, (seq + 1) * period_ns)
    _push(intake, 2**62, 10 * period_ns)  # one forged sample, seq far ahead
    for seq in range(10, 20):
        _push(intake, seq, (seq + 1) * period_ns)
    intake.take(20 * period_ns)
    assert intake.stats.received == 20, dict(intake.dropped)
    assert intake.dropped["rssi/seq_jump"] == 1
    assert intake.dropped["rssi/repeated"] == 0


def test_a_forger_on_another_session_never_mutes_the_genuine_beacon() -> None:
    """Forged samples a little ahead of the genuine seq, every tick, from another session:
    the genuine session's seq numbers are its own, none of its samples is dropped."""
    intake = make_intake()
    period_ns = NS_PER_S // 10
    for tick in range(1, 101):
        _push(intake, tick, tick * period_ns, source="genuine")
        _push(intake, tick + 15, tick * period_ns, source="forger")
        intake.take(tick * period_ns)
    assert intake.stats.received == 200, dict(intake.dropped)
    assert intake.dropped["rssi/repeated"] == 0


def test_a_restarted_beacon_counts_from_0_again_and_is_heard() -> None:
    intake = make_intake()
    period_ns = NS_PER_S // 10
    for seq in range(50):
        _push(intake, seq, (seq + 1) * period_ns, source="first")
    intake.take(50 * period_ns)
    # A restart: the same token was not seen to drop (a quick restart), new session.
    assert intake.admit("b01")
    for seq in range(10):
        _push(intake, seq, (51 + seq) * period_ns, source="second")
    intake.take(60 * period_ns)
    assert intake.stats.received == 60, dict(intake.dropped)


def test_sessions_per_beacon_are_bounded() -> None:
    intake = make_intake()
    for n in range(100):
        _push(intake, 0, NS_PER_S, source=f"made-up-{n}")
    intake.take(NS_PER_S)
    assert len(intake.members["b01"]) == SESSIONS_PER_BEACON
    assert intake.dropped["rssi/session_evicted"] == 100 - SESSIONS_PER_BEACON


def test_a_stranger_without_a_token_never_joins_and_allocates_nothing() -> None:
    intake = make_intake()
    for n in range(10_000):
        _push(intake, 0, NS_PER_S, b=f"x{n:05d}")
    _push(intake, 0, NS_PER_S)
    due = intake.take(NS_PER_S)
    assert [b for b, _ in due] == ["b01"]
    assert set(intake.members) == set(BEACONS)
    assert intake.dropped["rssi/not_member"] == 10_000


def test_the_queue_between_two_ticks_is_bounded_in_bytes_and_its_refusals_counted() -> None:
    intake = make_intake()
    pushed = 0
    while intake.overflow < 1000:
        _push(intake, pushed // 3, NS_PER_S, b=BEACONS[pushed % 3])
        pushed += 1
        assert intake.queued_bytes <= INTAKE_BUDGET_BYTES
    kept = pushed - intake.overflow
    assert 20_000 < kept < 60_000  # ≈ 450 bytes a sample
    assert len(intake.take(NS_PER_S)) == kept
    assert intake.queued_bytes == 0
    assert intake.counts()["rssi/overflow"] == 1000
    last_seq, _ = intake.members["b01"]["s1"]
    _push(intake, last_seq + 1, NS_PER_S)  # room again once the tick took the queue
    assert [b for b, _ in intake.take(NS_PER_S)] == ["b01"]


def test_a_queue_half_full_sheds_strangers_and_keeps_room_for_the_members() -> None:
    intake = make_intake()
    strangers = 0
    while intake.queued_bytes * 2 <= INTAKE_BUDGET_BYTES:  # a flood of made-up ids
        _push(intake, 0, NS_PER_S, b=f"x{strangers % 10_000:05d}")
        strangers += 1
    for n in range(100_000):
        _push(intake, 0, NS_PER_S, b=f"x{n % 10_000:05d}")
        intake.push(raw(f"rangecover/{MISSION}/beacon/x/y/rssi", b"{}", NS_PER_S))
    for seq in range(100):
        _push(intake, seq, NS_PER_S)
    assert intake.overflow == 0
    assert intake.counts()["rssi/not_member"] == 100_000
    assert intake.counts()["rssi/key"] == 100_000
    assert len(intake.take(NS_PER_S)) == 100
    assert intake.counts()["rssi/not_member"] == 100_000 + strangers


def test_a_payload_too_long_is_refused_before_it_is_queued_and_counted() -> None:
    intake = make_intake()
    key = keys.beacon_rssi(MISSION, "b01")
    intake.push(raw(key, b" " * (MAX_PAYLOAD_BYTES + 1), NS_PER_S))
    assert not intake.fits(100 << 20)
    assert intake.queued_bytes == 0
    assert intake.counts()["rssi/oversize"] == 2
    _push(intake, 0, NS_PER_S)
    assert [b for b, _ in intake.take(NS_PER_S)] == ["b01"]


class _Sample:
    """What the intake thread reads of a Zenoh sample."""

    def __init__(self, key: str, payload: bytes) -> None:
        self.key_expr = key
        self.payload = zenoh.ZBytes(payload)
        self.timestamp = None


class _Channel:
    """A Zenoh FIFO channel's handler: ``recv`` blocks (here: gives the next burst's
    first sample), ``try_recv`` gives what else waits, then None; undeclared: ZError."""

    def __init__(self, bursts: list[list[_Sample]]) -> None:
        self.bursts = bursts
        self.waiting: list[_Sample] = []
        self.recvs = 0

    def recv(self) -> _Sample:
        if not self.bursts:
            raise zenoh.ZError("Undeclared subscriber")
        self.recvs += 1
        self.waiting = self.bursts.pop(0)
        return self.waiting.pop(0)

    def try_recv(self) -> _Sample | None:
        return self.waiting.pop(0) if self.waiting else None


def test_the_intake_thread_empties_the_channel_in_bursts(
    session: zenoh.Session, tmp_path: Path
) -> None:
    node = make_node(session, tmp_path)
    key = keys.beacon_rssi(MISSION, "b01")
    bursts = [
        [_Sample(key, encode(RssiSample(beacon="b01", seq=100 * b + i, stamp_ns=0,
                                         rssi_dbm=-50.0))) for i in range(100)]
        for b in range(3)
    ]  # fmt: skip
    bursts[1][5] = _Sample(key, b"[" * (MAX_PAYLOAD_BYTES + 1))
    channel = _Channel(bursts)
    node._take_rssi(channel)
    assert channel.recvs == 3  # one wait per burst, the rest taken without waiting
    assert node.intake.oversize == 1
    due = node.intake.take(NS_PER_S)
    assert len(due) == 299 and node.intake.counts()["rssi/oversize"] == 1


def test_max_beacons_is_enforced_on_tokens_and_a_gone_beacon_is_dropped() -> None:
    intake = make_intake(max_beacons=3)
    assert not intake.admit("b99")
    assert intake.refused == 1 and intake.dropped["beacon/refused"] == 1
    _push(intake, 0, NS_PER_S, b="b99")
    assert intake.leave("b02")
    _push(intake, 0, NS_PER_S, b="b02")
    assert intake.take(NS_PER_S) == []
    assert intake.dropped["rssi/not_member"] == 2
    assert intake.admit("b99")  # a place is free again


def test_a_gap_the_stamps_explain_is_lost_samples_not_a_jump() -> None:
    intake = make_intake()
    _push(intake, 0, NS_PER_S)
    _push(intake, 100, 11 * NS_PER_S)  # a 10 s outage at 10 Hz: 99 samples never arrived
    intake.take(11 * NS_PER_S)
    assert intake.stats.received == 2
    assert intake.dropped["rssi/lost"] == 99
    assert intake.dropped["rssi/seq_jump"] == 0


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
    node.intake.push(raw(keys.beacon_rssi(MISSION, "b01"), b"{", NS_PER_S))
    node.intake.overflow = 3  # as the intake thread counts a full queue
    node._fold_rssi(NS_PER_S)
    decision = node.core.step(1.0, node.vehicle.pose)
    state, _ = node._messages(NS_PER_S, node.vehicle.pose, decision.command, decision)
    summary = node.summary()["dropped"]
    assert state.dropped == summary
    assert summary["rssi/overflow"] == 3
    assert summary["rssi/repeated"] == 1 and summary["rssi/decode"] == 1
