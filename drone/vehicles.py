"""What the drone node flies: one interface, two vehicles.

    Vehicle ── SimulatedVehicle   the unicycle of eq. (1) (drone.vehicle), integrated
            │                     between ticks: the default, and what ``simulate`` uses
            └─ MavlinkVehicle     a flight controller over MAVLink (drone.mavlink_vehicle)

Each control tick the node asks ``pose_at(t)`` (and ``truth_at(t)`` for the truth
topic), steps the core on that pose, and hands the command it flies to ``fly(t, cmd,
mode)``; ``truth_ahead(t + period)``, where known, is the truth of the next tick,
published before it comes. ``link_ok(t)`` says whether the vehicle is heard;
:class:`LinkWatch` turns a lost link into a hold of the core (and a log line), and its
return into a resume.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from typing import Protocol

from drone.core import ALTITUDE_TOL_M, DroneCore, Mode
from drone.safety import fly_checked
from drone.vehicle import Pose, Unicycle, VehicleCommand
from shared.clock import NS_PER_S
from shared.errors import RangecoverError

_log = logging.getLogger("rangecover.drone.vehicle")


class AutopilotError(RangecoverError):
    """The flight controller cannot be reached, is not one we fly, or refused a step."""

    def __init__(self, what: str, reason: str) -> None:
        super().__init__(f"autopilot: {what}: {reason}")


class Vehicle(Protocol):
    altitude_tol_m: float
    """How close to a goal altitude counts as reached (drone.core)."""
    position_tol_m: float
    """How close to a goal position counts as reached: the vehicle's horizontal
    position-hold error (drone.core hands it to the strategy)."""
    cover_margin_m: float
    """Climbed above the strategy's final altitude: the vehicle's position error."""
    position_sd_m: float
    """Standard deviation of the vehicle's reported horizontal position against the
    place the radio heard it from (m): each reading is tagged with that position, so the
    motion detector counts this error as reading noise."""
    stalls: int
    """Ticks after which the vehicle had held because the control loop stalled."""

    def pose_at(self, t_ns: int) -> Pose:
        """The vehicle's pose at mission time ``t_ns`` (its newest, for a real one)."""
        ...

    def truth_at(self, t_ns: int) -> Pose | None:
        """The simulator's true pose, or None where there is no simulator."""
        ...

    def truth_ahead(self, t_ns: int) -> Pose | None:
        """The simulator's true pose at ``t_ns`` (the next tick) if the command flown now
        holds till then, or None where it is not known ahead."""
        ...

    def stream_truth(self, sink: Callable[[int, Pose], None] | None, every_ns: int) -> bool:
        """Hand the simulator's true pose to ``sink`` as the simulator reports it, at most
        once every ``every_ns`` of mission time, from the vehicle's own thread (None: no
        more); False where the truth is only had by :meth:`truth_at`."""
        ...

    def limit(self, cmd: VehicleCommand) -> VehicleCommand:
        """The command the vehicle can fly (clamped to its limits)."""
        ...

    def fly(self, t_ns: int, cmd: VehicleCommand, mode: Mode) -> None:
        """Fly ``cmd`` from ``t_ns`` on; ``mode`` is the core's mode for it."""
        ...

    def link_ok(self, t_ns: int) -> bool:
        """Whether the vehicle was heard recently enough to be flown."""
        ...

    def close(self) -> None: ...


class SimulatedVehicle:
    """The unicycle: the command of one tick is flown exactly until the next."""

    altitude_tol_m = ALTITUDE_TOL_M
    position_tol_m = 0.0
    """The unicycle flies exactly to a point: the strategy's own tolerance applies."""
    cover_margin_m = 0.0

    def __init__(
        self, unicycle: Unicycle, checked_s: float = math.inf, position_sd_m: float = 0.0
    ) -> None:
        """``checked_s``: a command is flown for at most this long (the span the safety
        limiter checked it over, drone.safety.fly_checked); past it the vehicle holds.
        ``position_sd_m``: how far off the simulated radio may hear the drone (0: the
        radio is computed from this very pose, as in one process)."""
        self.position_sd_m = position_sd_m
        self.unicycle = unicycle
        self.checked_s = checked_s
        self.stalls = 0
        self._last: tuple[int, VehicleCommand] | None = None

    @property
    def pose(self) -> Pose:
        """The pose after the commands flown so far (none since the last ``pose_at``)."""
        return self.unicycle.pose

    def pose_at(self, t_ns: int) -> Pose:
        if self._last is not None:
            since, cmd = self._last
            if fly_checked(self.unicycle, cmd, (t_ns - since) / NS_PER_S, self.checked_s) > 0.0:
                self.stalls += 1
            self._last = None
        return self.unicycle.pose

    def truth_at(self, t_ns: int) -> Pose | None:
        return self.pose_at(t_ns)

    def truth_ahead(self, t_ns: int) -> Pose | None:
        # The command given at the tick is flown until the next one, for at most
        # checked_s (fly_checked, which moves by the same Unicycle.predict).
        if self._last is None:
            return self.unicycle.pose
        since, cmd = self._last
        elapsed = (t_ns - since) / NS_PER_S
        flown = min(elapsed, self.checked_s) if self.checked_s > 0.0 else 0.0
        return self.unicycle.predict(cmd, flown)

    def stream_truth(self, sink: Callable[[int, Pose], None] | None, every_ns: int) -> bool:
        return False  # the unicycle moves only when flown: its truth is the tick's pose

    def limit(self, cmd: VehicleCommand) -> VehicleCommand:
        return self.unicycle.limit(cmd)

    def fly(self, t_ns: int, cmd: VehicleCommand, mode: Mode) -> None:
        self._last = (t_ns, cmd)

    def link_ok(self, t_ns: int) -> bool:
        return True

    def close(self) -> None:
        return None


class LinkWatch:
    """Holds the core while the vehicle is not heard; resumes it when it is back, unless
    the operator changed the mode meanwhile (a hold we did not make is left alone)."""

    def __init__(self) -> None:
        self.lost_at_ns: int | None = None
        self.held_by_us = False
        self.losses = 0

    def update(self, ok: bool, t_ns: int, core: DroneCore) -> None:
        if not ok and self.lost_at_ns is None:
            self.lost_at_ns = t_ns
            self.losses += 1
            core.dropped["vehicle/link_lost"] += 1
            flying = core.mode not in (Mode.HOLDING, Mode.IDLE, Mode.LANDED, Mode.ABORTED)
            accepted = flying and core.command("hold")[0]
            self.held_by_us = accepted
            _log.warning(
                f"autopilot link lost at t = {t_ns / NS_PER_S:.2f} s: "
                + ("holding" if accepted else f"staying in {core.mode}")
            )
        elif ok and self.lost_at_ns is not None:
            gone_s = (t_ns - self.lost_at_ns) / NS_PER_S
            self.lost_at_ns = None
            resumed = self.held_by_us and core.mode == Mode.HOLDING and core.command("resume")[0]
            self.held_by_us = False
            _log.warning(
                f"autopilot link back at t = {t_ns / NS_PER_S:.2f} s after {gone_s:.2f} s: "
                + (f"resumed {core.mode}" if resumed else f"staying in {core.mode}")
            )
