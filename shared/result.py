"""The result of a mission, as printed by ``simulate --json`` and ``run --json``.

:func:`mission_result` computes the derived fields of the JSON result (docs/interfaces.md)
from the final true state: ``radius_m`` (largest 2D distance from the drone to a target),
the optimum (Welzl's smallest enclosing circle of the final targets), ``ratio`` and
``covered`` (the camera footprint of radius ``z·tan(φ/2)`` at the final altitude contains
every final target), ``footprint_ratio`` (that footprint's radius over the optimum's);
``time_to_coverage_s`` (:func:`shared.coverage.time_to_coverage`, from the true
trajectory) and ``confidence`` (the drone's own claim) are handed in.
:func:`result_json` turns it into one line of JSON with a fixed key order (the field
order of :class:`MissionResult`).

Byte-determinism: every float is rounded to :data:`DIGITS` decimals (nanometres,
nanoseconds; nothing that matters) so that last-ulp differences between platforms or
summation orders do not change the bytes, and ``-0.0`` is written as ``0.0``. Derived
values are computed from the unrounded inputs, then rounded.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence

import msgspec

from shared.coverage import COVER_REL_TOL
from shared.errors import MessageError, RangecoverError
from shared.geometry import smallest_enclosing_circle

DIGITS = 9
"""Decimals kept in every float of the result."""


class ResultError(RangecoverError, ValueError):
    """A value handed to :func:`mission_result` is missing, not finite or out of range."""

    def __init__(self, field: str, value: object, rule: str) -> None:
        self.field = field
        self.value = value
        self.rule = rule
        super().__init__(f"mission result: {field} = {value!r}: {rule}")


class MissionResult(msgspec.Struct, frozen=True, forbid_unknown_fields=False):
    """The JSON result (docs/interfaces.md); the field order is the key order of the JSON."""

    converged: bool
    time_to_converge_s: float | None
    final_time_s: float
    final_position: tuple[float, float, float]
    """The drone's true position [x, y, z] at ``final_time_s``."""
    final_targets: tuple[tuple[float, float], ...]
    """True target positions at ``final_time_s``."""
    radius_m: float
    """Largest 2D distance from the drone to a target."""
    optimal_center: tuple[float, float]
    optimal_radius_m: float
    """Welzl's smallest enclosing circle of ``final_targets``."""
    ratio: float | None
    """``radius_m / optimal_radius_m``; ``None`` when the optimum is 0 (targets coincide)."""
    covered: bool
    """The camera footprint at the final altitude contains every final target."""
    strategy: str
    footprint_radius_m: float = 0.0
    """The camera footprint radius ``z·tan(φ/2)`` at the final altitude (an extension)."""
    time_to_coverage_s: float | None = None
    """The first time from which every true target stays in the footprint to the end
    (from truth, never from the drone); None: never."""
    footprint_ratio: float | None = None
    """``footprint_radius_m / optimal_radius_m``; None when the optimum is 0."""
    confidence: float | None = None
    """The drone's claimed probability, at the end, that every target is in view."""
    in_view_share: float | None = None
    """From the first moment every true target was in the footprint: the share of the
    mission's steps with every one in it (from truth); None: never all at once."""
    footprint_ratio_mean: float | None = None
    """Over those steps, the footprint radius / the true group's Welzl radius: mean…"""
    footprint_ratio_max: float | None = None
    """…and largest."""
    stop_to_hover_s: float | None = None
    """From the group's first stop (truth) to the drone HOVERING over it (s); None: the
    group never stopped, or the drone did not hover before it walked again."""
    start_to_follow_s: float | None = None
    """From the group walking again after that stop (truth) to the drone FOLLOWING (or
    CRUISING) (s); None: it never walked again, or the drone never followed."""


