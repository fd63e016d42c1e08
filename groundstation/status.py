"""``python -m groundstation status``: a live view of a mission from the ground station.

It listens on the mission's key space (no query, no command) and shows, refreshed
``--rate`` times a second (4 by default): the drone's mode, pose and goal, its estimate
of the smallest circle and the ratio of its largest distance to an estimated target to
that circle's radius (1 is the estimated optimum), its drop counts, and for every
beacon whether its liveliness token is up, the age of its last RSSI sample as heard
here and its last reading. ``--once`` prints one snapshot when the drone's first state
is in (``--json``: one JSON object, for scripts) and exits: 0, or 1 if no state came
within ``--timeout``.

:class:`StatusBoard` is the pure part: messages and receive times in, a snapshot out.
"""

from __future__ import annotations

import json
import math
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import zenoh

from groundstation.command import Target
from shared.errors import MessageError
from shared.exits import EXIT_GOAL_FAILED, EXIT_OK
from shared.geometry import smallest_enclosing_circle
from shared.keys import (
    alive_of_key,
    all_alive,
    all_beacon_rssi,
    drone_estimate,
    drone_state,
    rssi_key_reader,
)
from shared.lifecycle import stop_on_signals
from shared.messages import DroneEstimate, DroneState, M, RssiSample, decode
from shared.session import ZenohOptions, open_session

SETTLE_S = 0.5
"""``--once`` waits this long after the first state, so RSSI ages and tokens are in."""


@dataclass
class BeaconView:
    alive: bool = False
    last_rssi_s: float | None = None
    """Receive time (monotonic, s) of the newest RSSI sample."""
    rssi_dbm: float | None = None
    samples: int = 0


@dataclass
class StatusBoard:
    """What the view shows, folded from the messages as they arrive (times: monotonic s)."""

    mission: str
    drone: str
    state: DroneState | None = None
    state_at: float | None = None
    estimate: DroneEstimate | None = None
    beacons: dict[str, BeaconView] = field(default_factory=dict)
    bad: int = 0
    """Payloads on the watched keys that did not decode."""

    def beacon(self, ident: str) -> BeaconView:
        return self.beacons.setdefault(ident, BeaconView())

    def _decoded(self, kind: type[M], payload: bytes) -> M | None:
        try:
            return decode(kind, payload)
        except MessageError:
            self.bad += 1
            return None

    def on_state(self, payload: bytes, now: float) -> None:
        if (state := self._decoded(DroneState, payload)) is not None:
            self.state, self.state_at = state, now

    def on_estimate(self, payload: bytes, now: float) -> None:
        if (estimate := self._decoded(DroneEstimate, payload)) is not None:
            self.estimate = estimate

    def on_rssi(self, ident: str, payload: bytes, now: float) -> None:
        if (sample := self._decoded(RssiSample, payload)) is None:
            return
        view = self.beacon(ident)
        view.last_rssi_s, view.rssi_dbm = now, sample.rssi_dbm
        view.samples += 1

    def on_alive(self, role: str, ident: str, up: bool) -> None:
        if role == "beacon":
            self.beacon(ident).alive = up

    def estimated_ratio(self) -> tuple[float | None, tuple[float, float, float] | None]:
        """(largest distance from the drone to an estimated target / radius of the
        estimates' smallest circle, that circle) from the newest state and estimate."""
        if self.state is None or self.estimate is None:
            return None, None
        points = [b.position for b in self.estimate.beacons if b.position is not None]
        if not points:
            return None, None
        circle = smallest_enclosing_circle(points)
        x, y = self.state.position[0], self.state.position[1]
        far = max(math.hypot(px - x, py - y) for px, py in points)
        ratio = far / circle.r if circle.r > 0 else None
        return ratio, (circle.x, circle.y, circle.r)

    def snapshot(self, now: float) -> dict[str, Any]:
        """Everything shown, as plain JSON values."""
        s = self.state
        ratio, circle = self.estimated_ratio()
        return {
            "mission": self.mission,
            "drone": self.drone,
            "heard": s is not None,
            "state_age_s": None if self.state_at is None else now - self.state_at,
            "time_s": None if s is None else s.stamp_ns / 1e9,
            "mode": None if s is None else s.mode,
            "position": None if s is None else list(s.position),
            "heading_rad": None if s is None else s.heading_rad,
            "goal_reached": None if s is None else s.goal_reached,
            "farthest": None if s is None else s.farthest,
            "max_range_m": None if s is None else s.max_range_m,
            "estimate": None
            if circle is None
            else {"center": [circle[0], circle[1]], "radius_m": circle[2]},
            "ratio": ratio,
            "dropped": {} if s is None else dict(s.dropped),
            "bad_payloads": self.bad,
            "beacons": {
                ident: {
                    "alive": v.alive,
                    "rssi_age_s": None if v.last_rssi_s is None else now - v.last_rssi_s,
                    "rssi_dbm": v.rssi_dbm,
                    "samples": v.samples,
                }
                for ident, v in sorted(self.beacons.items())
            },
        }


