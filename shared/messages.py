"""The messages of a mission: one frozen, typed struct per message type.

Payloads on the wire are UTF-8 JSON. ``encode`` and ``decode`` are the one pair of
functions for every type; ``decode`` validates (types, ranges, finiteness) so that a
value that reaches the algorithms is always a real number in a plausible range. A bad
payload raises :class:`shared.errors.MessageError` naming the type and the field.

``json_schema(T)`` gives the JSON Schema recorded in MCAP for each type; the schema
name is the type's ``__name__``.
"""

from __future__ import annotations

import re
from typing import Annotated, Any, Final, TypeVar

import msgspec

from shared.errors import MessageError

# Bounds double as finiteness checks: NaN and ±inf fail any range constraint.
Stamp = Annotated[int, msgspec.Meta(ge=0, le=2**63 - 1)]
Seq = Annotated[int, msgspec.Meta(ge=0, le=2**63 - 1)]
Coordinate = Annotated[float, msgspec.Meta(ge=-1e7, le=1e7)]
Angle = Annotated[float, msgspec.Meta(ge=-1e3, le=1e3)]
Rssi = Annotated[float, msgspec.Meta(ge=-200.0, le=50.0)]
Distance = Annotated[float, msgspec.Meta(ge=0.0, le=1e7)]
Rate = Annotated[float, msgspec.Meta(ge=-1e4, le=1e4)]
Ident = Annotated[str, msgspec.Meta(pattern=r"^[A-Za-z0-9_\-]{1,64}$(?!\n)")]
Count = Annotated[int, msgspec.Meta(ge=0)]
Variance = Annotated[float, msgspec.Meta(ge=-1e14, le=1e14)]
Probability = Annotated[float, msgspec.Meta(ge=0.0, le=1.0)]
Decibel = Annotated[float, msgspec.Meta(ge=-1e3, le=1e3)]


class Message(msgspec.Struct, frozen=True, forbid_unknown_fields=False):
    """Base of every message: unknown fields are ignored so that newer senders that
    add fields keep working with older receivers (docs/interfaces.md: extend, don't break)."""


class RssiSample(Message, frozen=True):
    """One RSSI reading of a beacon, as measured at the drone's radio."""

    beacon: Ident
    seq: Seq
    stamp_ns: Stamp
    rssi_dbm: Rssi


class DroneState(Message, frozen=True):
    """The drone's own view of itself, published every control step."""

    drone: Ident
    seq: Seq
    stamp_ns: Stamp
    position: tuple[Coordinate, Coordinate, Coordinate]
    heading_rad: Angle
    speed_mps: Rate
    mode: str
    farthest: Ident | None = None
    max_range_m: Distance | None = None
    beacons: Count = 0
    goal_reached: bool = False
    dropped: dict[str, Count] = msgspec.field(default_factory=dict)
    """Inputs dropped since start, per reason (e.g. ``rssi/decode``, ``rssi/stale``)."""
    confidence: Probability | None = None
    """The drone's own probability, under its estimates' uncertainty, that every target
    is in the camera's footprint now (None before it has an estimate of every target)."""


class BeaconEstimate(msgspec.Struct, frozen=True, forbid_unknown_fields=False):
    """What the drone believes about one beacon."""

    beacon: Ident
    range_m: Distance
    range_rate_mps: Rate
    position: tuple[Coordinate, Coordinate] | None = None
    covariance: tuple[Variance, Variance, Variance] | None = None
    """The position's covariance (m²): σₓₓ, σₓᵧ, σᵧᵧ."""
    tx_offset_db: Decibel | None = None
    """The estimated offset of this beacon's p_t from the nominal one (dB)…"""
    tx_offset_sd_db: Decibel | None = None
    """…and its standard deviation (dB)."""
    moving: bool | None = None
    """The drone's motion state of this beacon, from its RSSI: True, it walks; False, it
    stands; None: not stated (a strategy that does not tell, or an older recording)."""


