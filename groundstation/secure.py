"""The ``secure`` profile: certificates (``python -m groundstation certs DIR``) and the
Zenoh configurations of a TLS + mutual-TLS router with access control.

:func:`make_certs` runs ``openssl`` (a subprocess; no Python dependency): one CA, and
one key + certificate per device whose common name is ``<role>-<id>`` (``groundstation-gs``,
``drone-d1``, ``beacon-b01``…); every certificate carries ``subjectAltName=IP:<host>``
so that it may also serve a TLS endpoint on that address.

:func:`router_config` / :func:`client_config` build the JSON5 (as dicts) of the router
(on the ground station, or the drone as relay) and of each device connecting to it.
The router's access control is :func:`groundstation.acl.access_control`.

The router runs on the ground station (topology b; its listen certificate is the ground
station's) or, with ``relay=True``, on the drone device (topology c; the drone's). In (c)
the router is its own process, ``python -m drone.relay``, beside the flight program, which
connects to it like every other device: a router's access control binds its remote
sessions, not its own, so the flight program must not be the router for the access rules
to bind it.

Zenoh drops a denied message silently (no error, no log), so nothing denied reaches the
drone; a connection without a certificate of the CA fails at the TLS handshake.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from groundstation.acl import GROUNDSTATION, Device, access_control, devices
from shared.errors import RangecoverError
from shared.session import LOSSY_LINK, RECONNECT_RETRY

DEFAULT_ENDPOINT = "tls/127.0.0.1:7447"
DAYS = 3650


class CertError(RangecoverError):
    def __init__(self, what: str, reason: str) -> None:
        super().__init__(f"certs: {what}: {reason}")


def _openssl(args: Sequence[str], cwd: Path) -> None:
    exe = shutil.which("openssl")
    if exe is None:
        raise CertError("openssl", "not found on PATH")
    done = subprocess.run(
        [exe, *args], cwd=cwd, capture_output=True, text=True, check=False, timeout=60
    )
    if done.returncode != 0:
        raise CertError(" ".join(args[:2]), done.stderr.strip() or f"exit {done.returncode}")


def make_certs(out: Path, names: Sequence[Device], *, host: str = "127.0.0.1") -> Path:
    """A CA (``ca.pem``, ``ca.key``) and ``<cn>.pem`` / ``<cn>.key`` per device in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    if not (out / "ca.pem").exists():
        _openssl(
            [
                "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", str(DAYS),
                "-keyout", "ca.key", "-out", "ca.pem", "-subj", "/CN=rangecover-ca",
            ],
            out,
        )  # fmt: skip
    ext = out / "san.ext"
    ext.write_text(
        f"subjectAltName=IP:{host}\nbasicConstraints=CA:FALSE\n"
        "keyUsage=digitalSignature,keyEncipherment\nextendedKeyUsage=serverAuth,clientAuth\n",
        encoding="utf-8",
    )
    for device in names:
        cn = device.cn
        _openssl(
            [
                "req", "-newkey", "rsa:2048", "-nodes", "-keyout", f"{cn}.key",
                "-out", f"{cn}.csr", "-subj", f"/CN={cn}",
            ],
            out,
        )  # fmt: skip
        _openssl(
            [
                "x509", "-req", "-in", f"{cn}.csr", "-CA", "ca.pem", "-CAkey", "ca.key",
                "-CAcreateserial", "-days", str(DAYS), "-out", f"{cn}.pem",
                "-extfile", "san.ext",
            ],
            out,
        )  # fmt: skip
        (out / f"{cn}.csr").unlink()
    return out


def _tls(certs: Path, cn: str, *, listen: bool) -> dict[str, Any]:
    tls: dict[str, Any] = {
        "root_ca_certificate": str(certs / "ca.pem"),
        "enable_mtls": True,
        "connect_private_key": str(certs / f"{cn}.key"),
        "connect_certificate": str(certs / f"{cn}.pem"),
    }
    if listen:
        tls["listen_private_key"] = str(certs / f"{cn}.key")
        tls["listen_certificate"] = str(certs / f"{cn}.pem")
    return tls


