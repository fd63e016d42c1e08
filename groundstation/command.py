"""Sending a command to a drone's ``cmd`` queryable and reading its reply."""

from __future__ import annotations

import zenoh

from shared.errors import MessageError, RangecoverError
from shared.keys import drone_cmd
from shared.messages import Command, CommandReply, decode, encode


class CommandError(RangecoverError):
    """A command got no usable reply."""

    def __init__(self, command: str, key: str, reason: str) -> None:
        self.command = command
        super().__init__(f"command {command!r} to {key}: {reason}")


def send_command(
    session: zenoh.Session, mission: str, drone: str, name: str, timeout_s: float = 5.0
) -> CommandReply:
    """Send ``name`` to the drone; its :class:`CommandReply` (``ok`` false if refused).

    Raises :class:`CommandError` when no drone answers within ``timeout_s`` or the
    answer is not a CommandReply.
    """
    key = drone_cmd(mission, drone)
    replies = session.get(key, payload=encode(Command(command=name)), timeout=timeout_s)
    for reply in replies:
        ok = reply.ok
        payload = ok.payload if ok is not None else reply.err.payload if reply.err else None
        if payload is None:
            continue
        try:
            return decode(CommandReply, payload.to_bytes())
        except MessageError as exc:
            raise CommandError(name, key, f"bad reply: {exc}") from None
    raise CommandError(name, key, f"no reply within {timeout_s:g} s (is the drone up?)")
