"""``python -m groundstation analyze FILE.mcap… [--out DIR] [--rerun]``.

For each file: ``metrics.json`` (see :mod:`.metrics`), ``report.md`` and the PNG plots
(:mod:`.plots`) in the output folder (one sub-folder per file when there are several,
plus ``comparison.md`` and ``comparison.json``). Bad input (empty, not MCAP,
truncated, no mission) is one line and exit 2; foreign topics are skipped and named.
A progress bar runs on stderr (when it is a terminal) while a file is read.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from groundstation.analysis import plots
from groundstation.analysis.load import AnalysisError, MissionData, Progress, load_mission
from groundstation.analysis.metrics import (
    Span,
    Timeline,
    build_timeline,
    compute_metrics,
    mission_span,
    sample_at,
    series_for_json,
)
from groundstation.analysis.report import comparison_rows, comparison_table, mission_report

METRICS_FILE = "metrics.json"
REPORT_FILE = "report.md"
PLOT_FILES = (
    "trajectory.png",
    "max_distance.png",
    "ratio.png",
    "altitude.png",
    "rssi_range.png",
    "timeline.png",
)
PROGRESS_MIN = 100_000
"""Files with fewer messages read too fast to need a bar."""


def _bar(total: int, unit: str, desc: str, minimum: int = PROGRESS_MIN) -> Progress | None:
    """A progress bar on stderr for ``total`` units (None: too few, or not a terminal)."""
    if total < minimum or not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    update: Progress = tqdm(total=total, unit=unit, desc=desc, file=sys.stderr, leave=False).update
    return update


def analyze_file(
    path: Path | Sequence[Path], out_dir: Path, *, rerun: bool = False
) -> dict[str, Any]:
    """Analyse one recording (one file, or the parts of a split one in order) into
    ``out_dir``; returns its metrics."""
    first = path if isinstance(path, Path) else path[0]
    data = load_mission(path, lambda total: _bar(total, "msg", f"read {first.name}"))
    span = mission_span(data)
    tl = build_timeline(data, span)
    metrics = compute_metrics(data, span, tl)
    if len(data.parts) > 1:
        metrics["parts"] = [str(p) for p in data.parts]
    if tl is not None:
        metrics["series"] = series_for_json(tl)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise AnalysisError(out_dir, f"cannot be created: {exc.strerror}") from None
    written = make_plots(data, span, tl, metrics, out_dir)
    if rerun:
        written += _rerun(data, span, metrics, out_dir)
    _write(out_dir / METRICS_FILE, json.dumps(_clean(metrics), indent=2, sort_keys=False) + "\n")
    _write(out_dir / REPORT_FILE, mission_report(metrics, written))
    return metrics


def _rerun(
    data: MissionData, span: Span | None, metrics: dict[str, Any], out_dir: Path
) -> list[Path]:
    if data.scenario is None:
        metrics["rerun"] = f"not run: {data.scenario_note}; the estimator needs the scenario"
        return []
    from groundstation.analysis.rerun import rerun

    result = rerun(
        data, data.scenario, progress=_bar(len(data.state_t), "step", "rerun", PROGRESS_MIN // 10)
    )
    metrics["rerun"] = result.summary()
    errors = {"rerun (current estimator)": _clip(span, result.t, result.mean_error)}
    if len(result.recorded_t):
        errors["recorded (in the file)"] = _clip(span, result.recorded_t, result.recorded_error)
    return [
        plots.plot_estimate_error(
            out_dir / "rerun_error.png",
            errors,
            converge_time=metrics.get("time_to_converge_s"),
            title="target estimate error: open-loop rerun vs recorded",
        )
    ]


def _clip(span: Span | None, t: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The samples within the span, with times in seconds from its start."""
    if span is None:
        return t, values
    keep = span.mask(t)
    return t[keep] - span.start, values[keep]


