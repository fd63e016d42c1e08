"""Where a restarted drone's vehicle is: asked of the ground station's recorder."""

from __future__ import annotations

import time

import zenoh

from drone.vehicle import Pose
from shared.errors import MessageError
from shared.keys import truth_drone
from shared.messages import Truth, decode

RESUME_TIMEOUT_S = 1.0
"""How long a restarted drone waits for the recorder's newest truth of its vehicle."""
RESUME_RETRY_S = 0.05


def resume_pose(
    session: zenoh.Session, mission: str, ident: str, timeout_s: float = RESUME_TIMEOUT_S
) -> Pose | None:
    """The vehicle's last known pose after a restart: a ``get`` on our own
    ``truth/drone/<id>``, answered by the ground station's recorder with the newest truth
    it recorded; None if nothing valid answers within ``timeout_s``."""
    newest: Truth | None = None
    deadline = time.monotonic() + timeout_s
    # Asked again until the deadline: a session just opened may not know the recorder's
    # queryable yet, and then the get ends at once with no reply.
    while newest is None and (left := deadline - time.monotonic()) > 0:
        asked = time.monotonic()
        for reply in session.get(truth_drone(mission, ident), timeout=left):
            if reply.ok is None:
                continue
            try:
                truth = decode(Truth, reply.ok.payload.to_bytes())
            except MessageError:
                continue
            if truth.id != ident or len(truth.position) != 3:
                continue
            if newest is None or truth.stamp_ns > newest.stamp_ns:
                newest = truth
        if newest is None:
            time.sleep(max(0.0, min(RESUME_RETRY_S - (time.monotonic() - asked), left)))
    if newest is None:
        return None
    x, y, z = newest.position
    return Pose(x, y, z, newest.heading_rad or 0.0)
