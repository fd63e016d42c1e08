"""The child processes of a local mission: started, watched and always stopped.

Each child is ``sys.executable -m <program> …`` in a process group of its own (so a
Ctrl-C in the terminal reaches only the launcher, which then stops the children in
order), with its output in a log file, and ``--parent-pid`` so that it stops by itself
if the launcher dies without cleaning up. :meth:`Child.stop` sends SIGINT, waits, and
escalates to SIGTERM and then SIGKILL of the whole group.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO


@dataclass
class Child:
    name: str
    argv: list[str]
    log_path: Path
    process: subprocess.Popen[bytes]
    _log: IO[bytes] | None = field(default=None, repr=False)

    @classmethod
    def start(cls, name: str, module: str, args: Sequence[str], log_path: Path) -> Child:
        argv = [sys.executable, "-m", module, *args, "--parent-pid", str(os.getpid())]
        log = open(log_path, "wb")  # noqa: SIM115 - closed in stop()
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        try:
            process = subprocess.Popen(
                argv,
                stdin=subprocess.DEVNULL,
                stdout=log,
                stderr=subprocess.STDOUT,
                start_new_session=True,
                env=env,
            )
        except OSError:
            log.close()
            raise
        return cls(name, argv, log_path, process, log)

    @property
    def pid(self) -> int:
        return self.process.pid

    def exited(self) -> int | None:
        """The exit code if the child has ended, else None."""
        return self.process.poll()

    def signal_group(self, sig: signal.Signals) -> None:
        """Signal the child's process group, unless the child has been reaped (then its
        id may belong to someone else)."""
        if self.process.returncode is not None:
            return
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.process.pid, sig)

    def stop(self, timeout_s: float = 5.0, *, interrupted: bool = False) -> int:
        """SIGINT (unless ``interrupted``: already sent), then SIGTERM, then SIGKILL of
        the group; the exit code."""
        code: int | None = self.process.poll()
        if code is None:
            for sig, wait_s in (
                (signal.SIGINT, timeout_s),
                (signal.SIGTERM, 2.0),
                (signal.SIGKILL, 5.0),
            ):
                if not (interrupted and sig == signal.SIGINT):
                    self.signal_group(sig)
                try:
                    code = self.process.wait(wait_s)
                    break
                except subprocess.TimeoutExpired:
                    continue
        if code is None:
            code = self.process.wait()
        if self._log is not None:
            self._log.close()
            self._log = None
        return code

    def log_tail(self, lines: int = 15) -> str:
        try:
            text = self.log_path.read_text(encoding="utf-8", errors="replace")
        except OSError:
            return ""
        return "\n".join(text.splitlines()[-lines:])


def stop_all(children: Sequence[Child], timeout_s: float = 5.0) -> dict[str, int]:
    """Stop every child: signal them all first, then wait for each (escalating)."""
    for child in children:
        if child.exited() is None:
            child.signal_group(signal.SIGINT)
    deadline = time.monotonic() + timeout_s
    codes: dict[str, int] = {}
    for child in children:
        remaining = max(0.1, deadline - time.monotonic())
        codes[child.name] = child.stop(remaining, interrupted=True)
    return codes
