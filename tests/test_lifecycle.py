"""Stopping on signals without deadlock, and the parent-death request."""

from __future__ import annotations

import logging
import os
import signal
import subprocess
import sys
import threading

import pytest

from shared.lifecycle import Workers, stop_on_signals

pytestmark = pytest.mark.timeout(30)


BURST = """
import os, signal, sys, threading
from shared.lifecycle import Workers, stop_on_signals
stop = threading.Event()
with stop_on_signals(stop):
    for _ in range(200):  # each signal may land while the main thread is in wait()
        os.kill(os.getpid(), signal.SIGINT)
        stop.wait(0.0005)
    if not stop.wait(5):
        sys.exit(3)
    os.kill(os.getpid(), signal.SIGTERM)
sys.exit(4 if signal.SIGINT in signal.pthread_sigmask(signal.SIG_BLOCK, set()) else 0)
"""


def test_signals_set_stop_even_when_they_arrive_in_bursts_during_waits() -> None:
    # In a fresh interpreter, as the programs use it: a process-directed signal can then
    # only go to the signal thread. (In pytest's own process, threads of earlier tests
    # may take a signal late, after the block restored Python's SIGINT handler.)
    done = subprocess.run([sys.executable, "-c", BURST], timeout=20, check=False)
    assert done.returncode == 0


def test_outside_the_main_thread_nothing_is_installed() -> None:
    seen = []

    def body() -> None:
        stop = threading.Event()
        with stop_on_signals(stop) as same:
            seen.append(same is stop)

    thread = threading.Thread(target=body)
    thread.start()
    thread.join()
    assert seen == [True]


def test_a_child_whose_parent_is_gone_stops_at_once() -> None:
    code = (
        "import threading, sys; from shared.lifecycle import die_with_parent, stop_on_signals\n"
        "stop = threading.Event()\n"
        "with stop_on_signals(stop):\n"
        "    die_with_parent(1)  # not our parent: as if it had died already\n"
        "    sys.exit(0 if stop.wait(10) else 3)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], timeout=20, check=False)
    assert done.returncode == 0


PDEATHSIG_AFTER = """
import ctypes, sys
from shared.lifecycle import die_with_parent
die_with_parent(None if sys.argv[1] == "none" else int(sys.argv[1]))
sig = ctypes.c_int(-1)
ctypes.CDLL(None).prctl(2, ctypes.byref(sig), 0, 0, 0)  # PR_GET_PDEATHSIG
print(sig.value)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="prctl is Linux only")
def test_no_parent_pid_is_a_no_op() -> None:
    def death_signal(arg: str) -> int:
        done = subprocess.run(
            [sys.executable, "-c", PDEATHSIG_AFTER, arg],
            capture_output=True,
            text=True,
            check=True,
            timeout=30,
        )
        return int(done.stdout)

    assert death_signal("none") == 0
    # Control: with our pid as the parent, the child does ask for SIGTERM.
    assert death_signal(str(os.getpid())) == int(signal.SIGTERM)


def test_a_worker_that_dies_is_named_and_stops_the_process(
    caplog: pytest.LogCaptureFixture,
) -> None:
    stop = threading.Event()
    workers = Workers(stop, logging.getLogger("rangecover.test"))
    survivor_ran = threading.Event()

    def dies() -> None:
        raise RecursionError("maximum recursion depth exceeded")

    workers.start("lives", lambda: survivor_ran.set() or stop.wait(10))
    workers.start("dies", dies)
    assert stop.wait(5)
    workers.join()
    assert survivor_ran.is_set()
    assert workers.failure == "thread dies died: RecursionError: maximum recursion depth exceeded"
    assert "thread dies died" in caplog.text


def test_workers_that_end_normally_leave_no_failure() -> None:
    stop = threading.Event()
    workers = Workers(stop, logging.getLogger("rangecover.test"))
    workers.start("quick", lambda: None)
    workers.join()
    assert workers.failure is None and not stop.is_set()
