"""What a recording says about itself: one ``rangecover`` metadata record and the
scenario file as an attachment.

The metadata names the mission, the scenario (file name and SHA-256), the software
(rangecover, Python, mcap and Zenoh versions), the mission clock, the flags that changed
the mission (``overrides``: a JSON object of strings), and the Zenoh mode and endpoints
the recorder was given. It never holds a secret: no configuration file content, no
``--zenoh-set`` value (only the keys set), and an endpoint keeps only its
``proto/address`` (anything after ``#`` or ``?`` — link options, certificate paths — is
cut).
"""

from __future__ import annotations

import hashlib
import json
import platform
from collections.abc import Mapping, Sequence
from importlib import metadata as importlib_metadata
from pathlib import Path

import zenoh

from groundstation.recording.reading import MISSION_METADATA
from groundstation.recording.writer import RecordingError, Sink
from shared.errors import RangecoverError
from shared.session import ZenohOptions, make_config

METADATA_NAME = MISSION_METADATA
OVERRIDES_KEY = "overrides"
"""The flags that changed the mission (``--strategy``, ``--seed``, …), one JSON object."""
SCENARIO_MEDIA_TYPE = "application/toml"


def software_version(package: str = "rangecover") -> str:
    try:
        return importlib_metadata.version(package)
    except importlib_metadata.PackageNotFoundError:
        return "unknown"


def public_endpoint(endpoint: str) -> str:
    """``tls/10.0.0.1:7447#root_ca_certificate=/k/ca.pem`` -> ``tls/10.0.0.1:7447``."""
    for mark in ("#", "?"):
        endpoint = endpoint.split(mark, 1)[0]
    return endpoint


def _join(endpoints: Sequence[str]) -> str:
    return ",".join(public_endpoint(e) for e in endpoints)


def zenoh_metadata(options: ZenohOptions) -> dict[str, str]:
    """Mode and endpoints as given on the command line or in the config file."""
    mode = options.mode
    connect: list[str] = list(options.connect)
    listen: list[str] = list(options.listen)
    if options.config_file is not None and (mode is None or not connect or not listen):
        try:
            config = make_config(options)
            mode = mode or json.loads(config.get_json("mode"))
            connect = connect or _endpoint_list(config.get_json("connect/endpoints"))
            listen = listen or _endpoint_list(config.get_json("listen/endpoints"))
        except (RangecoverError, ValueError, zenoh.ZError):
            pass  # best effort: opening the session reports a bad configuration
    return {
        "zenoh_mode": mode or "peer",
        "zenoh_connect": _join(connect),
        "zenoh_listen": _join(listen),
        "zenoh_config_file": "" if options.config_file is None else options.config_file.name,
        "zenoh_settings": ",".join(sorted(options.extra)),
    }


def _endpoint_list(text: str) -> list[str]:
    value = json.loads(text)
    if isinstance(value, list):
        return [str(v) for v in value]
    if isinstance(value, dict):  # per-mode lists: keep them all, once
        seen: list[str] = []
        for items in value.values():
            for item in items if isinstance(items, list) else []:
                if str(item) not in seen:
                    seen.append(str(item))
        return seen
    return []


def recording_metadata(
    mission: str,
    scenario: Path | None,
    zenoh: ZenohOptions | None,
    *,
    epoch_ns: int | None = None,
    time_scale: float | None = None,
    scenario_bytes: bytes | None = None,
    overrides: Mapping[str, str] | None = None,
) -> dict[str, str]:
    """The ``rangecover`` metadata record (a superset of the recorder's first one)."""
    import mcap

    data: dict[str, str] = {
        "mission": mission,
        "scenario": "" if scenario is None else str(scenario),
        "scenario_name": "" if scenario is None else scenario.name,
        "scenario_sha256": ""
        if scenario_bytes is None
        else hashlib.sha256(scenario_bytes).hexdigest(),
        "software": "rangecover",
        "software_version": software_version(),
        "python": platform.python_version(),
        "mcap_version": getattr(mcap, "__version__", software_version("mcap")),
        "zenoh_version": software_version("eclipse-zenoh"),
    }
    if epoch_ns is not None:
        data["epoch_ns"] = str(epoch_ns)
    if time_scale is not None:
        data["time_scale"] = repr(time_scale)
    if zenoh is not None:
        data.update(zenoh_metadata(zenoh))
    if overrides:
        data[OVERRIDES_KEY] = json.dumps(dict(overrides), sort_keys=True)
    return data


def read_scenario_bytes(scenario: Path) -> bytes:
    try:
        return scenario.read_bytes()
    except OSError as exc:
        raise RecordingError(scenario, f"scenario cannot be read: {exc.strerror}") from None


def write_header(
    sink: Sink,
    mission: str,
    scenario: Path | None,
    zenoh: ZenohOptions | None,
    *,
    epoch_ns: int | None = None,
    time_scale: float | None = None,
    log_time: int = 0,
    overrides: Mapping[str, str] | None = None,
) -> None:
    """Write the ``rangecover`` metadata and attach the scenario file (if any) to ``sink``.

    Call before the first message, so that every part of a split recording has them.
    """
    scenario_bytes = None if scenario is None else read_scenario_bytes(scenario)
    sink.add_metadata(
        METADATA_NAME,
        recording_metadata(
            mission,
            scenario,
            zenoh,
            epoch_ns=epoch_ns,
            time_scale=time_scale,
            scenario_bytes=scenario_bytes,
            overrides=overrides,
        ),
    )
    if scenario is not None and scenario_bytes is not None:
        sink.add_attachment(scenario.name, SCENARIO_MEDIA_TYPE, scenario_bytes, log_time)
