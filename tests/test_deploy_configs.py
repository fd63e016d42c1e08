"""Every example configuration in deploy/ is one Zenoh accepts (its keys are strict)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import zenoh

DEPLOY = Path(__file__).resolve().parent.parent / "deploy"
CONFIGS = sorted(DEPLOY.rglob("*.json5"))


def test_there_are_configs_for_every_topology() -> None:
    folders = {p.parent.name for p in CONFIGS}
    assert {"a-local", "b-gs-router", "c-drone-relay", "secure"} <= folders


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_zenoh_accepts_the_config(path: Path) -> None:
    zenoh.Config.from_file(str(path))


def test_the_secure_example_is_what_the_certs_command_writes(tmp_path: Path) -> None:
    """deploy/secure/ never drifts from the access rules in groundstation/secure.py."""
    import json

    from groundstation.secure import write_secure_profile

    made = write_secure_profile(
        tmp_path,
        Path("deploy/secure/certs"),
        mission="fig5",
        drone="d1",
        beacons=[f"b{i:02d}" for i in range(1, 11)],
        endpoint="tls/192.168.1.10:7447",
    )
    for path in made:
        example = DEPLOY / "secure" / path.name
        assert json.loads(example.read_text()) == json.loads(path.read_text()), example.name


@pytest.mark.parametrize(
    "path",
    [p for p in CONFIGS if p.parent.name != "a-local"],
    ids=lambda p: f"{p.parent.name}/{p.name}",
)
def test_field_configs_carry_the_lossy_link_profile(path: Path) -> None:
    """Every device of topologies (b), (c) and secure: the lease and the bounded wait on a
    full queue of shared.session.LOSSY_LINK (what the relay uses without a file)."""
    from shared.session import LOSSY_LINK

    config = zenoh.Config.from_file(str(path))
    for key, value in LOSSY_LINK.items():
        assert json.loads(config.get_json(key)) == value, key
