"""A config section: a frozen dataclass whose fields each carry a default, a range (or a
string's choices), a description and whether a node takes a new value while it runs.

Nodes build their ``ParameterDescriptor`` from that metadata; ``__post_init__`` refuses a
value that is NaN or out of range with the field's name and the value.
"""

from __future__ import annotations

import math
from dataclasses import field, fields
from typing import Any

from gap_tracking.errors import ConfigError


def param(default: Any, lo: float | None = None, hi: float | None = None,
          doc: str = "", choices: tuple[str, ...] = (), live: bool = False) -> Any:
    """Declare a config field with a default, an inclusive range (or, for a string, its
    choices) and a description; ``live``: a node takes a new value while it runs
    (through the standard parameter services), every other field is read-only there."""
    return field(default=default, metadata={"range": (lo, hi), "doc": doc,
                                            "choices": choices, "live": live})


def _validate(obj: Any) -> None:
    """Raise ConfigError naming the first field that is NaN or out of range."""
    for f in fields(obj):
        value = getattr(obj, f.name)
        lo, hi = f.metadata.get("range", (None, None))
        choices = f.metadata.get("choices", ())
        if choices and value not in choices:
            raise ConfigError(f"{type(obj).__name__}.{f.name} must be one of "
                              f"{', '.join(choices)}, got {value!r}")
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            continue
        if isinstance(value, float) and not math.isfinite(value):
            raise ConfigError(f"{type(obj).__name__}.{f.name} must be finite, got {value!r}")
        if lo is not None and value < lo:
            raise ConfigError(f"{type(obj).__name__}.{f.name} = {value!r} is below {lo}")
        if hi is not None and value > hi:
            raise ConfigError(f"{type(obj).__name__}.{f.name} = {value!r} is above {hi}")


class Section:
    """Mixin: range-checks the dataclass fields after construction."""

    def __post_init__(self) -> None:
        _validate(self)
