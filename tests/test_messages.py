from __future__ import annotations

import math

import msgspec
import pytest

from shared.errors import MessageError
from shared.messages import (
    MESSAGE_TYPES,
    LogRecord,
    Message,
    RssiSample,
    decode,
    encode,
    json_schema,
)
from tests.synthetic import EXAMPLE_MESSAGES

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


def test_messages_are_frozen() -> None:
    sample = EXAMPLES[0]
    with pytest.raises(AttributeError):
        sample.seq = 4  # type: ignore[misc]
    assert isinstance(sample, msgspec.Struct)
