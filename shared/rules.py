"""Declared rules of a configuration file, and the one-line error naming the one broken.

A section of the file is a :class:`Section`: a frozen msgspec Struct that refuses unknown
keys, whose field types and ``Meta`` constraints are the rules and whose ``Meta``
description is the text said when one breaks. Rules across fields raise :class:`Broken`
in ``__post_init__``. :func:`convert` builds the Struct from the decoded file or raises
:class:`~shared.errors.ScenarioError` as ``file: [section] key = value: rule``, the value
as the file wrote it.
"""

from __future__ import annotations

import math
import re
import types
from typing import Annotated, Any, ClassVar, TypeVar, Union, get_args, get_origin, get_type_hints

import msgspec
from msgspec import Meta

from shared.errors import MISSING, ScenarioError

Path = tuple[str | int, ...]
T = TypeVar("T")


def above(low: float) -> Meta:
    return Meta(gt=low, description=f"must be > {low:g}")


def at_least(low: float) -> Meta:
    return Meta(ge=low, description=f"must be >= {low:g}")


def within(interval: str) -> Meta:
    """``within("(0, 10]")``: 0 < x <= 10."""
    low, high = (float(b) for b in interval[1:-1].split(","))
    bounds: dict[str, Any] = {
        "gt" if interval[0] == "(" else "ge": low,
        "lt" if interval[-1] == ")" else "le": high,
        "description": f"must be in {interval}",
    }
    return Meta(**bounds)


def vector(size: int) -> Meta:
    return Meta(description=f"must be an array of {size} numbers")


Vec2 = Annotated[tuple[float, float], vector(2)]


class Broken(ValueError):
    """A rule across fields, broken at ``path`` (from the section that raises it).

    The value shown is the file's own at that path, else ``value`` (always ``value``
    when ``raw`` is false); ``key`` replaces the key named after the path."""

    def __init__(
        self, path: Path, rule: str, value: object = MISSING, *, key: str = "", raw: bool = True
    ) -> None:
        self.path, self.rule, self.value, self.key, self.raw = path, rule, value, key, raw
        super().__init__(f"{key or key_of(path)} = {value!r}: {rule}")


class Section(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """A table of the file: every number in it finite (but the fields of ``infinite``,
    which may be +inf)."""

    infinite: ClassVar[frozenset[str]] = frozenset()
    shape: ClassVar[str] = ""
    """Set: the section is an item of an array, and a wrong item is said by this rule on
    the whole array."""

    def __post_init__(self) -> None:
        for name in self.__struct_fields__:
            value = getattr(self, name)
            if isinstance(value, float):
                if not math.isfinite(value) and not (value == math.inf and name in self.infinite):
                    raise Broken((name,), "must be a finite number", value)
            elif (at := _non_finite(value, (name,))) is not None:
                raise Broken(at, "must hold finite numbers")


def _non_finite(value: object, path: Path) -> Path | None:
    if not isinstance(value, tuple):
        return None
    if all(isinstance(v, float) for v in value):
        return None if all(math.isfinite(v) for v in value) else path
    for i, item in enumerate(value):
        if (at := _non_finite(item, (*path, i))) is not None:
            return at
    return None


def key_of(path: Path) -> str:
    """``("drone", "v_max")``: ``[drone] v_max``; ``("beacon", 1, "segments", 0, "duration_s")``:
    ``[beacon #2] segments[0] duration_s``."""
    if not path:
        return "(file)"
    section, rest = str(path[0]), path[1:]
    if rest and isinstance(rest[0], int):
        section, rest = f"{section} #{rest[0] + 1}", rest[1:]
    tail = "".join(f"[{p}]" if isinstance(p, int) else f" {p}" for p in rest)
    return f"[{section}]{tail}"


def convert(data: object, kind: type[T], source: str) -> T:
    """``data`` as a ``kind``, or the :class:`ScenarioError` of the first rule it breaks."""
    try:
        return msgspec.convert(data, kind, strict=True)
    except msgspec.ValidationError as exc:
        raise explain(exc, data, kind, source) from None


_AT = re.compile(r"(.*?)(?: - at `\$(.*)`)?", re.S)
_STEP = re.compile(r"\.([^.\[]+)|\[(\d+)\]")
_FIELD = re.compile(r"Object (contains unknown|missing required) field `(.*)`")


def explain(error: msgspec.ValidationError, data: object, kind: type, source: str) -> ScenarioError:
    """The one-line error of a failed :func:`convert`."""
    match = _AT.fullmatch(str(error))  # the pattern matches any text
    text, at = match.groups() if match else ("", "")
    path: Path = tuple(name or int(index) for name, index in _STEP.findall(at or ""))
    cause = error.__cause__
    if isinstance(cause, Broken):
        full = path + cause.path
        shown = lookup(data, full) if cause.raw else MISSING
        value = cause.value if shown is MISSING else shown
        return ScenarioError(source, cause.key or key_of(full), value, cause.rule)
    nodes = _nodes(kind, path)
    node = nodes[-1][2]
    field = _FIELD.fullmatch(text)
    if isinstance(node, type) and issubclass(node, Section) and (field or "`object" in text):
        if node.shape:
            return ScenarioError(source, key_of(path[:-1]), lookup(data, path[:-1]), node.shape)
        if field is None:
            return ScenarioError(source, key_of(path), lookup(data, path), "must be a table")
        name = field.group(2)
        where = key_of((*path, name)) if path else name
        if field.group(1) == "missing required":
            return ScenarioError(source, where, MISSING, "is required")
        known = ", ".join(sorted(node.__struct_fields__))
        return ScenarioError(
            source, where, lookup(data, (*path, name)), f"unknown key (known: {known})"
        )
    depth, rule, base = next(((d, r, b) for d, r, b in reversed(nodes) if r), nodes[-1])
    value = lookup(data, path[:depth])
    where = f"[[{path[0]}]]" if depth == 1 and base is tuple else key_of(path[:depth])
    return ScenarioError(source, where, value, _type_rule(value, base) or rule or text)


def _type_rule(value: object, base: object) -> str:
    if base is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            return "must be a number"
        return "" if math.isfinite(value) else "must be a finite number"
    if base is int and (isinstance(value, bool) or not isinstance(value, int)):
        return "must be an integer"
    if base is str and (not isinstance(value, str) or not value):
        return "must be a non-empty string"
    return ""


def _nodes(kind: type, path: Path) -> list[tuple[int, str, Any]]:
    """(depth, rule, type) of each node from ``kind`` down ``path``."""
    out: list[tuple[int, str, Any]] = []
    node: Any = kind
    for depth in range(len(path) + 1):
        rule = ""
        while True:
            if get_origin(node) is Annotated:
                rule = next((m.description for m in node.__metadata__ if m.description), rule)
                node = get_args(node)[0]
            elif get_origin(node) in (Union, types.UnionType):
                node = next(a for a in get_args(node) if a is not type(None))
            else:
                break
        out.append((depth, rule, get_origin(node) or node))
        if depth == len(path):
            break
        step = path[depth]
        if isinstance(step, str):
            node = get_type_hints(node, include_extras=True).get(step, Any)
        else:
            args = get_args(node)
            node = args[0] if len(args) == 2 and args[1] is Ellipsis else args[step]
    return out


def lookup(data: object, path: Path) -> object:
    """The value at ``path`` in the decoded file (:data:`MISSING` if absent)."""
    for step in path:
        found = (isinstance(data, dict) and step in data) or (
            isinstance(step, int) and isinstance(data, list) and step < len(data)
        )
        if not found:
            return MISSING
        data = data[step]  # type: ignore[index]
    return data
