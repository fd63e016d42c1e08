"""Every decoder of shared.messages fuzzed: it returns a valid message or raises
MessageError, never anything else (3 000 cases per message type, the same ones every run).

Cases mix random bytes, random JSON of any shape, and valid messages with one field
replaced by a wrong type, NaN/inf, a huge value, an unknown id, a negative or repeated
seq, or a stamp far in the future (decoding does not judge seq/stamp order: the node
does, see test_node_intake_fuzz.py).
"""

from __future__ import annotations

import json
import math
import random
from typing import Any

import msgspec
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shared.errors import MessageError
from shared.messages import MESSAGE_TYPES, LogRecord, Message, decode, encode
from tests.synthetic import EXAMPLE_MESSAGES

pytestmark = pytest.mark.pure

TYPES = (*MESSAGE_TYPES, LogRecord)

NASTY_NUMBERS: list[Any] = [
    math.nan,
    math.inf,
    -math.inf,
    1e308,
    -1e308,
    2**63,
    2**64,
    -(2**63) - 1,
    10**40,
    -1,
    0,
    2**62,  # a stamp ~146 years after the epoch: "far in the future"
    2**63 - 1,
    True,
    False,
    1e-320,
    -0.0,
    -50.5,
    3,
]
NASTY_STRINGS: list[Any] = [
    "",
    "b/1",
    "b*",
    "**",
    "b1\n",
    "x" * 65,
    "x" * 65_537,
    "b\u00e9",
    "\x00",
    "../b1",
    "NaN",
    "b01",
    "start",
    "abort",
]


def _json_values(seed: int, count: int) -> list[Any]:
    """A fixed pool of JSON values of every shape (drawing them from a pool keeps a case
    at ~0.2 ms; hypothesis' own recursive JSON strategies cost ~1.5 ms a case)."""
    rng = random.Random(seed)
    leaves = [None, *NASTY_NUMBERS, *NASTY_STRINGS, [], {}]
    pool: list[Any] = list(leaves)
    while len(pool) < count:
        kind = rng.randrange(4)
        if kind == 0:
            pool.append(rng.uniform(-1e9, 1e9))
        elif kind == 1:
            pool.append([rng.choice(leaves) for _ in range(rng.randrange(1, 4))])
        elif kind == 2:
            keys = ["beacon", "seq", "stamp_ns", "rssi_dbm", "x", ""]
            pool.append({rng.choice(keys): rng.choice(pool) for _ in range(rng.randrange(1, 4))})
        else:
            pool.append([rng.choice(pool), rng.choice(pool)])
    return pool


JSON_POOL = _json_values(7, 400)
JSON_ANY = st.sampled_from(JSON_POOL)
NASTY = st.sampled_from(NASTY_NUMBERS + NASTY_STRINGS)


def _dump(value: Any) -> bytes:
    # json.dumps writes NaN/Infinity literals (not JSON): the decoder must refuse them too.
    return json.dumps(value, allow_nan=True).encode()


def _mutate(message_type: type[Message], plan: int) -> bytes:
    """A valid message of ``message_type`` with 1-3 fields replaced (by any JSON value
    or a nasty number/string), removed or added, as chosen by the digits of ``plan``
    (one integer draw keeps a case cheap; hypothesis still shrinks it)."""
    fields: dict[str, Any] = msgspec.to_builtins(EXAMPLE_MESSAGES[message_type])
    names = sorted(fields)
    nasty = NASTY_NUMBERS + NASTY_STRINGS
    for _ in range(1 + plan % 3):
        plan //= 3
        action, plan = plan % 5, plan // 5
        name, plan = names[plan % len(names)], plan // len(names)
        if action <= 1:
            fields[name], plan = JSON_POOL[plan % len(JSON_POOL)], plan // len(JSON_POOL)
        elif action == 2:
            fields[name], plan = nasty[plan % len(nasty)], plan // len(nasty)
        elif action == 3:
            fields.pop(name, None)
        else:
            fields["extra" if plan % 2 else ""], plan = JSON_POOL[plan % 97], plan // 97
    return _dump(fields)


def mutated(message_type: type[Message]) -> st.SearchStrategy[bytes]:
    return st.integers(0, 2**64).map(lambda plan: _mutate(message_type, plan))


def payloads(message_type: type[Message]) -> st.SearchStrategy[bytes]:
    valid = encode(EXAMPLE_MESSAGES[message_type])
    return st.one_of(
        st.binary(max_size=120),
        JSON_ANY.map(_dump),
        mutated(message_type),
        mutated(message_type),
        # truncated / spliced valid payloads
        st.integers(0, len(valid)).map(lambda n: valid[:n]),
        st.tuples(st.integers(0, len(valid)), st.binary(max_size=8)).map(
            lambda t: valid[: t[0]] + t[1] + valid[t[0] :]
        ),
    )


def _all_floats_finite(value: Any) -> bool:
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, dict):
        return all(_all_floats_finite(v) for v in value.values())
    if isinstance(value, list | tuple):
        return all(_all_floats_finite(v) for v in value)
    return True


def _check(message_type: type[Message], payload: bytes) -> None:
    try:
        message = decode(message_type, payload)
    except MessageError as exc:
        assert message_type.__name__ in str(exc)
        return
    # Anything that decodes is a well-formed, finite message that encodes again.
    assert type(message) is message_type
    assert _all_floats_finite(msgspec.to_builtins(message))
    assert decode(message_type, encode(message)) == message


FUZZ = settings(
    max_examples=3_000,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


@pytest.mark.parametrize("message_type", TYPES, ids=lambda t: t.__name__)
def test_decode_raises_only_message_error(message_type: type[Message]) -> None:
    @FUZZ
    @given(payloads(message_type))
    def run(payload: bytes) -> None:
        _check(message_type, payload)

    run()


@pytest.mark.parametrize("message_type", TYPES, ids=lambda t: t.__name__)
def test_decode_accepts_str_bytearray_and_memoryview_alike(message_type: type[Message]) -> None:
    valid = encode(EXAMPLE_MESSAGES[message_type])
    for payload in (valid, bytearray(valid), memoryview(valid), valid.decode()):
        assert decode(message_type, payload) == EXAMPLE_MESSAGES[message_type]
    for bad in ("\udcff", bytearray(b"\xff\xfe"), memoryview(b"{")):
        with pytest.raises(MessageError):
            decode(message_type, bad)