class DroneEstimate(Message, frozen=True):
    """The drone's estimates of every beacon it hears, published every control step."""

    drone: Ident
    seq: Seq
    stamp_ns: Stamp
    beacons: tuple[BeaconEstimate, ...] = ()
    center: tuple[Coordinate, Coordinate] | None = None
    """Where the strategy believes the centre of the smallest circle is, if it does."""
    radius_m: Distance | None = None
    confidence: Probability | None = None
    """As :attr:`DroneState.confidence`."""


class Truth(Message, frozen=True):
    """A true position, published in simulation only. The drone never subscribes."""

    id: Ident
    stamp_ns: Stamp
    position: tuple[Coordinate, ...]
    heading_rad: Angle | None = None


class Command(Message, frozen=True):
    """A request to the drone's ``cmd`` queryable."""

    command: str


class CommandReply(Message, frozen=True):
    """The drone's answer to a :class:`Command`: the mode it is in afterwards."""

    ok: bool
    mode: str
    error: str | None = None


LogLevel = Annotated[int, msgspec.Meta(ge=0, le=5)]
"""Foxglove's levels: 0 unknown, 1 debug, 2 info, 3 warning, 4 error, 5 fatal."""
LogText = Annotated[str, msgspec.Meta(max_length=65536)]


class LogRecord(Message, frozen=True):
    """One log line of a process, published on ``log/<role>/<id>`` (shared.keys.log)."""

    role: Ident
    id: Ident
    stamp_ns: Stamp
    level: LogLevel
    message: LogText
    file: LogText = ""
    line: Count = 0


MESSAGE_TYPES: Final[tuple[type[Message], ...]] = (
    RssiSample,
    DroneState,
    DroneEstimate,
    Truth,
    Command,
    CommandReply,
)

M = TypeVar("M", bound=msgspec.Struct)

MAX_PAYLOAD_BYTES: Final = 1 << 22
"""4 MiB: the largest payload decoded. The largest real ones: a DroneEstimate of 1 000
beacons ≈ 0.1 MB, a LogRecord of two 64 Ki-character texts all escaped ≈ 0.8 MB."""
MAX_DEPTH: Final = 16
"""Deepest nesting of arrays and objects decoded; every message type nests at most 4
(DroneEstimate → beacons → BeaconEstimate → position)."""

_STRING = re.compile(rb'"[^"]*"')
_NOT_STRUCTURE = bytes(b for b in range(256) if b not in b'[]{}"')
_DECODE_ERRORS = (
    msgspec.MsgspecError,
    RecursionError,
    MemoryError,
    UnicodeError,
    ValueError,
    OverflowError,
)
"""Everything a JSON decode can raise on bad bytes (UnicodeError: a ``str`` payload with
a lone surrogate; RecursionError, MemoryError: deep or huge documents)."""

_encoder = msgspec.json.Encoder()
_decoders: dict[type[Any], msgspec.json.Decoder[Any]] = {}


def encode(message: msgspec.Struct) -> bytes:
    """The UTF-8 JSON payload of ``message``."""
    return _encoder.encode(message)


def decode(message_type: type[M], payload: bytes | bytearray | memoryview | str) -> M:
    """Decode and validate ``payload`` as ``message_type``, or raise MessageError (and
    nothing else, whatever ``payload`` holds)."""
    name = message_type.__name__
    if isinstance(payload, str):  # a lone surrogate passes here and fails as bad UTF-8
        payload = payload.encode("utf-8", "surrogatepass")
    size = len(payload)
    if size > MAX_PAYLOAD_BYTES:
        raise MessageError(name, f"payload of {size} bytes > {MAX_PAYLOAD_BYTES}")
    if not within_depth(payload, MAX_DEPTH):
        raise MessageError(name, f"nested deeper than {MAX_DEPTH} levels")
    decoder = _decoders.get(message_type)
    if decoder is None:
        decoder = _decoders[message_type] = msgspec.json.Decoder(message_type)
    try:
        result: M = decoder.decode(payload)
    except _DECODE_ERRORS as exc:
        raise MessageError(name, f"{type(exc).__name__}: {exc}") from None
    return result