def render(snap: dict[str, Any]) -> Any:
    """The snapshot as a rich renderable (a header and the beacon table)."""
    from rich.console import Group
    from rich.table import Table
    from rich.text import Text

    head = Text()
    head.append(f"mission {snap['mission']}  drone {snap['drone']}  ", style="bold")
    if not snap["heard"]:
        head.append("waiting for the drone's state …", style="yellow")
        return Group(head)
    x, y, z = snap["position"]
    head.append(f"t {snap['time_s']:.1f} s  ")
    head.append(f"{snap['mode']}", style="bold cyan")
    head.append(f"  pose ({x:.2f}, {y:.2f}, {z:.2f}) m  heading {snap['heading_rad']:.2f} rad")
    if snap["goal_reached"]:
        head.append("  goal reached", style="green")
    est = snap["estimate"]
    line2 = Text("estimate: ")
    if est is None:
        line2.append("none yet")
    else:
        cx, cy = est["center"]
        line2.append(f"circle ({cx:.2f}, {cy:.2f}) r {est['radius_m']:.2f} m")
    if snap["ratio"] is not None:
        line2.append(f"  ratio {snap['ratio']:.3f}")
    dropped = snap["dropped"]
    line3 = Text("dropped: " + (", ".join(f"{k} {v}" for k, v in dropped.items()) or "none"))
    table = Table("beacon", "alive", "last RSSI", "age", "samples", box=None)
    for ident, b in snap["beacons"].items():
        age = "-" if b["rssi_age_s"] is None else f"{b['rssi_age_s']:.2f} s"
        dbm = "-" if b["rssi_dbm"] is None else f"{b['rssi_dbm']:.1f} dBm"
        alive = Text("up", style="green") if b["alive"] else Text("down", style="red")
        table.add_row(ident, alive, dbm, age, str(b["samples"]))
    return Group(head, line2, line3, table)


class _Feed:
    """The Zenoh side: subscribers whose samples are folded into a board by ``pump``."""

    def __init__(self, session: zenoh.Session, board: StatusBoard) -> None:
        mission, drone = board.mission, board.drone
        self.board = board
        self.beacon_of = rssi_key_reader(mission)
        self.state = session.declare_subscriber(
            drone_state(mission, drone), zenoh.handlers.RingChannel(1)
        )
        self.estimate = session.declare_subscriber(
            drone_estimate(mission, drone), zenoh.handlers.RingChannel(1)
        )
        self.rssi = session.declare_subscriber(
            all_beacon_rssi(mission), zenoh.handlers.FifoChannel(1 << 14)
        )
        self.live = session.liveliness().declare_subscriber(
            all_alive(mission), zenoh.handlers.FifoChannel(1 << 12), history=True
        )

    def pump(self) -> None:
        now = time.monotonic()
        b = self.board
        if (s := self.state.try_recv()) is not None:
            b.on_state(s.payload.to_bytes(), now)
        if (s := self.estimate.try_recv()) is not None:
            b.on_estimate(s.payload.to_bytes(), now)
        while (s := self.rssi.try_recv()) is not None:
            ident = self.beacon_of(str(s.key_expr))
            if ident is not None:
                b.on_rssi(ident, s.payload.to_bytes(), now)
        while (s := self.live.try_recv()) is not None:
            who = alive_of_key(b.mission, str(s.key_expr))
            if who is not None:
                b.on_alive(who[0], who[1], s.kind == zenoh.SampleKind.PUT)

    def close(self) -> None:
        for entity in (self.state, self.estimate, self.rssi, self.live):
            entity.undeclare()


def run_status(
    target: Target,
    zenoh_options: ZenohOptions,
    *,
    once: bool = False,
    as_json: bool = False,
    rate_hz: float = 4.0,
    timeout_s: float = 10.0,
) -> int:
    """Show the mission until SIGINT (or, with ``once``, one snapshot); see the module doc."""
    board = StatusBoard(target.mission, target.drone)
    stop = threading.Event()
    period = 1.0 / rate_hz
    with stop_on_signals(stop), open_session(zenoh_options) as session:
        feed = _Feed(session, board)
        try:
            if once:
                return _once(feed, stop, as_json, timeout_s)
            _live(feed, stop, period)
        finally:
            feed.close()
    return EXIT_OK


def _once(feed: _Feed, stop: threading.Event, as_json: bool, timeout_s: float) -> int:
    deadline = time.monotonic() + timeout_s
    heard_at: float | None = None
    while not stop.wait(0.02):
        feed.pump()
        now = time.monotonic()
        if heard_at is None and feed.board.state is not None:
            heard_at = now
        if heard_at is not None and now - heard_at >= SETTLE_S:
            break
        if heard_at is None and now > deadline:
            print(
                f"status: no state from drone {feed.board.drone} of mission"
                f" {feed.board.mission} within {timeout_s:g} s",
                file=sys.stderr,
            )
            return EXIT_GOAL_FAILED
    snap = feed.board.snapshot(time.monotonic())
    if as_json:
        print(json.dumps(snap))
    else:
        from rich.console import Console

        Console().print(render(snap))
    return EXIT_OK


def _live(feed: _Feed, stop: threading.Event, period: float) -> None:
    from rich.console import Console
    from rich.live import Live

    console = Console()
    with Live(console=console, auto_refresh=False, transient=False) as live:
        next_at = time.monotonic()
        while not stop.is_set():
            feed.pump()
            live.update(render(feed.board.snapshot(time.monotonic())), refresh=True)
            next_at += period
            delay = next_at - time.monotonic()
            if delay < 0:
                next_at, delay = time.monotonic(), 0.0
            stop.wait(delay)
