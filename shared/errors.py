"""The exception tree of rangecover's shared code.

    RangecoverError
     ├── ScenarioError   a scenario file is unreadable or breaks a rule
     ├── MessageError    a payload does not decode into its message type
     └── KeyNameError    a mission name or id cannot be a chunk of a key expression

Every error builds its own message in ``__init__`` so that what was wrong and where is
said the same way everywhere (``mission.toml: [drone] v_max = -1: must be > 0``).
"""

from __future__ import annotations


class RangecoverError(Exception):
    """Base of every error raised on purpose by rangecover."""


class ScenarioError(RangecoverError):
    """A scenario file is unreadable, or one of its values breaks a rule."""

    def __init__(self, file: str, key: str, value: object, rule: str) -> None:
        self.file = file
        self.key = key
        self.value = value
        self.rule = rule
        shown = "(missing)" if value is _MISSING else repr(value)
        super().__init__(f"{file}: {key} = {shown}: {rule}")


class MessageError(RangecoverError):
    """A payload does not decode into the message type expected on its key."""

    def __init__(self, type_name: str, reason: str) -> None:
        self.type_name = type_name
        self.reason = reason
        super().__init__(f"cannot decode {type_name}: {reason}")


class KeyNameError(RangecoverError, ValueError):
    """A mission name or id cannot be used as a chunk of a Zenoh key expression."""

    def __init__(self, kind: str, name: str) -> None:
        self.kind = kind
        self.name = name
        super().__init__(f"{kind} {name!r}: must be 1-64 characters of letters, digits, '_' or '-'")


class _Missing:
    def __repr__(self) -> str:
        return "(missing)"


_MISSING = _Missing()
MISSING: object = _MISSING
"""Sentinel passed as ``value`` to :class:`ScenarioError` when a key is absent."""
