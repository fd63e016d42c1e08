"""A recorded mission as it was flown: its scenario attachment and the overrides in its
``rangecover`` metadata, for ``simulate FILE.mcap`` and ``run FILE.mcap``.

The launcher hands the recorder every command-line flag that changes the mission
(``--strategy``, ``--seed``, ``--time-scale``, …) with ``--override KEY=VALUE``; they are
kept in the metadata as one JSON object under ``overrides``. The time scale is also in
the mission clock's ``time_scale`` key.
"""

from __future__ import annotations

import json
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from groundstation.recording.metadata import OVERRIDES_KEY
from groundstation.recording.reading import MAGIC, MISSION_METADATA, open_recording
from shared.errors import RangecoverError
from shared.scenario import Scenario, parse_scenario


class ReproduceError(RangecoverError):
    """A recording holds no mission that can be flown again."""

    def __init__(self, path: Path, reason: str) -> None:
        super().__init__(f"{path}: {reason}")


def is_mcap(path: Path) -> bool:
    """Whether ``path`` starts with the MCAP magic (a scenario file never does)."""
    try:
        with open(path, "rb") as f:
            return f.read(len(MAGIC)) == MAGIC
    except OSError:
        return False


def parse_override(item: str) -> tuple[str, str]:
    key, sep, value = item.partition("=")
    if not sep or not key:
        raise ReproduceError(Path("--override"), f"{item!r} is not KEY=VALUE")
    return key, value


@dataclass(frozen=True)
class RecordedMission:
    """The scenario of a recording (TOML as attached) and its recorded overrides."""

    path: Path
    scenario_name: str
    scenario_toml: bytes
    overrides: dict[str, Any]

    def scenario(self, seed: int | None = None) -> Scenario:
        """The scenario as flown; ``seed`` (given now) wins over the recorded one."""
        source = f"{self.path}:{self.scenario_name}"
        try:
            doc = tomllib.loads(self.scenario_toml.decode("utf-8"))
        except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
            raise ReproduceError(self.path, f"attached scenario unreadable: {exc}") from None
        scenario = parse_scenario(doc, source)
        seed = seed if seed is not None else self.int_override("seed")
        return scenario if seed is None else scenario.with_seed(seed)

    def str_override(self, key: str) -> str | None:
        value = self.overrides.get(key)
        return None if value is None else str(value)

    def int_override(self, key: str) -> int | None:
        value = self.overrides.get(key)
        return None if value is None else int(value)

    def float_override(self, key: str) -> float | None:
        value = self.overrides.get(key)
        return None if value is None else float(value)

    def write_scenario(self, folder: Path) -> Path:
        """The attached scenario as a file in ``folder`` (for the mission's processes)."""
        folder.mkdir(parents=True, exist_ok=True)
        target = folder / Path(self.scenario_name).name
        target.write_bytes(self.scenario_toml)
        return target


def recorded_mission(path: Path) -> RecordedMission:
    """Read the scenario attachment and overrides of ``path``; ReproduceError without."""
    recording = open_recording(path)
    meta = recording.metadata.get(MISSION_METADATA, {})
    attached = next(
        (a for a in recording.attachments if a.name.endswith(".toml")),
        None,
    )
    if attached is None:
        raise ReproduceError(path, "has no scenario attachment: it cannot be flown again")
    overrides: dict[str, Any] = {}
    if meta.get(OVERRIDES_KEY):
        try:
            loaded = json.loads(meta[OVERRIDES_KEY])
        except json.JSONDecodeError as exc:
            raise ReproduceError(path, f"metadata overrides are not JSON: {exc}") from None
        if isinstance(loaded, dict):
            overrides = loaded
    if "time_scale" not in overrides and meta.get("time_scale"):
        overrides["time_scale"] = float(meta["time_scale"])
    return RecordedMission(path, attached.name, attached.data, overrides)
