"""The recording served live on a Foxglove WebSocket server (the ``foxglove-sdk`` package).

:class:`LiveSink` sits between the Foxglove views and the file: every message written to
the recording — the raw topics and the ``/viz/*`` views — is also logged on a channel of
the same topic, schema (JSON Schema) and JSON encoding, at the same log time, on a
WebSocket server that Foxglove opens with "Open connection" → "Foxglove WebSocket"
(``ws://HOST:PORT``). A message is sent only to the clients subscribed to its channel;
with no client, logging it costs one call that finds no sink. The server listens on
loopback unless another host is given, and stops when the sink is finished.
"""

from __future__ import annotations

import threading
from pathlib import Path

import foxglove
from groundstation.recording.writer import (
    RecordingError,
    SchemaSource,
    Sink,
    Wrapper,
    schema_name_and_data,
)

SERVER_NAME = "rangecover"


class LiveSink(Wrapper):
    """``inner`` (the file) plus the same messages on a Foxglove WebSocket server."""

    def __init__(self, inner: Sink, port: int, host: str = "127.0.0.1") -> None:
        super().__init__(inner)
        self.host = host
        self.context = foxglove.Context()
        try:
            self.server = foxglove.start_server(
                name=SERVER_NAME, host=host, port=port, context=self.context
            )
        except RuntimeError as exc:
            raise RecordingError(
                Path(f"--live {host}:{port}"), f"cannot serve Foxglove: {exc}"
            ) from None
        self._channels: dict[str, foxglove.Channel] = {}
        self._lock = threading.Lock()
        self._stopped = False

    @property
    def port(self) -> int:
        """The server's port (the one the system picked for port 0)."""
        port: int = self.server.port
        return port

    def write(
        self,
        topic: str,
        schema_type: SchemaSource,
        payload: bytes,
        log_time: int,
        publish_time: int,
    ) -> None:
        super().write(topic, schema_type, payload, log_time, publish_time)
        channel = self._channels.get(topic) or self._channel(topic, schema_type)
        channel.log(payload, log_time=log_time)

    def _channel(self, topic: str, schema_type: SchemaSource) -> foxglove.Channel:
        with self._lock:
            channel = self._channels.get(topic)
            if channel is None:
                name, encoding, data = schema_name_and_data(schema_type)
                channel = foxglove.Channel(
                    topic,
                    schema=foxglove.Schema(name=name, encoding=encoding, data=data),
                    message_encoding="json",
                    context=self.context,
                )
                self._channels[topic] = channel
            return channel

    def finish(self) -> None:
        try:
            super().finish()
        finally:
            with self._lock:
                if not self._stopped:
                    self._stopped = True
                    self.server.stop()
