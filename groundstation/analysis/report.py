"""The Markdown report of one mission and the comparison table of several (pure text)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

MAX_BEACON_ROWS = 30


def fmt(value: Any, unit: str = "", digits: int = 3) -> str:
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.{digits}f}{unit}"
    return f"{value}{unit}"


def _get(metrics: dict[str, Any], *path: str) -> Any:
    node: Any = metrics
    for key in path:
        if not isinstance(node, dict):
            return None
        node = node.get(key)
    return node


def headline_rows(m: dict[str, Any]) -> list[tuple[str, str]]:
    return [
        ("converged (goal reached)", fmt(m.get("converged"))),
        *([("not all the drone's states", m["second_writer"])] if m.get("second_writer") else []),
        ("time to converge", fmt(m.get("time_to_converge_s"), " s", 2)),
        ("ratio ≤ 1.1 from", fmt(m.get("time_within_10pct_s"), " s", 2)),
        ("max distance at the end", fmt(_get(m, "final", "radius_m"), " m")),
        ("optimal radius (Welzl) at the end", fmt(_get(m, "final", "optimal_radius_m"), " m")),
        ("ratio at the end", fmt(_get(m, "ratio", "final"), "", 4)),
        ("all targets in view at the end", fmt(_get(m, "final", "covered"))),
        ("share of time all targets in view", fmt(m.get("coverage_share"), "", 3)),
        (
            "distance to the optimal centre after convergence (mean / max)",
            f"{fmt(_get(m, 'tracking_error_m', 'mean'), ' m')} /"
            f" {fmt(_get(m, 'tracking_error_m', 'max'), ' m')}",
        ),
        (
            "target estimate error after convergence / over the mission (mean)",
            f"{fmt(_get(m, 'estimate_error_m', 'after_convergence', 'mean'), ' m')} /"
            f" {fmt(_get(m, 'estimate_error_m', 'overall', 'mean'), ' m')}",
        ),
        (
            "RSSI samples received / lost",
            f"{fmt(_get(m, 'beacons', 'received'))} / {fmt(_get(m, 'beacons', 'lost'))}",
        ),
        (
            "delivery delay median / p99",
            f"{fmt(_get(m, 'delivery_delay_ms', 'median'), ' ms', 2)} /"
            f" {fmt(_get(m, 'delivery_delay_ms', 'p99'), ' ms', 2)}",
        ),
    ]


def mission_report(metrics: dict[str, Any], plots: Sequence[Path]) -> str:
    m = metrics
    lines = [
        f"# Mission {m.get('mission')} — {Path(str(m.get('file'))).name}",
        "",
        f"- file: `{m.get('file')}` ({m.get('messages')} messages,"
        f" {fmt(m.get('duration_s'), ' s', 1)} of drone states)",
        f"- scenario: {m.get('scenario') or '–'} ({m.get('scenario_source')});"
        f" strategy: {m.get('strategy') or '–'}; software {m.get('software_version') or '–'}",
    ]
    if not m.get("truth"):
        lines.append("- no truth in this recording: geometry against the optimum is not available")
    lines += ["", "| metric | value |", "|---|---|"]
    lines += [f"| {name} | {value} |" for name, value in headline_rows(m)]
    rerun = m.get("rerun")
    if isinstance(rerun, dict):
        lines += [
            "",
            "## Open-loop rerun of the current estimator",
            "",
            "| | rerun | recorded |",
            "|---|---|---|",
            f"| mean position error over time | {fmt(_get(rerun, 'mean_error_m', 'mean'), ' m')}"
            f" | {fmt(_get(rerun, 'recorded_mean_error_m', 'mean'), ' m')} |",
            f"| final mean position error | {fmt(rerun.get('final_mean_error_m'), ' m')}"
            f" | {fmt(rerun.get('recorded_final_mean_error_m'), ' m')} |",
        ]
    elif isinstance(rerun, str):
        lines += ["", f"Rerun: {rerun}"]
    beacons = _get(m, "beacons", "per_beacon") or {}
    if beacons:
        lines += ["", "## Beacons", ""]
        lines += ["| beacon | received | lost | duplicates | rate (Hz) |", "|---|---|---|---|---|"]
        for ident, b in list(beacons.items())[:MAX_BEACON_ROWS]:
            lines.append(
                f"| {ident} | {b['received']} | {b['lost']} | {b['duplicates']}"
                f" | {fmt(b['rate_hz'], '', 2)} |"
            )
        if len(beacons) > MAX_BEACON_ROWS:
            lines.append(f"| … {len(beacons) - MAX_BEACON_ROWS} more (see metrics.json) | | | | |")
    notes = []
    if m.get("skipped_topics"):
        notes.append(str(m["skipped_topics"]))
    if m.get("bad_payloads"):
        notes.append(f"payloads that did not decode (skipped): {m['bad_payloads']}")
    if m.get("recorder_dropped"):
        notes.append(f"the recorder dropped: {m['recorder_dropped']}")
    if notes:
        lines += ["", "## Notes", ""] + [f"- {n}" for n in notes]
    if plots:
        lines += ["", "## Plots", ""]
        lines += [f"![{p.stem}]({p.name})" for p in plots]
    return "\n".join(lines) + "\n"


COMPARISON_COLUMNS: tuple[tuple[str, tuple[str, ...], str, int], ...] = (
    ("mission", ("mission",), "", 0),
    ("strategy", ("strategy",), "", 0),
    ("converged", ("converged",), "", 0),
    ("t converge (s)", ("time_to_converge_s",), "", 2),
    ("t ratio≤1.1 (s)", ("time_within_10pct_s",), "", 2),
    ("final ratio", ("ratio", "final"), "", 4),
    ("in view (share of time)", ("coverage_share",), "", 3),
    ("centre error (m)", ("tracking_error_m", "mean"), "", 3),
    ("estimate error (m)", ("estimate_error_m", "final"), "", 3),
    ("RSSI lost", ("beacons", "lost"), "", 0),
    ("delay p99 (ms)", ("delivery_delay_ms", "p99"), "", 2),
)


def comparison_rows(all_metrics: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    rows = []
    for m in all_metrics:
        row: dict[str, Any] = {"file": m.get("file")}
        for name, path, _unit, _digits in COMPARISON_COLUMNS:
            row[name] = _get(m, *path)
        rows.append(row)
    return rows


def comparison_table(all_metrics: Sequence[dict[str, Any]]) -> str:
    header = ["file"] + [c[0] for c in COMPARISON_COLUMNS]
    lines = [
        "# Comparison",
        "",
        "| " + " | ".join(header) + " |",
        "|" + "---|" * len(header),
    ]
    for m in all_metrics:
        cells = [Path(str(m.get("file"))).name]
        cells += [
            fmt(_get(m, *path), unit, digits) for _n, path, unit, digits in COMPARISON_COLUMNS
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
