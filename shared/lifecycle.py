"""How a program of a mission stops: on SIGINT/SIGTERM, and when its launcher is gone.

``stop_on_signals(stop)`` turns SIGINT and SIGTERM into ``stop.set()`` so the program's
loops end at their next wait and its resources close in order (a Zenoh session that is
not closed can keep the process from exiting, and Ctrl-C then hangs too).

``Workers`` runs a process's long-lived threads so that one that dies stops the process
(non-zero exit) instead of leaving it running without it.

``ClosedOnExit``: ``with thing:`` closes ``thing`` however the block ends.

``die_with_parent(pid)`` asks Linux to send SIGTERM to this process when the launcher
that started it dies (even by SIGKILL), so a mission never leaves orphans behind.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import faulthandler
import io
import logging
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from types import FrameType
from typing import Self

_PR_SET_PDEATHSIG = 1


class ClosedOnExit:
    """``with thing:`` returns ``thing`` and calls its ``close()`` however the block ends."""

    def close(self) -> None:
        raise NotImplementedError

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


_STOP_SIGNALS = frozenset({signal.SIGINT, signal.SIGTERM})
_QUIT = signal.SIGUSR2
"""Sent to the signal thread alone, to end it when the block ends."""


@contextmanager
def stop_on_signals(stop: threading.Event) -> Iterator[threading.Event]:
    """Within the block, SIGINT and SIGTERM set ``stop`` instead of raising.

    The signals are blocked in the calling (main) thread, so every thread started inside
    the block (Zenoh's among them) blocks them too, and one thread takes them with
    ``sigwait`` and sets ``stop``. (A Python-level handler would not do: it runs only in
    the main thread, between bytecodes; when the kernel hands the signal to another
    thread, a main thread blocked in ``stop.wait()`` never runs it; and a handler that
    calls ``stop.set()`` can deadlock on the event's own lock.) Threads started before
    the block may still take a signal: the Python-level handler then only forwards it
    to the signal thread; for that, the main thread must not block for long without
    a timeout. When the block ends, signals still pending are taken (they set ``stop``)
    and the mask is restored: a signal after that has its usual effect.
    """
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return
    watched = set(_STOP_SIGNALS | {_QUIT})
    old_mask = signal.pthread_sigmask(signal.SIG_BLOCK, watched)

    def take_signals() -> None:
        while True:
            received = signal.sigwait(watched)
            if received == _QUIT:
                return
            stop.set()

    taker = threading.Thread(target=take_signals, name="signals", daemon=True)
    taker.start()
    taker_id = taker.ident
    assert taker_id is not None

    def forward(signum: int, frame: FrameType | None) -> None:
        # A thread started before the block (numpy's, say) may still take the signal;
        # Python then runs this in the main thread: hand it to the taker (no locks).
        signal.pthread_kill(taker_id, signal.SIGTERM)

    previous = {sig: signal.signal(sig, forward) for sig in _STOP_SIGNALS}
    # ``kill -USR1 <pid>`` prints every thread's stack on stderr (a stuck process's log);
    # not possible when stderr is no real file (captured in a test).
    with contextlib.suppress(io.UnsupportedOperation, ValueError):
        faulthandler.register(signal.SIGUSR1, all_threads=True)
    try:
        yield stop
    finally:
        signal.pthread_kill(taker_id, _QUIT)
        taker.join(1.0)
        for sig, old in previous.items():
            signal.signal(sig, old)
        # Signals that came in meanwhile are taken here, not by their default action.
        while signal.sigtimedwait(watched, 0) is not None:
            stop.set()
        signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)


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


class Workers:
    """The long-lived threads of a process, none allowed to die unnoticed.

    Each worker runs a loop that survives a bad message by itself (decoders are total,
    and each loop drops and counts what it cannot use). A worker that still raises is
    logged as dead with its traceback, ``failure`` names it, and ``stop`` is set: the
    process ends and exits non-zero instead of limping on without it (a drone whose
    command thread is gone cannot be landed).
    """

    def __init__(self, stop: threading.Event, logger: logging.Logger) -> None:
        self.stop = stop
        self._logger = logger
        self._threads: list[threading.Thread] = []
        self.failure: str | None = None

    def start(self, name: str, target: Callable[..., object], *args: object) -> None:
        def guarded() -> None:
            try:
                target(*args)
            except BaseException as exc:  # reported, then the process ends
                self.failure = f"thread {name} died: {type(exc).__name__}: {exc}"
                self._logger.critical(self.failure, exc_info=exc)
                self.stop.set()

        thread = threading.Thread(target=guarded, name=name)
        thread.start()
        self._threads.append(thread)

    def join(self) -> None:
        """Wait for every worker (their loops end when their channels close)."""
        for thread in self._threads:
            thread.join()
        self._threads = []