def make_plots(
    data: MissionData,
    span: Span | None,
    tl: Timeline | None,
    metrics: dict[str, Any],
    out_dir: Path,
) -> list[Path]:
    """Every plot the recording allows, written as PNG files into ``out_dir``."""
    written: list[Path] = []
    t, xyz = _clip(span, *data.drone_track())
    converge = metrics.get("time_to_converge_s")
    try:
        if tl is not None:
            written.append(_trajectory(data, tl, xyz, out_dir / PLOT_FILES[0], span))
            written.append(
                plots.plot_max_distance(
                    out_dir / PLOT_FILES[1],
                    tl.t,
                    tl.max_distance,
                    tl.optimal[:, 2],
                    footprint_radius=tl.footprint,
                    max_range=_clip(
                        span, np.asarray(data.state_t), np.asarray(data.state_max_range)
                    ),
                    converge_time=converge,
                    title=f"{data.mission}: max distance vs optimum",
                )
            )
            written.append(
                plots.plot_ratio(out_dir / PLOT_FILES[2], tl.t, tl.ratio, converge_time=converge)
            )
        elif len(xyz):
            written.append(_trajectory(data, None, xyz, out_dir / PLOT_FILES[0], span))
        if len(t):
            sc = data.scenario
            final_r = (metrics.get("final") or {}).get("optimal_radius_m")
            z_goal = None
            if final_r is not None and data.camera_fov_rad > 0:
                z_goal = final_r / math.tan(0.5 * data.camera_fov_rad)
            written.append(
                plots.plot_altitude(
                    out_dir / PLOT_FILES[3],
                    t,
                    xyz[:, 2],
                    z_goal=z_goal,
                    z_min=sc.drone.z_min_m if sc else None,
                    z_max=sc.drone.z_max_m if sc else None,
                )
            )
        if data.beacons:
            written.append(_rssi_ranges(data, span, t, xyz, out_dir / PLOT_FILES[4]))
        if len(data.state_ns):
            written.append(_timeline(data, span, out_dir / PLOT_FILES[5]))
    except OSError as exc:
        raise AnalysisError(out_dir, f"cannot write a plot: {exc.strerror}") from None
    return written


def _timeline(data: MissionData, span: Span | None, path: Path) -> Path:
    from drone.core import Mode

    t = data.state_t
    order = np.argsort(t, kind="stable")
    t = t[order]
    keep = span.mask(t) if span is not None else np.ones(len(t), dtype=bool)
    t0 = span.start if span is not None else 0.0
    modes = [data.state_mode[i] for i, k in zip(order, keep, strict=True) if k]
    return plots.plot_timeline(
        path,
        t[keep] - t0,
        modes,
        np.asarray(data.state_dropped, dtype=float)[order][keep],
        np.asarray(data.state_stale, dtype=float)[order][keep],
        mode_order=[str(m) for m in Mode],
        title=f"{data.mission}: mode, drops and stale ticks",
    )


def final_estimates(data: MissionData, span: Span | None) -> np.ndarray:
    """(k, 2) each beacon's last position estimate within the span (placed ones only)."""
    out = []
    for s in data.beacons.values():
        if not len(s.est_t):
            continue
        et = np.asarray(s.est_t)
        inside = np.nonzero(span.mask(et))[0] if span is not None else np.arange(len(et))
        if len(inside) == 0:
            continue
        last = inside[np.argmax(et[inside])]
        x, y = s.est_x[last], s.est_y[last]
        if np.isfinite(x) and np.isfinite(y):
            out.append((x, y))
    return np.array(out).reshape(-1, 2)


def _zoom(tl: Timeline, estimates: np.ndarray) -> tuple[float, float, float] | None:
    """The square around the true target that decides coverage at the end (the farthest
    from the drone): its true and estimated place, the optimal circle and the footprint."""
    last = tl.targets[-1]
    known = ~np.isnan(last[:, 0])
    if not known.any():
        return None
    pts = last[known]
    dx, dy = tl.drone[-1, :2]
    far = pts[int(np.argmax(np.hypot(pts[:, 0] - dx, pts[:, 1] - dy)))]
    half = 0.25
    if len(estimates):
        near = float(np.min(np.hypot(estimates[:, 0] - far[0], estimates[:, 1] - far[1])))
        half = max(half, 1.5 * near)
    gap = abs(float(tl.footprint[-1]) - float(tl.optimal[-1, 2]))
    if np.isfinite(gap):
        half = max(half, 1.5 * gap)
    r = float(tl.optimal[-1, 2])
    if np.isfinite(r) and half >= 0.5 * r:
        return None  # as large as the map: no zoom
    return float(far[0]), float(far[1]), half


