"""Every example configuration in deploy/ is one Zenoh accepts (its keys are strict)."""

from __future__ import annotations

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