def mission_result(
    *,
    converged: bool,
    time_to_converge_s: float | None,
    final_time_s: float,
    final_position: Sequence[float],
    final_targets: Sequence[Sequence[float]],
    camera_fov_rad: float,
    strategy: str,
    time_to_coverage_s: float | None = None,
    confidence: float | None = None,
    view: tuple[float | None, float | None, float | None] = (None, None, None),
    motion: tuple[float | None, float | None] = (None, None),
) -> MissionResult:
    """The result of a mission from its final true state.

    Raises :class:`ResultError` naming the field for a non-finite or out-of-range value,
    an empty target list or an empty strategy name.
    """
    _check_scalars(converged, time_to_converge_s, time_to_coverage_s, confidence)
    _nonneg("final_time_s", final_time_s)
    x, y, z = _position(final_position)
    fov = _finite("camera_fov_rad", camera_fov_rad)
    if not 0 < fov < math.pi:
        raise ResultError("camera_fov_rad", camera_fov_rad, "must be in (0, π)")
    if not isinstance(strategy, str) or not strategy:
        raise ResultError("strategy", strategy, "must be a non-empty string")
    targets = _targets(final_targets)

    radius = max(math.hypot(tx - x, ty - y) for tx, ty in targets)
    optimum = smallest_enclosing_circle(targets)
    ratio = radius / optimum.r if optimum.r > 0 else None
    footprint = z * math.tan(fov / 2.0)
    covered = radius <= footprint * (1.0 + COVER_REL_TOL)
    return MissionResult(
        converged=converged,
        time_to_converge_s=_maybe(time_to_converge_s),
        final_time_s=_round(final_time_s),
        final_position=(_round(x), _round(y), _round(z)),
        final_targets=tuple((_round(tx), _round(ty)) for tx, ty in targets),
        radius_m=_round(radius),
        optimal_center=(_round(optimum.x), _round(optimum.y)),
        optimal_radius_m=_round(optimum.r),
        ratio=None if ratio is None else _round(ratio),
        covered=covered,
        strategy=strategy,
        footprint_radius_m=_round(footprint),
        time_to_coverage_s=_maybe(time_to_coverage_s),
        footprint_ratio=_round(footprint / optimum.r) if optimum.r > 0 else None,
        confidence=None if confidence is None else _round(float(confidence)),
        in_view_share=_maybe(view[0]),
        footprint_ratio_mean=_maybe(view[1]),
        footprint_ratio_max=_maybe(view[2]),
        stop_to_hover_s=_maybe(motion[0]),
        start_to_follow_s=_maybe(motion[1]),
    )


def _check_scalars(
    converged: bool,
    time_to_converge_s: float | None,
    time_to_coverage_s: float | None,
    confidence: float | None,
) -> None:
    if not isinstance(converged, bool):
        raise ResultError("converged", converged, "must be a bool")
    if time_to_converge_s is not None:
        _nonneg("time_to_converge_s", time_to_converge_s)
    if time_to_coverage_s is not None:
        _nonneg("time_to_coverage_s", time_to_coverage_s)
    if confidence is not None and not 0.0 <= _finite("confidence", confidence) <= 1.0:
        raise ResultError("confidence", confidence, "must be in [0, 1]")


def _position(final_position: Sequence[float]) -> tuple[float, float, float]:
    if len(final_position) != 3:
        raise ResultError("final_position", final_position, "must be [x, y, z]")
    x, y, z = (_finite("final_position", v) for v in final_position)
    if z < 0:
        raise ResultError("final_position", list(final_position), "altitude must be >= 0")
    return x, y, z


def _targets(final_targets: Sequence[Sequence[float]]) -> list[tuple[float, float]]:
    if len(final_targets) == 0:
        raise ResultError("final_targets", final_targets, "need at least one target")
    targets: list[tuple[float, float]] = []
    for index, target in enumerate(final_targets):
        if len(target) != 2:
            raise ResultError(f"final_targets[{index}]", target, "must be [x, y]")
        where = f"final_targets[{index}]"
        targets.append((_finite(where, target[0]), _finite(where, target[1])))
    return targets


def _maybe(value: float | None) -> float | None:
    """``value`` rounded, or None where it is None or not finite."""
    return None if value is None or not math.isfinite(value) else _round(value)


def result_json(result: MissionResult) -> str:
    """One line of JSON, keys in field order, floats as the shortest repr that round-trips."""
    return _ENCODER.encode(result).decode("utf-8")


def parse_result(text: str | bytes) -> MissionResult:
    """Read back a :func:`result_json` line; raises :class:`MessageError` if it is not one."""
    try:
        return _DECODER.decode(text)
    except (msgspec.DecodeError, msgspec.ValidationError) as exc:
        raise MessageError("MissionResult", str(exc)) from None


_ENCODER = msgspec.json.Encoder()
_DECODER = msgspec.json.Decoder(MissionResult)


def _finite(field: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ResultError(field, value, "must be a number")
    number = float(value)
    if not math.isfinite(number):
        raise ResultError(field, value, "must be finite")
    return number


def _nonneg(field: str, value: object) -> float:
    number = _finite(field, value)
    if number < 0:
        raise ResultError(field, value, "must be >= 0")
    return number


def _round(value: float) -> float:
    return round(value, DIGITS) + 0.0
