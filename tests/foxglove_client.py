"""A minimal client of the Foxglove WebSocket protocol (``foxglove.sdk.v1``), for tests and
the bench: it connects, reads the server's ``advertise`` messages, subscribes to the
channels whose schema or topic it is asked for, and collects the message frames (binary
opcode 1: subscription id u32, log time u64, payload; little-endian)."""

from __future__ import annotations

import asyncio
import json
import re
import struct
import time
from dataclasses import dataclass, field
from typing import Any

import websockets
from websockets.typing import Subprotocol

SUBPROTOCOLS = [Subprotocol("foxglove.sdk.v1"), Subprotocol("foxglove.websocket.v1")]
MESSAGE_DATA = 0x01
ALL = "*"
"""In ``schemas``: subscribe to every channel."""


@dataclass
class Received:
    topic: str
    schema_name: str
    log_time: int
    data: bytes

    @property
    def payload(self) -> dict[str, Any]:
        value: dict[str, Any] = json.loads(self.data)
        return value


@dataclass
class Collected:
    server_info: dict[str, Any] = field(default_factory=dict)
    channels: dict[int, dict[str, Any]] = field(default_factory=dict)
    messages: list[Received] = field(default_factory=list)
    other_ops: list[dict[str, Any]] = field(default_factory=list)
    """Further server messages (status, unadvertise, …), as sent."""
    subscribed: dict[int, int] = field(default_factory=dict)
    """Subscription id -> channel id."""

    def count(self, schema_name: str) -> int:
        return sum(1 for m in self.messages if m.schema_name == schema_name)


async def _collect(
    url: str, schemas: set[str], wanted: dict[str, int], timeout_s: float
) -> Collected:
    out = Collected()
    subs: dict[int, dict[str, Any]] = {}
    deadline = time.monotonic() + timeout_s
    async with websockets.connect(url, subprotocols=SUBPROTOCOLS, max_size=None) as ws:
        assert ws.subprotocol in SUBPROTOCOLS
        while time.monotonic() < deadline:
            if all(out.count(name) >= n for name, n in wanted.items()):
                break
            try:
                frame = await asyncio.wait_for(ws.recv(), max(0.05, deadline - time.monotonic()))
            except (TimeoutError, websockets.ConnectionClosed):
                break
            if isinstance(frame, str):
                op = json.loads(frame)
                if op.get("op") == "serverInfo":
                    out.server_info = op
                elif op.get("op") == "advertise":
                    new = []
                    for channel in op["channels"]:
                        out.channels[channel["id"]] = channel
                        names = {channel["schemaName"], channel["topic"], ALL}
                        if names & schemas:
                            sub_id = len(subs) + 1
                            subs[sub_id] = channel
                            new.append({"id": sub_id, "channelId": channel["id"]})
                    if new:
                        out.subscribed.update({n["id"]: n["channelId"] for n in new})
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
                else:
                    out.other_ops.append(op)
                    await _subscribe_again(ws, op, out.subscribed)
                continue
            if frame[0] != MESSAGE_DATA:
                continue
            _op, sub_id, log_time = struct.unpack_from("<BIQ", frame)
            channel = subs[sub_id]
            received = Received(channel["topic"], channel["schemaName"], log_time, frame[13:])
            out.messages.append(received)
    return out


_UNKNOWN_CHANNEL = re.compile(r"Unknown channel ID: (\d+)")


async def _subscribe_again(ws: Any, op: dict[str, Any], subscribed: dict[int, int]) -> None:
    """foxglove-sdk 0.30.3 answered "Unknown channel ID: N" to a subscription sent at once
    after the channel's advertise in about 1 test run in 10 (a channel that was being
    added while the client connected): subscribe to it again, a little later."""
    match = _UNKNOWN_CHANNEL.search(str(op.get("message", "")))
    if op.get("op") != "status" or match is None:
        return
    channel = int(match.group(1))
    again = [{"id": sid, "channelId": cid} for sid, cid in subscribed.items() if cid == channel]
    if again:
        await asyncio.sleep(0.05)
        await ws.send(
            json.dumps({"op": "unsubscribe", "subscriptionIds": [a["id"] for a in again]})
        )
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": again}))


def collect(
    url: str, schemas: set[str], wanted: dict[str, int], timeout_s: float = 30.0
) -> Collected:
    """Subscribe to every channel whose schema name or topic is in ``schemas`` (``ALL``:
    every channel); return once ``wanted[schema]`` messages of each schema are in, at
    ``timeout_s``, or when the server closes the connection."""
    return asyncio.run(_collect(url, schemas, wanted, timeout_s))


def connect_when_up(url: str, timeout_s: float = 30.0) -> None:
    """Wait until a WebSocket handshake with ``url`` succeeds."""

    async def once() -> None:
        async with websockets.connect(url, subprotocols=SUBPROTOCOLS):
            return

    deadline = time.monotonic() + timeout_s
    while True:
        try:
            asyncio.run(once())
            return
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)


def main(argv: list[str]) -> int:
    """``python -m tests.foxglove_client URL SECONDS [SCHEMA_OR_TOPIC …]``: subscribe (to
    everything without a name) until the server closes or SECONDS pass; print "ready" once
    loaded, then the count."""
    url, seconds, names = argv[0], float(argv[1]), set(argv[2:]) or {ALL}
    print("ready", flush=True)  # imports done: what follows is the client's steady work
    connect_when_up(url, timeout_s=60)
    got = collect(url, names, {"never": 1}, timeout_s=seconds)
    print(len(got.messages), flush=True)
    return 0


if __name__ == "__main__":
    import sys

    raise SystemExit(main(sys.argv[1:]))
