"""Zenoh session set-up shared by every program.

The flags are those of zenoh-python's examples (``common.py``): ``--zenoh-config FILE``
(Zenoh JSON5), ``--mode``, ``--connect``, ``--listen``. The local default is a peer with
multicast scouting off and explicit loopback endpoints only, so two missions on one
machine never find each other by accident: processes meet only on the endpoints they
are given.
"""

from __future__ import annotations

import argparse
import json
import re
import socket
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol, TypeVar

import zenoh

from shared.errors import RangecoverError

MODES = ("peer", "client", "router")
LOOPBACK = "127.0.0.1"
LOCAL_LISTEN = f"tcp/{LOOPBACK}:0"
"""The local default listen endpoint: loopback, any free port (no fixed port)."""


LEASE_KEY = "transport/link/tx/lease"
KEEP_ALIVE_KEY = "transport/link/tx/keep_alive"
BLOCK_WAIT_KEY = "transport/link/tx/queue/congestion_control/block/wait_before_close"
LOSSY_LINK: dict[str, object] = {LEASE_KEY: 3000, KEEP_ALIVE_KEY: 4, BLOCK_WAIT_KEY: 250_000}
"""The field profile for a lossy radio link (deploy/README.md has the measurements): a
3 s lease (Zenoh's default 10 s keeps a dead link for 10 s), and a ``BLOCK`` put that
waits at most 0.25 s (µs here; default 5 s) for a full queue before the transport to that
peer is closed — a router forwarding to a dead ground station otherwise holds up what it
forwards to everyone else, the beacons' RSSI to the drone among it."""
RECONNECT_RETRY: dict[str, float] = {
    "period_init_ms": 200,
    "period_max_ms": 500,
    "period_increase_factor": 1.5,
}
"""``connect/retry`` of a client on a lossy link (default backoff grows to 4 s)."""


_RUST_LOCATION = re.compile(r"\s+at \S+\.rs:\d+\.?\s*$")


def zenoh_reason(exc: BaseException) -> str:
    """A Zenoh error's text without the location in Zenoh's Rust sources it ends with
    (``… at /root/.cargo/…/borrowed.rs:777.``): that says nothing to a user."""
    return _RUST_LOCATION.sub("", str(exc)).rstrip()


class SessionConfigError(RangecoverError):
    """The Zenoh configuration given on the command line cannot be used."""

    def __init__(self, where: str, reason: str) -> None:
        super().__init__(f"{where}: {reason}")


class RouterUnreachable(SessionConfigError):
    """A client's session did not open because none of its routers answered: the
    configuration may be right and the link down (a cut backhaul)."""


_UNREACHABLE = "Unable to connect to any of"
"""How Zenoh's error begins when a client reaches none of its ``connect`` endpoints."""


@dataclass(frozen=True)
class ZenohOptions:
    """What a program needs to open its Zenoh session."""

    config_file: Path | None = None
    mode: str | None = None
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    extra: dict[str, object] = field(default_factory=dict)
    """Further ``key: json-value`` settings inserted after the file (tests, launcher)."""

    def to_argv(self) -> list[str]:
        """The command-line flags that rebuild these options in a child process."""
        argv: list[str] = []
        if self.config_file is not None:
            argv += ["--zenoh-config", str(self.config_file)]
        if self.mode is not None:
            argv += ["--mode", self.mode]
        for endpoint in self.connect:
            argv += ["--connect", endpoint]
        for endpoint in self.listen:
            argv += ["--listen", endpoint]
        for key, value in self.extra.items():
            argv += ["--zenoh-set", f"{key}={json.dumps(value)}"]
        return argv


def add_zenoh_arguments(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("zenoh")
    group.add_argument(
        "--zenoh-config",
        type=Path,
        default=None,
        metavar="FILE",
        help="Zenoh JSON5 configuration file",
    )
    group.add_argument("--mode", choices=MODES, default=None, help="Zenoh session mode")
    group.add_argument(
        "--connect",
        "-e",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)",
    )
    group.add_argument(
        "--listen",
        "-l",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="endpoint to listen on (repeatable)",
    )
    group.add_argument(
        "--zenoh-set",
        action="append",
        default=[],
        metavar="KEY=JSON",
        help="set one Zenoh configuration key to a JSON5 value (repeatable)",
    )


def zenoh_options_from_args(args: argparse.Namespace) -> ZenohOptions:
    extra: dict[str, object] = {}
    for item in args.zenoh_set:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise SessionConfigError("--zenoh-set", f"{item!r} is not KEY=JSON")
        try:
            extra[key] = json.loads(value)
        except json.JSONDecodeError as exc:
            raise SessionConfigError(f"--zenoh-set {key}", f"value is not JSON: {exc}") from None
    return ZenohOptions(
        config_file=args.zenoh_config,
        mode=args.mode,
        connect=tuple(args.connect),
        listen=tuple(args.listen),
        extra=extra,
    )


def make_config(options: ZenohOptions) -> zenoh.Config:
    """Build the Zenoh configuration: local defaults, then the file, then the flags."""
    if options.config_file is not None:
        try:
            config = zenoh.Config.from_file(str(options.config_file))
        except (OSError, zenoh.ZError, ValueError) as exc:
            raise SessionConfigError(
                str(options.config_file), f"not a usable Zenoh config: {zenoh_reason(exc)}"
            ) from None
    else:
        config = zenoh.Config()
        _insert(config, "mode", "peer")
        _insert(config, "scouting/multicast/enabled", False)
        if not options.listen and options.mode != "client":
            # Listen on loopback only, on a port the system picks: peers that meet
            # through a shared endpoint learn this one by gossip and link up directly.
            _insert(config, "listen/endpoints", [LOCAL_LISTEN])
    if options.mode is not None:
        _insert(config, "mode", options.mode)
    if options.connect:
        _insert(config, "connect/endpoints", list(options.connect))
    if options.listen:
        _insert(config, "listen/endpoints", list(options.listen))
    for key, value in options.extra.items():
        _insert(config, key, value)
    return config


def _insert(config: zenoh.Config, key: str, value: object) -> None:
    try:
        config.insert_json5(key, json.dumps(value))
    except (zenoh.ZError, ValueError) as exc:
        raise SessionConfigError(f"zenoh config {key}", zenoh_reason(exc)) from None


@contextmanager
def open_session(options: ZenohOptions) -> Iterator[zenoh.Session]:
    """Open a Zenoh session and always close it (an unclosed session with callback
    subscribers keeps the process from exiting, Ctrl-C included)."""
    config = make_config(options)
    try:
        session = zenoh.open(config)
    except zenoh.ZError as exc:
        reason = zenoh_reason(exc)
        kind = RouterUnreachable if reason.startswith(_UNREACHABLE) else SessionConfigError
        raise kind("zenoh", f"cannot open session: {reason}") from None
    try:
        yield session
    finally:
        session.close()


class _Declared(Protocol):
    def undeclare(self) -> None: ...


D = TypeVar("D", bound=_Declared)


@contextmanager
def undeclared(entity: D) -> Iterator[D]:
    """``entity`` (a Zenoh publisher, subscriber, queryable or liveliness token) for the
    block, undeclared when it ends: ``stack.enter_context(undeclared(declare_…(…)))``."""
    try:
        yield entity
    finally:
        entity.undeclare()


def loopback_endpoint(port: int) -> str:
    return f"tcp/{LOOPBACK}:{port}"


def free_loopback_port() -> int:
    """A TCP port on loopback that is free now (the system picks it), for a hub endpoint."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((LOOPBACK, 0))
        port: int = sock.getsockname()[1]
    return port
