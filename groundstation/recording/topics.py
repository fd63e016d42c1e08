"""Which message type each key of a mission carries (the schema of its MCAP topic).

One message type per key (INTERFACES.md). Liveliness changes have no payload on the
wire; the recorder writes them as :class:`LivelinessChange` on the token's own key.
"""

from __future__ import annotations

import msgspec

from shared.keys import chunks_after_prefix
from shared.messages import (
    AUTOPILOT_MESSAGE_TYPES,
    DroneEstimate,
    DroneState,
    LogRecord,
    Message,
    RssiSample,
    Truth,
)


class LivelinessChange(msgspec.Struct, frozen=True):
    """A liveliness token appeared (``alive`` true) or went away (``alive`` false)."""

    role: str
    id: str
    alive: bool
    stamp_ns: int


def message_type_of_key(mission: str, key: str) -> type[Message] | None:
    """The message type published on ``key``, or None for a key outside the schema."""
    chunks = chunks_after_prefix(mission, key)
    if (
        chunks is not None
        and len(chunks) == 4
        and chunks[0] == "drone"
        and chunks[2] == "autopilot"
    ):
        return AUTOPILOT_MESSAGE_TYPES.get(chunks[3])  # drone/<id>/autopilot/<name>
    if chunks is None or len(chunks) != 3:
        return None
    head, _ident, tail = chunks
    if head == "beacon" and tail == "rssi":
        return RssiSample
    if head == "drone" and tail == "state":
        return DroneState
    if head == "drone" and tail == "estimate":
        return DroneEstimate
    if head == "truth" and _ident in ("beacon", "drone"):
        return Truth
    if head == "log":
        return LogRecord  # log/<role>/<id>: shared.logbus
    return None
