"""Config sections as declared ROS parameters: ranges, read-only or live."""

from __future__ import annotations

from dataclasses import MISSING, fields, replace
from typing import Any, Callable, TypeVar

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.node import Node
from rclpy.parameter import Parameter

from gap_tracking.errors import ConfigError

T = TypeVar("T")


def _descriptor(f: Any) -> ParameterDescriptor:
    lo, hi = f.metadata.get("range", (None, None))
    d = ParameterDescriptor(description=f.metadata.get("doc", ""),
                            read_only=not f.metadata.get("live", False))
    default = f.default
    if lo is not None and hi is not None and not isinstance(default, bool):
        if isinstance(default, int):
            d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
        elif isinstance(default, float):
            d.floating_point_range = [FloatingPointRange(from_value=float(lo),
                                                         to_value=float(hi), step=0.0)]
    return d


def declare_read_only(node: Node, name: str, default: Any, description: str = "") -> Any:
    """Declare a parameter that is read once, at start (read-only while the node runs)."""
    return node.declare_parameter(name, default, ParameterDescriptor(
        description=description, read_only=True))


def declare_section(node: Node, prefix: str, cls: type[T]) -> T:
    """Declare every field of a config section as ``prefix.field`` and build the section.

    Defaults and ranges come from the section's dataclass (the same source
    as config/gap_tracking.yaml); out-of-range values from a parameter file
    are refused by rclpy with the parameter's name, and the section's own
    checks raise ConfigError. Fields marked live can be set while the node
    runs (``take_live_parameters``); the others are read-only.
    """
    values: dict[str, Any] = {}
    for f in fields(cls):  # type: ignore[arg-type]
        if f.default is MISSING:
            continue
        name = f"{prefix}.{f.name}"
        node.declare_parameter(name, f.default, _descriptor(f))
        value = node.get_parameter(name).value
        if isinstance(f.default, float) and isinstance(value, int):
            value = float(value)
        values[f.name] = value
    return cls(**values)


def take_live_parameters(node: Node, prefix: str, current: Callable[[], T],
                         apply: Callable[[T], None]) -> None:
    """Accept set-parameter requests (the standard ``~/set_parameters`` services) for the
    live fields of the section under ``prefix``: the new values are checked by the
    section's dataclass and by ``apply`` (which raises ConfigError to refuse them, with the
    reason) and take effect from the node's next callback."""
    def on_set(params: list[Parameter]) -> SetParametersResult:
        mine = {p.name[len(prefix) + 1:]: p.value for p in params
                if p.name.startswith(prefix + ".")}
        if not mine:
            return SetParametersResult(successful=True)
        old = current()
        try:
            values = {k: float(v) if isinstance(getattr(old, k), float) and
                      isinstance(v, int) else v for k, v in mine.items()}
            apply(replace(old, **values))
        except (ConfigError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        node.get_logger().info("parameters set: " + ", ".join(
            f"{prefix}.{k} = {v}" for k, v in values.items()))
        return SetParametersResult(successful=True)
    node.add_on_set_parameters_callback(on_set)