def within_depth(payload: bytes | bytearray | memoryview, limit: int) -> bool:
    """True for every JSON text ``payload`` nested at most ``limit`` deep, False for every
    one nested deeper than ``2 * limit`` (brackets inside strings do not count), and
    False for brackets or quotes that do not pair up (no JSON anyway).

    C-speed throughout: a payload with at most ``limit`` brackets passes at once;
    otherwise escaped backslashes and quotes are cut out, then everything but brackets
    and quotes, then the strings; then the innermost pairs are removed ``limit`` times
    (a pass removes one level or two: ``[]`` then ``{}``)."""
    data = bytes(payload)
    if data.count(b"[") + data.count(b"{") <= limit:
        return True
    structure = data.replace(b"\\\\", b"").replace(b'\\"', b"").translate(None, _NOT_STRUCTURE)
    structure = structure.replace(b'""', b"")  # the strings without brackets
    brackets = _STRING.sub(b"", structure) if b'"' in structure else structure
    for _ in range(limit):
        if not brackets:
            return True
        brackets = brackets.replace(b"[]", b"").replace(b"{}", b"")
    return not brackets


def json_schema(message_type: type[msgspec.Struct]) -> dict[str, Any]:
    """The JSON Schema of ``message_type`` (self-contained, with ``$defs``)."""
    schema: dict[str, Any] = msgspec.json.schema(message_type)
    return schema


# -- the autopilot's own telemetry (a MAVLink vehicle), published beside ours -----------
Real = Annotated[float, msgspec.Meta(ge=-1e9, le=1e9)]
Word = Annotated[int, msgspec.Meta(ge=-(2**63), le=2**63 - 1)]
Text = Annotated[str, msgspec.Meta(max_length=256)]


class AutopilotHeartbeat(Message, frozen=True):
    """The autopilot's MAVLink HEARTBEAT; ``mode`` is its flight mode by name."""

    drone: Ident
    stamp_ns: Stamp
    autopilot: Text
    type: Word
    base_mode: Word
    custom_mode: Word
    system_status: Word
    mode: Text
    armed: bool


class AutopilotLocalPosition(Message, frozen=True):
    """LOCAL_POSITION_NED (m, m/s; x north, y east, z down from the autopilot's origin)."""

    drone: Ident
    stamp_ns: Stamp
    time_boot_ms: Word
    x: Real
    y: Real
    z: Real
    vx: Real
    vy: Real
    vz: Real


class AutopilotAttitude(Message, frozen=True):
    """ATTITUDE (rad, rad/s; yaw clockwise from north)."""

    drone: Ident
    stamp_ns: Stamp
    time_boot_ms: Word
    roll: Real
    pitch: Real
    yaw: Real
    rollspeed: Real
    pitchspeed: Real
    yawspeed: Real


class AutopilotSysStatus(Message, frozen=True):
    """SYS_STATUS: sensor bit fields, load (‰), battery (mV, %), link errors."""

    drone: Ident
    stamp_ns: Stamp
    sensors_present: Word
    sensors_enabled: Word
    sensors_health: Word
    load: Word
    voltage_battery_mv: Word
    battery_remaining: Word
    drop_rate_comm: Word
    errors_comm: Word


class AutopilotStatusText(Message, frozen=True):
    """STATUSTEXT: severity 0 emergency … 7 debug (MAV_SEVERITY)."""

    drone: Ident
    stamp_ns: Stamp
    severity: Word
    text: Text


AUTOPILOT_MESSAGE_TYPES: Final[dict[str, type[Message]]] = {
    "heartbeat": AutopilotHeartbeat,
    "local_position_ned": AutopilotLocalPosition,
    "attitude": AutopilotAttitude,
    "sys_status": AutopilotSysStatus,
    "statustext": AutopilotStatusText,
}
"""Each type by the last chunk of its key (shared.keys.drone_autopilot)."""
