"""When the recorder's Zenoh session is to be opened anew: pure, no Zenoh, no clock.

After a backhaul cut a client's session normally reconnects by itself (Zenoh retries its
``connect`` endpoints), but in 2 of about 30 cuts through the drone's relay it never did:
the rest of the mission went unrecorded. In 1 of 18 runs of the secure relay test the
session stayed linked, the relay listed and every token alive, and yet no sample came for
the rest of the mission (the same cut left another client's session on the same link
receiving). The recorder therefore watches whom its session is linked to (the routers
and peers Zenoh lists) and whether it is fed: once it has heard one, ``after_s`` with no
router and no peer, or linked but with a drone alive and no sample (a drone publishes
its state every tick), makes it close that session and open a new one
(groundstation.recording.sessions). A session that never heard anyone (a router that
only clients connect to: Zenoh lists neither) is never reopened.
"""

from __future__ import annotations

import zenoh

REOPEN_AFTER_S = 10.0
"""Default silence before the recorder opens its session anew: past the 3 s lease of a
lossy link and Zenoh's own reconnect (0.44 s after link-up with the field profile's
retry, 2.95 s with the defaults: deploy/README.md)."""


class SilenceWatch:
    """Says when a session has heard no router or peer, or been linked and not fed, for
    ``after_s`` seconds."""

    def __init__(self, after_s: float, now_s: float) -> None:
        if not after_s > 0:
            raise ValueError(f"the silence before a reopen must be > 0 s, not {after_s}")
        self.after_s = after_s
        self._armed = False
        self._last_s = now_s

    def reopened(self, now_s: float) -> None:
        """A new session was opened at ``now_s``: it has ``after_s`` to hear someone."""
        self._last_s = now_s

    def silent(self, now_s: float, heard: bool, fed: bool = True) -> bool:
        """``heard``: the session has a router or a peer at ``now_s``; ``fed``: samples
        come (or no one is there to send them). True when it is time to reopen: someone
        was heard once, and for ``after_s`` no one was, or the session was not fed."""
        if heard:
            self._armed = True
            if fed:
                self._last_s = now_s
                return False
        return self._armed and now_s - self._last_s >= self.after_s


def hears_anyone(session: zenoh.Session) -> bool:
    """The session is linked to at least one router or peer."""
    info = session.info
    return bool(list(info.routers_zid()) or list(info.peers_zid()))
