from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from shared import keys
from shared.errors import KeyNameError

pytestmark = pytest.mark.pure


def test_every_key_lives_under_the_mission_prefix() -> None:
    built = [
        keys.beacon_rssi("m1", "b01"),
        keys.drone_state("m1", "d1"),
        keys.drone_estimate("m1", "d1"),
        keys.drone_cmd("m1", "d1"),
        keys.truth_beacon("m1", "b01"),
        keys.truth_drone("m1", "d1"),
        keys.alive("m1", "beacon", "b01"),
    ]
    assert all(k.startswith("rangecover/m1/") for k in built)
    assert len(set(built)) == len(built)


def test_interfaces_key_shapes() -> None:
    assert keys.beacon_rssi("fig5", "b03") == "rangecover/fig5/beacon/b03/rssi"
    assert keys.drone_cmd("fig5", "d1") == "rangecover/fig5/drone/d1/cmd"
    assert keys.truth_drone("fig5", "d1") == "rangecover/fig5/truth/drone/d1"
    assert keys.alive("fig5", "drone", "d1") == "rangecover/fig5/alive/drone/d1"


@pytest.mark.parametrize(
    "bad", ["", "a/b", "a*", "$x", "with space", "x" * 65, "a?b", "a#b", "b01\n"]
)
def test_names_that_would_break_the_key_space_are_rejected(bad: str) -> None:
    with pytest.raises(KeyNameError, match="must be 1-64"):
        keys.beacon_rssi("m", bad)
    with pytest.raises(KeyNameError):
        keys.mission_all(bad)


def test_parsing_keys_back() -> None:
    assert keys.rssi_key_reader("m")(keys.beacon_rssi("m", "b7")) == "b7"
    assert keys.rssi_key_reader("m")(keys.beacon_rssi("other", "b7")) is None
    assert keys.rssi_key_reader("m")(keys.drone_state("m", "d1")) is None
    assert keys.rssi_key_reader("m")("rangecover/m/beacon/b7/rssi/extra") is None
    assert keys.alive_of_key("m", keys.alive("m", "beacon", "b7")) == ("beacon", "b7")
    assert keys.alive_of_key("m", keys.truth_drone("m", "d1")) is None
    # A mission whose name is a prefix of another never matches the other's keys.
    assert keys.rssi_key_reader("m")(keys.beacon_rssi("m2", "b1")) is None


@given(
    st.lists(st.sampled_from(["beacon", "rssi", "b01", "", "x*", "a-b", "m"]), max_size=5).map(
        "/".join
    )
)
def test_the_rssi_key_reader_agrees_with_splitting_the_key(tail: str) -> None:
    """The drone's per-sample parser against the plain definition: the chunks after the
    mission prefix are exactly ``beacon``, an id, ``rssi``."""
    key = f"rangecover/m/{tail}"
    chunks = tail.split("/")
    expected = (
        chunks[1] if len(chunks) == 3 and chunks[0] == "beacon" and chunks[2] == "rssi" else None
    )
    assert keys.rssi_key_reader("m")(key) == expected
    assert keys.rssi_key_reader("m")(f"rangecover/other/{tail}") is None
