"""What every node shares: config sections as declared parameters, QoS, diagnostics, main()."""

from __future__ import annotations

import gc
import math
import time
from dataclasses import MISSING, fields
from typing import Any, Callable, Sequence, TypeVar

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy)

from gap_tracking import topics, wire
from gap_tracking.errors import ConfigError, GapTrackingError

T = TypeVar("T")
NS = 1_000_000_000
MM = 1e-3  # metres per millimetre

# QoS, chosen on purpose:
# - The camera stream is RELIABLE with a deep queue: replays and regression
#   runs must not lose frames to a momentary stall (best-effort would drop),
#   and on one host reliability costs no retransmissions.
CAMERA_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=200,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
# - Measurements, estimates and commands: RELIABLE and 5000 deep (5 s of
#   frames; a few hundred bytes each), so the recorder and a lagging consumer
#   see every frame's value even when the 2 cores are busy for a while
#   (200 deep lost estimates mid-run). VOLATILE, so a robot cell's own
#   (default-QoS) endpoints stay compatible.
STREAM_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5000,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
# - The head position: only the latest matters.
STATE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)


def set_stamp(header: Any, ns: int, frame_id: str) -> None:
    """Fill a std_msgs/Header from integer nanoseconds."""
    header.stamp.sec = ns // NS
    header.stamp.nanosec = ns % NS
    header.frame_id = frame_id


def _descriptor(f: Any) -> ParameterDescriptor:
    lo, hi = f.metadata.get("range", (None, None))
    d = ParameterDescriptor(description=f.metadata.get("doc", ""))
    default = f.default
    if lo is not None and hi is not None and not isinstance(default, bool):
        if isinstance(default, int):
            d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
        elif isinstance(default, float):
            d.floating_point_range = [FloatingPointRange(from_value=float(lo),
                                                         to_value=float(hi), step=0.0)]
    return d


