"""How a program of a mission stops: on SIGINT/SIGTERM, and when its launcher is gone.

``stop_on_signals(stop)`` turns SIGINT and SIGTERM into ``stop.set()`` so the program's
loops end at their next wait and its resources close in order (a Zenoh session that is
not closed can keep the process from exiting: FIELD-NOTES.md).

``die_with_parent(pid)`` asks Linux to send SIGTERM to this process when the launcher
that started it dies (even by SIGKILL), so a mission never leaves orphans behind.
"""

from __future__ import annotations

import argparse
import ctypes
import os
import signal
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType

_PR_SET_PDEATHSIG = 1


@contextmanager
def stop_on_signals(stop: threading.Event) -> Iterator[threading.Event]:
    """Within the block, SIGINT and SIGTERM set ``stop`` instead of raising."""
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return

    def handler(signum: int, frame: FrameType | None) -> None:
        stop.set()

    previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield stop
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def die_with_parent(parent_pid: int | None) -> None:
    """Get SIGTERM when ``parent_pid`` (our parent) exits; exit now if it already has.

    Linux only (``prctl(PR_SET_PDEATHSIG)``); elsewhere only the immediate check is made.
    """
    if parent_pid is None:
        return
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
    if os.getppid() != parent_pid:
        # The parent died before the request above took effect.
        os.kill(os.getpid(), signal.SIGTERM)


def add_lifecycle_arguments(parser: argparse.ArgumentParser) -> None:
    """``--parent-pid PID``: stop when that process (the launcher) dies."""
    parser.add_argument(
        "--parent-pid",
        type=int,
        default=None,
        metavar="PID",
        help="stop (SIGTERM) when this process, the launcher, exits",
    )
