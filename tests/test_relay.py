"""``python -m drone.relay``: a real router process that two client sessions talk through,
stopped cleanly by SIGTERM; a bad configuration is one clear line and exit 2."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import zenoh

from shared.session import (
    ZenohOptions,
    free_loopback_port,
    loopback_endpoint,
    make_config,
    open_session,
)
from tests.mission_harness import ROOT, run_module, wait_for

pytestmark = pytest.mark.timeout(60)


def test_two_clients_talk_through_the_relay_and_it_stops_on_sigterm() -> None:
    endpoint = loopback_endpoint(free_loopback_port())
    relay = subprocess.Popen(
        [sys.executable, "-m", "drone.relay", "--listen", endpoint],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    try:
        client = ZenohOptions(mode="client", connect=(endpoint,))

        def connected() -> zenoh.Session | None:
            try:
                return zenoh.open(make_config(client))
            except zenoh.ZError:
                return None

        first = wait_for("the relay listening", connected, 20, every_s=0.2)
        heard: list[bytes] = []
        try:
            with open_session(client) as second:
                sub = first.declare_subscriber(
                    "relay/test", lambda s: heard.append(s.payload.to_bytes())
                )
                time.sleep(0.3)
                second.put("relay/test", b"through the relay")
                wait_for("the sample through the relay", lambda: heard, 5)
                sub.undeclare()
        finally:
            first.close()
        assert heard == [b"through the relay"]
        relay.send_signal(signal.SIGTERM)
        _, err = relay.communicate(timeout=10)
    finally:
        if relay.poll() is None:
            relay.kill()
            relay.communicate()
    assert relay.returncode == 0, err.decode()
    assert b"relay stopping" in err


def test_a_bad_config_file_is_one_line_and_exit_2(tmp_path: Path) -> None:
    bad = tmp_path / "router.json5"
    bad.write_text("{ mode: 'router', listen: { endpoints: 7 } }", encoding="utf-8")
    done = run_module("drone.relay", "--zenoh-config", str(bad), timeout_s=30)
    assert done.returncode == 2
    assert done.stderr.startswith(f"relay: error: {bad}"), done.stderr


def test_without_a_file_the_relay_is_a_router_with_the_lossy_link_profile() -> None:
    from drone.relay import relay_options
    from shared.session import BLOCK_WAIT_KEY, LEASE_KEY, LOSSY_LINK

    options = relay_options(ZenohOptions(listen=("tcp/127.0.0.1:0",), extra={LEASE_KEY: 9000}))
    assert options.mode == "router"
    assert options.extra[BLOCK_WAIT_KEY] == LOSSY_LINK[BLOCK_WAIT_KEY]
    assert options.extra[LEASE_KEY] == 9000, "a --zenoh-set wins over the profile"
    with_file = ZenohOptions(config_file=Path("router.json5"))
    assert relay_options(with_file) == with_file, "a file is taken as it is"
