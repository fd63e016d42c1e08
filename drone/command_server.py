"""The drone's commands: a queryable on ``drone/<id>/cmd`` whose queries a command thread
of the drone (drone.node) answers at once, also before the mission epoch.

``start``, ``hold``, ``resume``, ``land``, ``abort`` come as a JSON
:class:`~shared.messages.Command` payload, or as the selector parameter (``…/cmd?hold``
or ``…/cmd?command=hold``). The reply is a :class:`~shared.messages.CommandReply` with
the resulting mode; a refused or unknown command is an error reply (``reply_err``) whose
CommandReply names the known ones.
"""

from __future__ import annotations

import threading
from collections import Counter
from typing import Any

import zenoh

from drone.core import COMMANDS, DroneCore
from shared.errors import MessageError
from shared.messages import Command, CommandReply, decode, encode


class CommandServer:
    """Hands each command to ``core`` under ``core_lock`` (the lock the drone's control
    tick holds while it steps the core) and replies with what the core made of it."""

    def __init__(self, core: DroneCore, core_lock: threading.Lock) -> None:
        self.core = core
        self.core_lock = core_lock
        self.dropped: Counter[str] = Counter()
        """Commands refused (``cmd/decode``, ``cmd/refused``, ``cmd/reply``); written by the
        command thread under the core lock."""

    def serve(self, handler: Any) -> None:
        """The command thread: answer the queries in ``handler`` until the queryable is
        undeclared."""
        while True:
            try:
                query = handler.recv()
            except zenoh.ZError:
                return
            with query:
                try:
                    name, problem = command_name(query)
                except zenoh.ZError as exc:  # a selector Zenoh cannot parse
                    name, problem = None, f"unreadable query: {exc}"
                if name is None:
                    with self.core_lock:
                        mode = self.core.mode
                        self.dropped["cmd/decode"] += 1
                    known = ", ".join(COMMANDS)
                    reply = CommandReply(
                        ok=False, mode=str(mode), error=f"{problem}; known: {known}"
                    )
                else:
                    with self.core_lock:
                        ok, mode, error = self.core.command(name)
                        if not ok:
                            self.dropped["cmd/refused"] += 1
                    reply = CommandReply(ok=ok, mode=str(mode), error=error)
                try:
                    if reply.ok:
                        query.reply(query.key_expr, encode(reply))
                    else:
                        query.reply_err(encode(reply))
                except zenoh.ZError:  # the querier is gone: nothing to answer
                    with self.core_lock:
                        self.dropped["cmd/reply"] += 1


def command_name(query: zenoh.Query) -> tuple[str | None, str]:
    """The command a query asks for, or (None, what is wrong)."""
    payload = query.payload
    if payload is not None and len(payload) > 0:
        try:
            return decode(Command, payload.to_bytes()).command, ""
        except MessageError as exc:
            return None, str(exc)
    parameters = query.parameters
    named = parameters.get("command")
    if named:
        return named, ""
    keys = [k for k, v in list(parameters.__iter__()) if not v]
    if len(keys) == 1:
        return keys[0], ""
    return None, "no command given (payload Command JSON or selector ?NAME)"