def _link(tls: dict[str, Any]) -> dict[str, Any]:
    """``transport/link`` of a secure configuration: its TLS and the lossy-link profile."""
    return {"tls": tls, **_nested(LOSSY_LINK)["transport"]["link"]}


def _nested(settings: Mapping[str, object]) -> dict[str, Any]:
    """``{"a/b/c": v}`` as ``{"a": {"b": {"c": v}}}``: the shape of a Zenoh config file."""
    out: dict[str, Any] = {}
    for key, value in settings.items():
        *parents, leaf = key.split("/")
        node = out
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    return out


def router_config(
    certs: Path,
    *,
    mission: str,
    drone: str,
    beacons: Sequence[str],
    listen: str = DEFAULT_ENDPOINT,
    relay: bool = False,
) -> dict[str, Any]:
    """The router's configuration: TLS + mTLS on ``listen`` and the access control; its
    certificate is the ground station's, or the drone's when it is the ``relay``."""
    cn = (Device("drone", drone) if relay else Device("groundstation", GROUNDSTATION)).cn
    return {
        "mode": "router",
        "listen": {"endpoints": [listen]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {"link": _link(_tls(certs, cn, listen=True))},
        "access_control": access_control(mission, drone, beacons),
    }


def client_config(certs: Path, device: Device, connect: str) -> dict[str, Any]:
    """A device's configuration: a client of the router over TLS with its certificate."""
    return {
        "mode": "client",
        "connect": {"endpoints": [connect], "retry": RECONNECT_RETRY},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {"link": _link(_tls(certs, device.cn, listen=False))},
    }


def write_secure_profile(
    out: Path,
    certs: Path,
    *,
    mission: str,
    drone: str,
    beacons: Sequence[str],
    endpoint: str = DEFAULT_ENDPOINT,
    relay: bool = False,
) -> list[Path]:
    """``router.json5`` and ``<cn>.json5`` per device in ``out`` (JSON is JSON5)."""
    out.mkdir(parents=True, exist_ok=True)
    configs = {
        "router": router_config(
            certs, mission=mission, drone=drone, beacons=beacons, listen=endpoint, relay=relay
        )
    }
    configs |= {d.cn: client_config(certs, d, endpoint) for d in devices(drone, beacons)}
    for name, config in configs.items():
        (out / f"{name}.json5").write_text(json.dumps(config, indent=2) + "\n", encoding="utf-8")
    return [out / f"{name}.json5" for name in configs]


def run_certs(
    out: Path,
    *,
    mission: str,
    drone: str,
    beacons: Sequence[str],
    endpoint: str,
    relay: bool = False,
) -> int:
    """``groundstation certs``: certificates in ``out`` and the configs in ``out/zenoh``.

    ``out`` gets a ``.gitignore`` of ``*`` (git never adds the private keys), and a
    warning is printed when ``out`` is inside a git work tree."""
    names = devices(drone, beacons)
    make_certs(out, names, host=_host_of(endpoint))
    keep_out_of_git(out)
    for path in write_secure_profile(
        out / "zenoh",
        out.resolve(),
        mission=mission,
        drone=drone,
        beacons=beacons,
        endpoint=endpoint,
        relay=relay,
    ):
        print(path)
    return 0


GITIGNORE = "# private keys: never commit (written by groundstation certs)\n*\n"


def keep_out_of_git(out: Path) -> Path | None:
    """Write ``out/.gitignore`` (``*``); the git work tree ``out`` is in, if any (warned
    on stderr)."""
    (out / ".gitignore").write_text(GITIGNORE, encoding="utf-8")
    tree = git_work_tree(out)
    if tree is not None:
        print(
            f"certs: warning: {out} is inside the git work tree {tree}; its private keys"
            f" (*.key) are ignored by {out / '.gitignore'}, but keep them off shared disks"
            " and out of backups of the repository",
            file=sys.stderr,
        )
    return tree


def git_work_tree(path: Path) -> Path | None:
    """The nearest folder at or above ``path`` that holds ``.git`` (a work tree)."""
    for folder in (path.resolve(), *path.resolve().parents):
        if (folder / ".git").exists():
            return folder
    return None


def _host_of(endpoint: str) -> str:
    # tls/<host>:<port>
    rest = endpoint.split("/", 1)[-1]
    return rest.rsplit(":", 1)[0]
