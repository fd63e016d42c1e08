"""Turn a Bluetooth scanner's output into the beacon's RSSI lines.

``python -m beacon.scanners FORMAT --beacon ADDRESS=ID …`` reads the scanner's text on
standard input and prints one ``<id> <rssi_dbm>`` line per reading of a known address
(flushed at once), for ``python -m beacon --rssi-from -``::

    sudo btmon | python -m beacon.scanners btmon --beacon 6C:5D:8E:1A:2B:3C=b01 \\
        | python -m beacon --scenario mission.toml --ids b01 --rssi-from - …

Formats: ``btmon`` (BlueZ's monitor: an ``Address:`` line, then the report's ``RSSI: -67
dBm`` line; legacy and extended advertising reports) and ``bluetoothctl`` (``[CHG]
Device 6C:5D:8E:1A:2B:3C RSSI: -67``, also ``RSSI: 0xffffffbd (-67)``). With
``--stamp-offset S`` each btmon line also gets a stamp: ``S`` plus the seconds since the
first report (btmon's own clock at the end of each ``HCI Event`` line), so a recorded
capture replays at its own pace. Addresses not given with ``--beacon`` are skipped and
counted on standard error at the end.
"""

from __future__ import annotations

import argparse
import re
import sys
from collections import Counter
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field

from shared.cli import run_main
from shared.errors import RangecoverError
from shared.exits import EXIT_OK
from shared.keys import check_name

_ADDRESS = r"([0-9A-Fa-f]{2}(?::[0-9A-Fa-f]{2}){5})"
_BTMON_EVENT = re.compile(r"^> HCI Event: .*?(\d+\.\d+)\s*$")
_BTMON_ADDRESS = re.compile(rf"^\s+Address: {_ADDRESS}")
_BTMON_RSSI = re.compile(r"^\s+RSSI: (-?\d+) dBm")
_CTL_RSSI = re.compile(rf"Device {_ADDRESS} RSSI: (?:0x[0-9a-fA-F]+ \()?(-?\d+)\)?\s*$")


class ScannerArgumentError(RangecoverError):
    def __init__(self, what: str, reason: str) -> None:
        super().__init__(f"{what}: {reason}")


@dataclass(frozen=True)
class ScanReading:
    address: str
    """Upper case, ``AA:BB:CC:DD:EE:FF``."""
    rssi_dbm: int
    time_s: float | None = None
    """The scanner's own clock, if its output has one (btmon)."""


@dataclass
class BtmonParser:
    """btmon's text, line by line: a report's address, then its RSSI."""

    _address: str | None = None
    _time: float | None = None

    def feed(self, line: str) -> ScanReading | None:
        if (event := _BTMON_EVENT.match(line)) is not None:
            self._address, self._time = None, float(event.group(1))
        elif (address := _BTMON_ADDRESS.match(line)) is not None:
            self._address = address.group(1).upper()
        elif (rssi := _BTMON_RSSI.match(line)) is not None and self._address is not None:
            reading = ScanReading(self._address, int(rssi.group(1)), self._time)
            self._address = None
            return reading
        return None


@dataclass
class BluetoothctlParser:
    """bluetoothctl's ``[CHG] Device … RSSI: …`` lines."""

    def feed(self, line: str) -> ScanReading | None:
        match = _CTL_RSSI.search(line)
        if match is None:
            return None
        return ScanReading(match.group(1).upper(), int(match.group(2)))


PARSERS = {"btmon": BtmonParser, "bluetoothctl": BluetoothctlParser}


@dataclass
class LineWriter:
    """Readings of known addresses as the beacon's lines; others counted."""

    beacons: dict[str, str]
    """Address (upper case) -> beacon id."""
    stamp_offset_s: float | None = None
    skipped: Counter[str] = field(default_factory=Counter)
    _first: float | None = None

    def line(self, reading: ScanReading) -> str | None:
        ident = self.beacons.get(reading.address)
        if ident is None:
            self.skipped[reading.address] += 1
            return None
        if self.stamp_offset_s is None or reading.time_s is None:
            return f"{ident} {reading.rssi_dbm}"
        if self._first is None:
            self._first = reading.time_s
        stamp = self.stamp_offset_s + (reading.time_s - self._first)
        return f"{ident} {reading.rssi_dbm} {stamp:.6f}"


def convert(fmt: str, lines: Iterable[str], writer: LineWriter) -> Iterator[str]:
    """The beacon's lines for the scanner output ``lines`` in format ``fmt``."""
    parser = PARSERS[fmt]()
    for text in lines:
        reading = parser.feed(text.rstrip("\n"))
        if reading is not None and (out := writer.line(reading)) is not None:
            yield out


def parse_beacons(items: Sequence[str]) -> dict[str, str]:
    beacons: dict[str, str] = {}
    for item in items:
        address, sep, ident = item.partition("=")
        if not sep or re.fullmatch(_ADDRESS, address) is None:
            raise ScannerArgumentError(f"--beacon {item}", "is not ADDRESS=ID")
        beacons[address.upper()] = check_name("beacon", ident)
    if not beacons:
        raise ScannerArgumentError("--beacon", "give at least one ADDRESS=ID")
    return beacons


def _run(args: argparse.Namespace) -> int:
    writer = LineWriter(parse_beacons(args.beacon), args.stamp_offset)
    for out in convert(args.format, sys.stdin, writer):
        print(out, flush=True)
    if writer.skipped:
        print(f"scanners: skipped unknown addresses {dict(writer.skipped)}", file=sys.stderr)
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m beacon.scanners",
        description="Read a Bluetooth scanner's output on standard input and print the"
        " beacon's RSSI lines ('<id> <rssi_dbm>') for python -m beacon --rssi-from -.",
    )
    parser.add_argument("format", choices=sorted(PARSERS), help="the scanner's output format")
    parser.add_argument(
        "--beacon",
        action="append",
        default=[],
        metavar="ADDRESS=ID",
        help="a beacon's Bluetooth address and id, e.g. 6C:5D:8E:1A:2B:3C=b01 (repeatable)",
    )
    parser.add_argument(
        "--stamp-offset",
        type=float,
        default=None,
        metavar="S",
        help="btmon: stamp each line S + seconds since the first report (mission time)",
    )
    parser.set_defaults(func=_run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    return run_main("scanners", build_parser(), argv)


if __name__ == "__main__":
    sys.exit(main())
