"""The scenario of a static group of any size, for the benchmarks that run a mission."""

from __future__ import annotations

from pathlib import Path


def group_scenario(path: Path, name: str, m: int, duration_s: float, rate_hz: float) -> Path:
    """Write a scenario of ``m`` random static targets at the density of 10 in 10 × 10 m
    (the paper's), the drone allowed up to 2 000 beacons, to ``path``."""
    side = max(10.0, (m / 10) ** 0.5 * 10)
    path.write_text(
        f"""[mission]
name = "{name}"
duration_s = {duration_s}
seed = 1
dt_s = 0.1
[drone]
max_beacons = {max(m, 2000)}
[radio]
rate_hz = {rate_hz}
[targets]
count = {m}
area = [0.0, 0.0, {side:.1f}, {side:.1f}]
""",
        encoding="utf-8",
    )
    return path