def _trajectory(
    data: MissionData, tl: Timeline | None, xyz: np.ndarray, path: Path, span: Span | None
) -> Path:
    circles: list[plots.CircleSpec] = []
    tracks: list[np.ndarray] = []
    final = None
    estimates = final_estimates(data, span)
    zoom = None
    if tl is not None:
        first_known = [~np.isnan(tl.targets[:, j, 0]) for j in range(len(tl.ids))]
        initial = np.array([tl.targets[int(np.argmax(k)), j] for j, k in enumerate(first_known)])
        last = tl.targets[-1]
        moved = np.nanmax(np.hypot(*(last - initial).T)) > 1e-6 if len(initial) else False
        if moved:
            final = last
            tracks = [data.beacons[i].truth_xy() for i in tl.ids]
            ox, oy, r0 = tl.optimal[0]
            if np.isfinite(r0):
                circles.append(
                    plots.CircleSpec(ox, oy, r0, "optimal circle at start", "tab:red", ":")
                )
        ox, oy, r = tl.optimal[-1]
        if np.isfinite(r):
            circles.append(plots.CircleSpec(ox, oy, r, "optimal circle (Welzl)", "tab:red"))
        dx, dy = tl.drone[-1, :2]
        circles.append(
            plots.CircleSpec(dx, dy, float(tl.footprint[-1]), "camera footprint", "tab:blue", "--")
        )
        labels: list[str] | None = list(tl.ids)
        zoom = _zoom(tl, estimates)
    else:
        initial = estimates
        estimates = np.empty((0, 2))
        labels = None
    step = max(1, len(xyz) // 5000)
    return plots.plot_trajectory(
        path,
        xyz[::step, :2],
        initial,
        final,
        circles,
        target_tracks=[tr[:: max(1, len(tr) // 2000)] for tr in tracks],
        labels=labels,
        title=f"{data.mission}: trajectory"
        + ("" if tl is not None else " (targets: the drone's final estimates)"),
        estimated=estimates if len(estimates) else None,
        zoom=zoom,
    )


def _rssi_ranges(
    data: MissionData, span: Span | None, t: np.ndarray, xyz: np.ndarray, path: Path
) -> Path:
    """``t``, ``xyz``: the drone's track, already clipped to the span (t from its start)."""
    ids = sorted(data.beacons)[:10]
    rssi: dict[str, plots.Series] = {}
    ranges: dict[str, plots.Series] = {}
    for b in ids:
        s = data.beacons[b]
        if len(s.rssi_t):
            rt, rv = _clip(span, np.asarray(s.rssi_t), np.asarray(s.rssi_dbm))
            rssi[b] = (rt, rv)
        if len(s.est_t):
            et, ev = _clip(span, np.asarray(s.est_t), np.asarray(s.est_range))
            ranges[b] = (et, ev)
    t0 = span.start if span is not None else 0.0
    true_ranges = {}
    if len(t):
        for b in ids:
            s = data.beacons[b]
            if len(s.truth_t):
                txy = sample_at(*s.sorted_truth(), t + t0)
                true_ranges[b] = (t, np.hypot(txy[:, 0] - xyz[:, 0], txy[:, 1] - xyz[:, 1]))
    return plots.plot_rssi_ranges(
        path, rssi, ranges, true_ranges=true_ranges or None, max_beacons=10
    )


def _clean(value: Any) -> Any:
    """JSON-safe: NaN/inf -> null, numpy scalars -> Python."""
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _write(path: Path, text: str) -> None:
    try:
        path.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise AnalysisError(path, f"cannot be written: {exc.strerror}") from None


def _unique_dirs(files: Sequence[Path], out: Path) -> list[Path]:
    seen: dict[str, int] = {}
    dirs = []
    for f in files:
        n = seen.get(f.stem, 0)
        seen[f.stem] = n + 1
        dirs.append(out / (f.stem if n == 0 else f"{f.stem}_{n + 1}"))
    return dirs


def run_analyze(files: Sequence[Path], out_dir: Path | None = None, rerun: bool = False) -> int:
    """The ``analyze`` subcommand (bad input raises RangecoverError: exit 2). The parts of
    a split recording (given one by one, or as their folder) are one mission."""
    from groundstation.recording.parts import group_parts

    missions = group_parts([Path(f) for f in files])
    firsts = [parts[0] for parts in missions]
    if len(missions) == 1:
        out = out_dir or _default_out(missions[0])
        metrics = analyze_file(missions[0], out, rerun=rerun)
        _announce(metrics, out)
        return 0
    out = out_dir or firsts[0].with_name("comparison")
    all_metrics = []
    for parts, sub in zip(missions, _unique_dirs(firsts, out), strict=True):
        metrics = analyze_file(parts, sub, rerun=rerun)
        _announce(metrics, sub)
        all_metrics.append(metrics)
    _write(out / "comparison.md", comparison_table(all_metrics))
    _write(
        out / "comparison.json", json.dumps(_clean(comparison_rows(all_metrics)), indent=2) + "\n"
    )
    print(f"analyze: comparison of {len(missions)} recordings in {out / 'comparison.md'}")
    return 0


def _default_out(parts: Sequence[Path]) -> Path:
    first = parts[0]
    if len(parts) == 1:
        return first.with_name(first.stem + "-analysis")
    base = first.stem.rsplit("_", 1)[0]
    return first.with_name(base + "-analysis")


def _announce(metrics: dict[str, Any], out: Path) -> None:
    if metrics.get("skipped_topics"):
        print(f"analyze: {metrics['skipped_topics']}", file=sys.stderr)
    if metrics.get("second_writer"):
        print(f"analyze: not all the drone's states: {metrics['second_writer']}", file=sys.stderr)
    ratio = (metrics.get("ratio") or {}).get("final")
    print(
        f"analyze: {metrics['file']}: mission {metrics['mission']},"
        f" converged {'yes' if metrics['converged'] else 'no'}"
        + (f", final ratio {ratio:.4f}" if ratio is not None else "")
        + (f" ({len(metrics['parts'])} parts)" if metrics.get("parts") else "")
        + f"; report {out / REPORT_FILE}"
    )
