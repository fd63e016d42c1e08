from __future__ import annotations

import json
import math

import msgspec
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shared.errors import MessageError
from shared.messages import (
    MAX_PAYLOAD_BYTES,
    MESSAGE_TYPES,
    DroneEstimate,
    LogRecord,
    Message,
    RssiSample,
    decode,
    encode,
    json_schema,
    within_depth,
)
from tests.synthetic import EXAMPLE_MESSAGES

pytestmark = pytest.mark.pure

EXAMPLES = list(EXAMPLE_MESSAGES.values())


def test_every_type_has_an_example() -> None:
    assert {type(m) for m in EXAMPLES} == set(MESSAGE_TYPES) | {LogRecord}
    assert all(type(m) is t for t, m in EXAMPLE_MESSAGES.items())


@pytest.mark.parametrize("message", EXAMPLES, ids=lambda m: type(m).__name__)
def test_round_trip(message: Message) -> None:
    assert decode(type(message), encode(message)) == message


@pytest.mark.parametrize("message_type", MESSAGE_TYPES, ids=lambda t: t.__name__)
def test_schema_is_named_after_the_type(message_type: type[Message]) -> None:
    schema = json_schema(message_type)
    assert message_type.__name__ in schema["$defs"]


@pytest.mark.parametrize(
    ("payload", "fragment"),
    [
        (b"not json", "malformed"),
        (b'{"beacon":"b1","seq":1,"stamp_ns":1,"rssi_dbm":NaN}', "malformed"),
        (b'{"beacon":"b1","seq":1,"stamp_ns":1,"rssi_dbm":1e999}', "rssi_dbm"),
        (b'{"beacon":"b1","seq":1,"stamp_ns":1,"rssi_dbm":null}', "rssi_dbm"),
        (b'{"beacon":"b1","seq":1,"stamp_ns":-1,"rssi_dbm":-50}', "stamp_ns"),
        (b'{"beacon":"b1","seq":-4,"stamp_ns":1,"rssi_dbm":-50}', "seq"),
        (b'{"beacon":"b/1","seq":1,"stamp_ns":1,"rssi_dbm":-50}', "beacon"),
        (b'{"beacon":"b1\\n","seq":1,"stamp_ns":1,"rssi_dbm":-50}', "beacon"),
        (b'{"beacon":"b1","seq":1,"stamp_ns":1,"rssi_dbm":"-50"}', "rssi_dbm"),
        (b'{"beacon":"b1","seq":1,"stamp_ns":1}', "rssi_dbm"),
        (b"[1,2,3]", "object"),
    ],
)
def test_bad_rssi_payloads_raise_message_error_naming_the_field(
    payload: bytes, fragment: str
) -> None:
    with pytest.raises(MessageError) as info:
        decode(RssiSample, payload)
    assert "RssiSample" in str(info.value)
    assert fragment in str(info.value)


def test_nan_never_survives_an_encode_decode() -> None:
    # msgspec writes NaN as null; the decoder then refuses it instead of yielding NaN.
    with pytest.raises(MessageError):
        decode(RssiSample, encode(RssiSample(beacon="b1", seq=1, stamp_ns=1, rssi_dbm=math.nan)))


def test_unknown_fields_are_ignored_for_forward_compatibility() -> None:
    payload = b'{"beacon":"b1","seq":1,"stamp_ns":1,"rssi_dbm":-50,"channel":11}'
    assert decode(RssiSample, payload).rssi_dbm == -50


def test_a_drone_estimate_without_motion_states_decodes_as_not_stated() -> None:
    old = (
        b'{"drone":"d1","seq":3,"stamp_ns":5,'
        b'"beacons":[{"beacon":"b1","range_m":4.0,"range_rate_mps":0.0}]}'
    )
    estimate = decode(DroneEstimate, old)
    assert estimate.beacons[0].moving is None
    walking = msgspec.structs.replace(estimate.beacons[0], moving=True)
    again = decode(DroneEstimate, encode(msgspec.structs.replace(estimate, beacons=(walking,))))
    assert again.beacons[0].moving is True


def test_messages_are_frozen() -> None:
    sample = EXAMPLES[0]
    with pytest.raises(AttributeError):
        sample.seq = 4  # type: ignore[misc]
    assert isinstance(sample, msgspec.Struct)


# -- decode is total: deep and huge payloads -------------------------------------------------


def _with_extra_field(message: Message, extra: bytes) -> bytes:
    """``message``'s JSON with one more (unknown, so ignored) field holding ``extra``."""
    return encode(message)[:-1] + b',"zz_extra":' + extra + b"}"


@pytest.mark.parametrize("message", EXAMPLES, ids=lambda m: type(m).__name__)
@pytest.mark.parametrize("opener", [b"[", b'{"a":'], ids=["arrays", "objects"])
def test_a_2000_deep_document_is_a_message_error(message: Message, opener: bytes) -> None:
    closer = b"]" if opener == b"[" else b"}"
    deep = opener * 2000 + (b"" if opener == b"[" else b"1") + closer * 2000
    for payload in (deep, _with_extra_field(message, deep)):
        with pytest.raises(MessageError, match="nested deeper"):
            decode(type(message), payload)


@pytest.mark.parametrize("message", EXAMPLES, ids=lambda m: type(m).__name__)
def test_brackets_inside_strings_and_moderate_nesting_still_decode(message: Message) -> None:
    text = b'"[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[ \\"{{{{{{{{{{{{{{{{{{{{{{{{{{{{{{{{{{\\\\"'
    nested = b"[" * 15 + b"]" * 15
    payload = _with_extra_field(message, b"[" + text + b"," + nested + b"]")
    assert decode(type(message), payload) == message


def test_a_payload_over_the_size_limit_is_a_message_error() -> None:
    sample = RssiSample(beacon="b01", seq=1, stamp_ns=1, rssi_dbm=-50.0)
    huge = _with_extra_field(sample, b"[" + b"0," * (MAX_PAYLOAD_BYTES // 2) + b"0]")
    with pytest.raises(MessageError, match="bytes >"):
        decode(RssiSample, huge)


def _depth(value: object) -> int:
    if isinstance(value, list):
        return 1 + max((_depth(v) for v in value), default=0)
    if isinstance(value, dict):
        return 1 + max((_depth(v) for v in value.values()), default=0)
    return 0


_json_values = st.recursive(
    st.none() | st.integers() | st.text(alphabet='[]{}"\\ab', max_size=6),
    lambda inner: (
        st.lists(inner, max_size=3)
        | st.dictionaries(st.text(alphabet='[]{}"\\k', max_size=4), inner, max_size=3)
    ),
    max_leaves=60,
)


@settings(max_examples=500)
@given(_json_values, st.integers(min_value=1, max_value=8))
def test_within_depth_passes_up_to_the_limit_and_refuses_beyond_twice_it(
    value: object, limit: int
) -> None:
    payload = json.dumps(value).encode()
    depth = _depth(value)
    if depth <= limit:
        assert within_depth(payload, limit)
    if depth > 2 * limit:
        assert not within_depth(payload, limit)