def declare_section(node: Node, prefix: str, cls: type[T]) -> T:
    """Declare every field of a config section as ``prefix.field`` and build the section.

    Defaults and ranges come from the section's dataclass (the same source
    as config/gap_tracking.yaml); out-of-range values from a parameter file
    are refused by rclpy with the parameter's name, and the section's own
    checks raise ConfigError.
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


class Diagnostics:
    """About-1-Hz /diagnostics for one node: counters, rates, latency, state."""

    def __init__(self, node: Node, period_s: float = 1.0) -> None:
        self.node = node
        self.pub = node.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        self.counts: dict[str, int] = {}
        self.values: dict[str, Any] = {}
        self.level = DiagnosticStatus.OK
        self.message = "ok"
        self._last_counts: dict[str, int] = {}
        self._last_s = time.monotonic()
        self._latency: list[float] = []
        node.create_timer(period_s, self.publish)

    def count(self, key: str, n: int = 1) -> None:
        """Add n to a counter."""
        self.counts[key] = self.counts.get(key, 0) + n

    def read(self, reader: Callable[[bytes], T], raw: bytes) -> T | None:
        """``reader(raw)``, or None after counting a malformed message (the node goes on)."""
        try:
            return reader(raw)
        except GapTrackingError as exc:
            self.count("bad_messages")
            self.values["last_bad_message"] = str(exc)
            return None

    def head_mm(self, raw: bytes, previous: float | None) -> float | None:
        """The head position (mm) in a /welding_head/position message; ``previous``
        if the message is malformed or carries no finite value."""
        msg = self.read(wire.read_point_stamped, raw)
        return msg[2] / MM if msg is not None and math.isfinite(msg[2]) else previous

    def latency(self, seconds: float) -> None:
        """Record one processing latency sample."""
        if math.isfinite(seconds) and len(self._latency) < 100_000:
            self._latency.append(seconds)

    def publish(self) -> None:
        """Publish the status (counters, rates since the last one, latency percentiles)."""
        now = time.monotonic()
        dt = max(now - self._last_s, 1e-9)
        status = DiagnosticStatus(level=self.level, name=self.node.get_name(),
                                  message=self.message, hardware_id="gap_tracking")
        kv = [KeyValue(key=k, value=str(v)) for k, v in sorted(self.counts.items())]
        for k, v in sorted(self.counts.items()):
            rate = (v - self._last_counts.get(k, 0)) / dt
            kv.append(KeyValue(key=f"{k}_rate_hz", value=f"{rate:.1f}"))
        if self._latency:
            lat = sorted(self._latency)
            kv.append(KeyValue(key="latency_p50_ms", value=f"{1e3 * lat[len(lat) // 2]:.3f}"))
            kv.append(KeyValue(key="latency_p99_ms",
                               value=f"{1e3 * lat[int(0.99 * (len(lat) - 1))]:.3f}"))
            self._latency.clear()
        kv += [KeyValue(key=k, value=str(v)) for k, v in sorted(self.values.items())]
        status.values = kv
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.node.get_clock().now().to_msg()
        self.pub.publish(msg)
        self._last_counts = dict(self.counts)
        self._last_s = now


def make_executor() -> Any:
    """The executor of a node process: rclpy's EventsExecutor by default.

    Measured here on the whole graph at 1000 frames/s (README, "Real time"):
    the SingleThreadedExecutor's per-callback cost made the graph fall
    behind and drop frames; the EventsExecutor keeps up.
    ``GAP_TRACKING_EXECUTOR=single`` picks the SingleThreadedExecutor.
    """
    import os
    if os.environ.get("GAP_TRACKING_EXECUTOR", "events") == "single":
        from rclpy.executors import SingleThreadedExecutor
        return SingleThreadedExecutor()
    from rclpy.experimental import EventsExecutor
    return EventsExecutor()


def spin(executor: Any, stop: Callable[[], bool] = lambda: False) -> None:
    """Spin until the context shuts down (or ``stop()`` says so).

    A loop of ``spin_once`` rather than ``spin()``: the EventsExecutor of the
    Jazzy wheels never dispatches anything from ``spin()`` (a bare timer
    never fires), while ``spin_once`` works; the loop is the same for both
    executors.
    """
    while rclpy.ok() and not stop():
        executor.spin_once(timeout_sec=0.1)


DRAIN_MAX_S = 10.0


def run_nodes(factories: Sequence[Callable[[], Node]], args: list[str] | None = None,
              drained: Callable[[], bool] | None = None) -> int:
    """Create nodes, spin them on one executor until shutdown; the Jazzy main() pattern.

    A ConfigError while constructing (a refused parameter) logs one line and
    exits with code 2. With ``drained`` (the recorder), SIGINT and SIGTERM do
    not end the spin at once: it goes on until ``drained()`` is true (nothing
    left in the queues) or ``DRAIN_MAX_S`` has passed, so what was already
    sent still reaches the node.
    """
    import signal
    stop = [False]
    if drained is None:
        rclpy.init(args=args)
    else:
        from rclpy.signals import SignalHandlerOptions
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, lambda *_: stop.__setitem__(0, True))
    nodes: list[Node] = []
    code = 0
    try:
        for make in factories:
            nodes.append(make())
        executor = make_executor()
        for n in nodes:
            executor.add_node(n)
        # What start-up built lives as long as the node: take it out of the
        # collector's sight, so a full collection never walks it mid-stream.
        gc.collect()
        gc.freeze()
        spin(executor, lambda: stop[0])
        if drained is not None:
            deadline = time.monotonic() + DRAIN_MAX_S
            while rclpy.ok() and not drained() and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.05)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ConfigError, ValueError) as exc:
        import sys
        print(f"gap_tracking: refused parameter: {exc}", file=sys.stderr, flush=True)
        code = 2
    except Exception as exc:  # noqa: BLE001 - e.g. rclpy's InvalidParameterValueException
        import sys
        if type(exc).__name__.startswith("InvalidParameter") or "Parameter" in type(exc).__name__:
            print(f"gap_tracking: refused parameter: {exc}", file=sys.stderr, flush=True)
            code = 2
        else:
            raise
    finally:
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown()
    return code
