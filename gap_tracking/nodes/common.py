"""What every node shares: config sections as declared parameters, QoS, diagnostics, main()."""

from __future__ import annotations

import gc
import math
from array import array
import os
import sys
import time
from collections import deque
from dataclasses import MISSING, fields, replace
from typing import Any, Callable, Mapping, Sequence, TypeVar

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.clock import Clock, ClockType
from rclpy.time import Time
from rclpy.duration import Duration
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy)
from rclpy.qos_overriding_options import QoSOverridingOptions
from std_msgs.msg import Header

from gap_tracking import graph, topics, wire
from gap_tracking.errors import ConfigError, GapTrackingError
from gap_tracking.realtime import SCHED_ENV, TailAccount, apply_scheduling
from gap_tracking.servo.feedback import HeadHistory
from gap_tracking.units import MM, NS

T = TypeVar("T")
# A node keeps this many compute-time samples of a run for its closing summary (10 min at
# 2000 frames/s: 9.6 MB).
RUN_STAGE_SAMPLES = 1_200_000

# QoS, chosen on purpose:
# - The camera stream is RELIABLE with a 1000-deep queue (1 s of frames): replays
#   and regression runs must not lose frames to a stall of tens of milliseconds
#   (best-effort would drop them), and on one host reliability costs no
#   retransmissions. A camera driver that publishes BEST_EFFORT is met through the
#   QoS override parameters.
CAMERA_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
# - A live camera's stream (``camera_qos: sensor_data``, the measurement's default when
#   it is started on its own or beside a cell's driver): BEST_EFFORT, as REP 2003 asks of
#   a sensor's consumers, so it matches a driver that publishes either way; 100 deep
#   (0.1 s at 1000 frames/s), what a stall may leave behind (frames older than
#   max_frame_age_s are skipped anyway). The launcher asks for CAMERA_QOS when it runs
#   the replay itself (its lossless path: lock-step, regressions).
SENSOR_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                        reliability=ReliabilityPolicy.BEST_EFFORT,
                        durability=DurabilityPolicy.VOLATILE)
CAMERA_QOS_CHOICES = {"sensor_data": SENSOR_QOS, "reliable": CAMERA_QOS}


def camera_qos(node: Any) -> QoSProfile:
    """The camera subscription's profile, by the node's ``camera_qos`` parameter."""
    choice = declare_read_only(
        node, "camera_qos", "sensor_data", "the camera subscription: sensor_data "
        "(BEST_EFFORT, matches any driver) or reliable (lossless, a replay's)").value
    if choice not in CAMERA_QOS_CHOICES:
        raise ConfigError(f"camera_qos must be one of {', '.join(CAMERA_QOS_CHOICES)}, "
                          f"got {choice!r}")
    return CAMERA_QOS_CHOICES[choice]


# - Measurements and estimates: RELIABLE and 5000 deep (5 s of frames; a few
#   hundred bytes each), so the recorder and a lagging consumer see every
#   frame's value even when the 2 cores are busy for a while. VOLATILE, so a
#   robot cell's own (default-QoS) endpoints stay compatible.
STREAM_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5000,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
# - Commands: RELIABLE. The writer keeps the last 1000 (1 s at 1000 frames/s) to
#   re-send to a reader that missed some: the recorder, at nice 19 and behind on a
#   run's images, lost up to 280 of 2000 commands of a lock-step replay with only 10
#   kept. How far behind a reader may fall is the reader's own depth: the robot side
#   reads with ROBOT_QOS (below), the latest 10 (10 ms), so a robot interface that falls
#   behind gets the newest setpoints, never a backlog of old ones. An optional
#   deadline (command.deadline_s) lets the robot side detect a silent command node (a
#   requested-deadline-missed event).
COMMAND_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)


def command_qos(deadline_s: float) -> QoSProfile:
    """COMMAND_QOS, with a deadline of ``deadline_s`` (none for 0)."""
    if deadline_s <= 0:
        return COMMAND_QOS
    qos = QoSProfile(history=COMMAND_QOS.history, depth=COMMAND_QOS.depth,
                     reliability=COMMAND_QOS.reliability, durability=COMMAND_QOS.durability)
    qos.deadline = Duration(seconds=deadline_s)
    return qos


# - The head position: only the latest matters.
STATE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
ROBOT_QOS = STATE_QOS  # the robot side's command reader: the latest 10, as above
# - The end-of-stream notice: latched (TRANSIENT_LOCAL), so a late joiner still hears it.
END_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


def set_stamp(header: Any, ns: int, frame_id: str) -> None:
    """Fill a std_msgs/Header from integer nanoseconds."""
    header.stamp.sec = ns // NS
    header.stamp.nanosec = ns % NS
    header.frame_id = frame_id


def wire_stamp_ns(stamp: Any) -> int:
    """Integer nanoseconds of a builtin_interfaces/Time."""
    return int(stamp.sec) * NS + int(stamp.nanosec)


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


class Diagnostics:
    """About-1-Hz /diagnostics for one node, as diagnostic_updater does them.

    One DiagnosticStatus named ``"<node>: <task>"`` with the device it is about as
    ``hardware_id`` (``camera.hardware_id``, ``command.hardware_id``), the counters, their
    rates, latency percentiles and values. Its level is the node's own (``level``: OK,
    WARN, ERROR, as the byte constants of DiagnosticStatus), raised to WARN ("no input for
    N s", ``input_age_s``) while the node's input, after it had started, has stopped for
    longer than ``stale_s``. STALE is left to the aggregator: it is what a status that
    stopped coming is, and this one keeps coming.
    """

    def __init__(self, node: Node, task: str, hardware_id: str, period_s: float = 1.0,
                 stale_s: float = 1.0) -> None:
        self.node = node
        # diagnostic_updater's "<node>: <task>", the node with its namespace, so that the
        # graphs of two cells on one domain do not report under one name.
        self.name = f"{node.get_fully_qualified_name().lstrip('/')}: {task}"
        self.hardware_id = hardware_id
        self.stale_s = stale_s
        self.pub = node.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        self.counts: dict[str, int] = {}
        self.values: dict[str, Any] = {}
        self.level = DiagnosticStatus.OK
        self.message = "ok"
        self._last_counts: dict[str, int] = {}
        self._last_s = time.monotonic()
        self._latency: list[float] = []
        self._stage: list[float] = []  # the node's own compute time per message (s)
        self._run_stage = array("d")  # ... every sample of the run, for stage_summary()
        self._said_s: dict[str, float] = {}  # say(): when each key was last logged
        self.last_input_s = time.monotonic()
        self._had_input = False
        node.create_timer(period_s, self.publish)

    def count(self, key: str, n: int = 1) -> None:
        """Add n to a counter."""
        self.counts[key] = self.counts.get(key, 0) + n

    def received(self) -> None:
        """Note that an input message came (for ``quiet`` and the no-input warning)."""
        self.last_input_s = time.monotonic()
        self._had_input = True

    def quiet(self, seconds: float) -> bool:
        """No input message for ``seconds``."""
        return time.monotonic() - self.last_input_s > seconds

    def read(self, reader: Callable[[bytes], T], raw: bytes, work: bool = True) -> T | None:
        """``reader(raw)``, or None after counting a malformed message (the node goes on).

        ``work``: the message is work to finish before stopping (a frame, an
        estimate, a command), not state that keeps coming (the head position).
        """
        if work:
            self.received()
        try:
            return reader(raw)
        except GapTrackingError as exc:
            self.count("bad_messages")
            self.values["last_bad_message"] = str(exc)
            return None

    def head_sample(self, raw: bytes, history: HeadHistory) -> int | None:
        """Add the stamped position of a /welding_head/position message (m) to
        ``history`` (mm); its stamp, or None if the message is malformed."""
        msg = self.read(wire.read_point_stamped, raw, work=False)
        if msg is None:
            return None
        history.add(msg[0], msg[2] / MM)
        return msg[0]

    def head_at(self, history: HeadHistory, stamp_ns: int, fallback_mm: float) -> float:
        """The head position (mm) at a frame's stamp, ``fallback_mm`` while none is known;
        counts every frame that needed more than interpolation (``head_<source>``)."""
        at = history.at(stamp_ns)
        if at.source != "interpolated":
            self.count(f"head_{at.source}")
        return fallback_mm if at.position_mm is None else at.position_mm

    def say(self, key: str, level: str, text: str, every_s: float = 1.0) -> None:
        """Log ``text`` at ``level`` ("info", "warning", "error"), at most once every
        ``every_s`` for each ``key``. rclpy's own throttle (``throttle_duration_sec``)
        looks up its caller on every call, skipped or not: 0.9 ms a call on a slow
        machine, more than measuring the frame, so a stream of bad inputs would starve
        the node."""
        now_s = time.monotonic()
        if now_s - self._said_s.get(key, -math.inf) < every_s:
            return
        self._said_s[key] = now_s
        log = self.node.get_logger()  # one call site a severity: rclpy insists
        if level == "error":
            log.error(text)
        elif level == "warning":
            log.warning(text)
        else:
            log.info(text)

    def latency(self, seconds: float) -> None:
        """Record one processing latency sample."""
        if math.isfinite(seconds) and len(self._latency) < 100_000:
            self._latency.append(seconds)

    def stage(self, seconds: float) -> None:
        """Record the node's own compute time for one message: from taking it to having
        its result, before publishing (a message delivered in-process runs the next
        node inside the publish)."""
        if len(self._stage) < 100_000:
            self._stage.append(seconds)
        if len(self._run_stage) < RUN_STAGE_SAMPLES:
            self._run_stage.append(seconds)

    def stage_summary(self) -> str | None:
        """The node's own compute time per message over the whole run (p50, p99, max),
        one line; None when it computed none."""
        if not self._run_stage:
            return None
        ms = np.asarray(self._run_stage) * 1e3
        return (f"stage time ({self.name}): p50 {np.percentile(ms, 50):.3f} ms, p99 "
                f"{np.percentile(ms, 99):.3f} ms, max {ms.max():.3f} ms over {ms.size} "
                "messages (its own compute; the latency line has the frame's whole trip)")

    def publish(self) -> None:
        """Publish the status (counters, rates since the last one, latency percentiles)."""
        now = time.monotonic()
        dt = max(now - self._last_s, 1e-9)
        level, message = self.level, self.message
        quiet = self._had_input and self.quiet(self.stale_s)
        if quiet:
            level = max(level, DiagnosticStatus.WARN)
            message = f"no input for {now - self.last_input_s:.1f} s; {message}"
        status = DiagnosticStatus(level=level, name=self.name, message=message,
                                  hardware_id=self.hardware_id)
        kv = [KeyValue(key=k, value=str(v)) for k, v in sorted(self.counts.items())]
        if quiet:
            kv.append(KeyValue(key="input_age_s", value=f"{now - self.last_input_s:.1f}"))
        for k, v in sorted(self.counts.items()):
            rate = (v - self._last_counts.get(k, 0)) / dt
            kv.append(KeyValue(key=f"{k}_rate_hz", value=f"{rate:.1f}"))
        if self._latency:
            lat = sorted(self._latency)
            kv.append(KeyValue(key="latency_p50_ms", value=f"{1e3 * lat[len(lat) // 2]:.3f}"))
            kv.append(KeyValue(key="latency_p99_ms",
                               value=f"{1e3 * lat[int(0.99 * (len(lat) - 1))]:.3f}"))
            kv.append(KeyValue(key="latency_max_ms", value=f"{1e3 * lat[-1]:.3f}"))
            self._latency.clear()
        if self._stage:
            st = np.asarray(self._stage) * 1e3
            kv += [KeyValue(key="stage_p50_ms", value=f"{np.percentile(st, 50):.3f}"),
                   KeyValue(key="stage_p99_ms", value=f"{np.percentile(st, 99):.3f}"),
                   KeyValue(key="stage_max_ms", value=f"{st.max():.3f}")]
            self._stage.clear()
        kv += [KeyValue(key=k, value=str(v)) for k, v in sorted(self.values.items())]
        status.values = kv
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.node.get_clock().now().to_msg()
        self.pub.publish(msg)
        self._last_counts = dict(self.counts)
        self._last_s = now


CLOCK_OFF_NS = NS  # an input this far behind the system clock is not late: its stamp is off
SAY_EVERY_S = 5.0  # a node says it skips inputs at most this often


class FrameAgeGuard:
    """``max_frame_age_s`` of a tracker node (0: off), for live frames stamped on the
    system clock: an input (a frame, a measurement) older than that when the node takes
    it is skipped and counted (``stale_<what>``), neither processed nor passed on.

    A tracker that cannot take every frame then works on the newest instead of a
    queue of old ones: a command from a frame 100 ms old steers where the gap was,
    not where it is. Bags and lock-step runs carry frame time, not the system clock:
    there it stays 0. An input more than ``CLOCK_OFF_NS`` old means the camera stamps
    on another clock; that is logged as such.
    """

    def __init__(self, node: "GapTrackingNode", diag: "Diagnostics", what: str) -> None:
        max_age_s = float(declare_read_only(
            node, "max_frame_age_s", 0.0, "live camera (stamps on the node's clock): skip "
            "an input older than this (s) when it is taken; 0: take every one").value)
        if not (math.isfinite(max_age_s) and max_age_s >= 0):
            raise ConfigError(f"max_frame_age_s must be >= 0, got {max_age_s}")
        self.max_ns = int(max_age_s * NS)
        self.node, self.diag, self.what = node, diag, what
        self.counter = f"stale_{what}"
        self.taken = self.skipped = 0

    def stale(self, raw: bytes) -> bool:
        """Whether the stamped message ``raw`` is too old to act on: counted, and skipped."""
        if not self.max_ns or len(raw) < 12:
            return False
        self.taken += 1
        age_ns = self.node.now_ns() - wire.stamp_of(raw)
        if age_ns <= self.max_ns:
            return False
        self.skipped += 1
        self.diag.count(self.counter)
        self.diag.values["last_stale_age_ms"] = f"{age_ns / 1e6:.1f}"
        if age_ns > CLOCK_OFF_NS:
            self.diag.say("clock_off", "error", f"input stamped {age_ns / NS:.1f} s before the "
                          "system clock: the camera does not stamp on this clock (sync it, or "
                          "set max_frame_age_s 0)", SAY_EVERY_S)
        else:
            self.diag.say("stale", "warning", f"skipped a {self.what[:-1]} {age_ns / 1e6:.1f} ms "
                          f"old (max_frame_age_s {self.max_ns / 1e6:g} ms): this node is slower "
                          "than its input", SAY_EVERY_S)
        return True

    def report(self) -> None:
        """Log how many inputs were skipped as too old, if any."""
        if self.skipped:
            self.node.get_logger().info(
                f"skipped {self.skipped} of {self.taken} {self.what}, older than "
                f"max_frame_age_s ({self.max_ns / 1e6:g} ms) when taken")


class LocalBus:
    """Delivery between the nodes of one process without DDS: ROS 2's intra-process
    communication, which rclpy lacks.

    In a process that runs several nodes (``nodes.group``: the cell and single
    deployments), a subscription to a topic that a node of the same process writes
    is served in the process: the writer's ``publish`` calls the reader's callback
    with the same CDR bytes, then sends the message on DDS to the other processes
    (the recorder, a robot cell). Frame -> measurement -> estimate -> command then
    runs inside one callback, and the command leaves after one DDS write instead of
    four round trips through the executor.

    A writer made with ``out_first`` (the commands: they leave for the robot) sends
    on DDS first and serves the readers of its process after the delivery under way
    has returned. A reader served in the process hears only the writers of its
    process on that topic. A callback is never re-entered: a message for a callback that is still
    running waits until the outermost delivery returns. Subscriptions created with
    ``local=False`` always stay on DDS (the camera replay's: it paces itself on its
    executor's timers).
    """

    def __init__(self) -> None:
        self.enabled = False
        self.writers: dict[str, list["LocalPublisher"]] = {}
        # By resolved topic name; each reader with the topic's name in the code.
        self.readers: dict[str, list[tuple["Readiness", Any, Callable[[bytes], None],
                                           str]]] = {}
        self._active: set[Callable[[bytes], None]] = set()
        self._deferred: deque[tuple[Callable[[bytes], None], bytes]] = deque()
        self.sim_nodes: list[Any] = []  # the process's nodes on use_sim_time, once bound

    def bind(self) -> list[str]:
        """Serve in the process every local subscription whose topic a node of this
        process writes; the topics so bound."""
        bound = []
        for topic, readers in self.readers.items():
            writers = self.writers.get(topic)
            if not writers:
                continue
            for readiness, sub, callback, name in readers:
                on_sim = getattr(readiness.node, "sim_time", None)  # a GapTrackingNode's
                if on_sim is not None and on_sim() and readiness.node not in self.sim_nodes:
                    self.sim_nodes.append(readiness.node)
                readiness.node.destroy_subscription(sub)
                readiness.local_writers[name] = len(writers)
                for w in writers:
                    w.local.append(callback)
                    w.readiness.local_readers[w.topic] = \
                        w.readiness.local_readers.get(w.topic, 0) + 1
            bound.append(topic)
        self.readers.clear()
        return sorted(bound)

    def tick_clock(self, stamp_ns: int) -> None:
        """A frame at ``stamp_ns`` is about to be served in the process: its nodes on
        ``use_sim_time`` take that time now, as /clock would give it, since they hear the
        frame inside the publish, before their executor runs the /clock callback."""
        if self.sim_nodes:
            now = Time(nanoseconds=stamp_ns, clock_type=ClockType.ROS_TIME)
            for node in self.sim_nodes:
                node.get_clock().set_ros_time_override(now)

    def deliver(self, callbacks: list[Callable[[bytes], None]], raw: bytes) -> None:
        """Call each callback with the message, depth first, none re-entered."""
        for callback in callbacks:
            if callback in self._active:
                self._deferred.append((callback, raw))
                continue
            self._active.add(callback)
            try:
                callback(raw)
            finally:
                self._active.discard(callback)
        while self._deferred and not self._active:
            callback, raw = self._deferred.popleft()
            self.deliver([callback], raw)

    def later(self, callbacks: list[Callable[[bytes], None]], raw: bytes) -> None:
        """Call each callback with the message once the delivery under way has returned
        (now, if none is)."""
        self._deferred.extend((callback, raw) for callback in callbacks)
        if not self._active:
            self.deliver([], raw)


LOCAL_BUS = LocalBus()


class LocalPublisher:
    """A DDS publisher of CDR bytes that first serves the readers of its process
    (``LocalBus``); ``pub`` is the rclpy publisher."""

    __slots__ = ("pub", "topic", "readiness", "local", "out_first")

    def __init__(self, pub: Any, topic: str, readiness: "Readiness", out_first: bool) -> None:
        self.pub = pub
        self.topic = topic
        self.readiness = readiness
        self.out_first = out_first
        self.local: list[Callable[[bytes], None]] = []

    def delivered(self, timeout_s: float) -> bool:
        """Wait until every reliable reader has acknowledged what was sent (at most
        ``timeout_s``): a last message before the process exits is not lost with it."""
        return bool(self.pub.wait_for_all_acked(Duration(nanoseconds=int(timeout_s * 1e9))))

    def publish(self, raw: bytes) -> None:
        """Deliver to the process's readers, then send on DDS (``out_first``: send,
        then deliver once the delivery under way has returned)."""
        if not self.local:
            self.pub.publish(raw)
        elif self.out_first:
            self.pub.publish(raw)
            LOCAL_BUS.later(self.local, raw)
        else:
            LOCAL_BUS.deliver(self.local, raw)
            self.pub.publish(raw)


# Every data endpoint's QoS can be changed at start by the standard ROS 2 parameters
# qos_overrides.<topic>.<publisher|subscription>.<reliability|history|depth|durability>
# (e.g. a camera driver that publishes BEST_EFFORT: the measurement's subscription to it).
QOS_OVERRIDES = QoSOverridingOptions.with_default_policies()


class Readiness:
    """Says on topics.GRAPH_READY when this node's endpoints are matched in DDS.

    The ROS graph (``count_subscribers``) knows an endpoint exists before the
    writer and the reader have matched each other in DDS; a frame published
    in between is lost to that reader. So each node counts DDS matches itself:
    readers per publisher (``expect_readers``, "topic:n") and writers per
    subscription (``expect_writers``), both set by the launcher, and while
    all are met it publishes its name on GRAPH_READY, ten times a second. The
    replay starts once every node it waits for (``wait_ready``) has said so.
    """

    def __init__(self, node: Node, role: str | None = None,
                 modes: Mapping[str, Any] | None = None) -> None:
        self.node = node
        # A node of the graph (``role``: its name in gap_tracking.graph) creates a data
        # endpoint only where the graph's table says, with ``modes`` its parameter values.
        self.role, self.modes = role, dict(modes or {})
        self.readers = topic_counts(declare_read_only(node, "expect_readers", [""]).value)
        self.writers = topic_counts(declare_read_only(node, "expect_writers", [""]).value)
        self.matched_readers: dict[str, int] = {}
        self.matched_writers: dict[str, int] = {}
        self.local_readers: dict[str, int] = {}  # served in the process (LocalBus)
        self.local_writers: dict[str, int] = {}
        self.pub = node.create_publisher(Header, topics.relative(topics.GRAPH_READY), 10)
        self.gate: Callable[[], bool] | None = None  # a further condition of the node's own
        # On the steady clock: under use_sim_time no /clock comes before the first frame,
        # and the first frame waits for this.
        self._timer = node.create_timer(0.1, self._announce,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))

    def publisher(self, msg_type: type, topic: str, qos: QoSProfile,
                  out_first: bool = False,
                  deadline_missed: Callable[[Any], None] | None = None
                  ) -> LocalPublisher | None:
        """A publisher of CDR bytes whose matched readers are counted; it also serves
        the readers of its process (``LocalBus``), after DDS with ``out_first``;
        ``deadline_missed`` is called when a deadline of ``qos`` passed without a message.
        None when the graph's table has this node not publish the topic in its modes."""
        if not self._in_graph(topic, True):
            return None
        events = PublisherEventCallbacks(
            matched=lambda info: self.matched_readers.__setitem__(topic, info.current_count),
            deadline=deadline_missed)
        dds = self.node.create_publisher(msg_type, topics.relative(topic), qos,
                                         event_callbacks=events,
                                         qos_overriding_options=QOS_OVERRIDES)
        pub = LocalPublisher(dds, topic, self, out_first)
        # In-process delivery by the resolved name: namespaces and remaps apply to it too.
        LOCAL_BUS.writers.setdefault(dds.topic_name, []).append(pub)
        return pub

    def subscription(self, msg_type: type, topic: str, callback: Callable[[bytes], None],
                     qos: QoSProfile, local: bool = True) -> Any:
        """A raw (CDR bytes) subscription whose matched writers are counted; with
        ``local``, served in the process when a node of it writes the topic. None when
        the graph's table has this node not subscribe the topic in its modes."""
        if not self._in_graph(topic, False):
            return None
        events = SubscriptionEventCallbacks(
            matched=lambda info: self.matched_writers.__setitem__(topic, info.current_count))
        sub = self.node.create_subscription(msg_type, topics.relative(topic), callback, qos,
                                            raw=True, event_callbacks=events,
                                            qos_overriding_options=QOS_OVERRIDES)
        if local:
            LOCAL_BUS.readers.setdefault(sub.topic_name, []).append((self, sub, callback,
                                                                     topic))
        return sub

    def _in_graph(self, topic: str, publishes: bool) -> bool:
        return self.role is None or graph.creates(self.role, topic, publishes, self.modes)

    def missing(self) -> list[str]:
        """What is not matched yet, e.g. ['/gap/measurement readers 1/2']; a reader or
        writer served in the process counts as matched."""
        def have(matched: dict[str, int], local: dict[str, int], t: str) -> int:
            return matched.get(t, 0) + local.get(t, 0)
        out = [f"{t} readers {have(self.matched_readers, self.local_readers, t)}/{n}"
               for t, n in self.readers.items()
               if have(self.matched_readers, self.local_readers, t) < n]
        return out + [f"{t} writers {have(self.matched_writers, self.local_writers, t)}/{n}"
                      for t, n in self.writers.items()
                      if have(self.matched_writers, self.local_writers, t) < n]

    def _announce(self) -> None:
        if not self.missing() and (self.gate is None or self.gate()):
            self.pub.publish(Header(frame_id=self.node.get_name()))


def topic_counts(items: Sequence[str]) -> dict[str, int]:
    """{topic: n} from parameters like "/topic:n" ("/topic" alone: n = 1; "" skipped)."""
    out = {}
    for item in items:
        name, sep, n = item.rpartition(":")
        if item:
            out[name if sep else item] = int(n) if sep else 1
    return out


def make_executor() -> Any:
    """The executor of a node process: rclpy's EventsExecutor by default.

    Measured here on the whole graph at 1000 frames/s (docs/benchmarks.md):
    the SingleThreadedExecutor's per-callback cost made the graph fall
    behind and drop frames; the EventsExecutor keeps up.
    ``GAP_TRACKING_EXECUTOR=single`` picks the SingleThreadedExecutor.
    """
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


INTRA_PROCESS_ENV = "GAP_TRACKING_INTRA_PROCESS"  # "0": every message through DDS
DRAIN_MAX_S = 10.0  # on stop, a node works off its queues for at most this long
QUIET_S = 0.3  # ... and is done once no message has come for this long
_STOP = [False]


def request_stop() -> None:
    """End the spin of this process's nodes (after they have worked off their queues)."""
    _STOP[0] = True


class GapTrackingNode:
    """The contract between a node of this package and ``run_nodes``: a mixin, listed
    before rclpy's ``Node`` (or ``LifecycleNode``) among a node class's bases.

    ``diag`` (Diagnostics) tells when the node's input has gone quiet; ``on_stop()``
    runs once when the spin ends, before the drain, ``on_drained()`` after it;
    ``exit_code`` is what the process exits with (0 unless a node sets another, e.g. a
    replay that failed).
    """

    diag: "Diagnostics"
    exit_code: int = 0

    def on_stop(self) -> None:
        """Called once when the spin ends (nothing by default)."""

    def on_drained(self) -> None:
        """Called once after the drain, when the node has taken its last message (nothing
        by default; e.g. a last report of what it did)."""

    def drained(self) -> bool:
        """Nothing left to do: no input message for QUIET_S."""
        return self.diag.quiet(QUIET_S)

    def now_ns(self) -> int:
        """Now on this node's clock (ns): the system clock, or with ``use_sim_time`` the
        ROS time of /clock (a replay's bag time). The frames' ages, the command node's
        watchdog and latency figures, the simulated axis and the recorder's log times read
        it."""
        if not self.sim_time():
            return time.time_ns()
        return self.get_clock().now().nanoseconds  # type: ignore[attr-defined]

    def steady_s(self) -> float:
        """A clock for intervals (s): monotonic, or with ``use_sim_time`` the ROS time, so
        a paused replay is no silence."""
        if not self.sim_time():
            return time.monotonic()
        return self.now_ns() * 1e-9

    def sim_time(self) -> bool:
        """Whether this node runs on /clock (``use_sim_time``, read once)."""
        known = self.__dict__.get("_sim_time")
        if known is None:
            known = bool(self.get_parameter("use_sim_time").value)  # type: ignore[attr-defined]
            self.__dict__["_sim_time"] = known
        return known


class ManagedWork:
    """The lifecycle of a tracker node whose config is read and kernels warmed when it is
    built (a bad parameter fails the start, naming it), a mixin before rclpy's
    ``LifecycleNode``: configure and cleanup have nothing left to do, activate starts the
    work (the node then publishes), deactivate stops it (what comes meanwhile is counted
    as ``inactive_inputs`` and dropped). ``autostart`` (true: a plain ``ros2 run``)
    configures and activates it at start; false leaves that to a lifecycle manager
    (``~/change_state``)."""

    active = False

    def manage(self, what: str) -> None:
        """Declare ``autostart`` and, if set, bring the node up now."""
        self._work = what
        if declare_read_only(self, "autostart", True, "configure and activate at start "
                             "(false: a lifecycle manager does)").value:
            self.trigger_configure()  # type: ignore[attr-defined]
            self.trigger_activate()  # type: ignore[attr-defined]

    def on_configure(self, state: Any) -> Any:
        """Built and warmed already: nothing to load."""
        from rclpy.lifecycle import TransitionCallbackReturn
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: Any) -> Any:
        """Take inputs and publish from now on."""
        from rclpy.lifecycle import TransitionCallbackReturn
        self.active = True
        self.get_logger().info(f"active: {self._work}")  # type: ignore[attr-defined]
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: Any) -> Any:
        """Publish nothing until activated again."""
        from rclpy.lifecycle import TransitionCallbackReturn
        self.active = False
        self.get_logger().info(f"inactive: no {self._work}")  # type: ignore[attr-defined]
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: Any) -> Any:
        """Back to unconfigured."""
        from rclpy.lifecycle import TransitionCallbackReturn
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: Any) -> Any:
        """Finalized."""
        from rclpy.lifecycle import TransitionCallbackReturn
        self.active = False
        return TransitionCallbackReturn.SUCCESS

    def inactive(self, diag: "Diagnostics") -> bool:
        """Whether an input must be dropped (the node is not active): counted."""
        if self.active:
            return False
        diag.count("inactive_inputs")
        return True


def run_nodes(factories: Sequence[Callable[[], GapTrackingNode]],
              args: list[str] | None = None) -> int:
    """Create nodes, spin them on one executor until stopped; the Jazzy main() pattern.

    A parameter rclpy refuses, or one of the package's own errors while
    constructing (a parameter out of range, a bad bag), logs one line and exits
    with code 2. SIGINT, SIGTERM or ``request_stop()`` end the spin
    gracefully: each node's ``on_stop()`` (if any) runs, then the executor
    goes on until every node is ``drained`` (at most ``DRAIN_MAX_S``), so
    what upstream had already sent is still measured, filtered, commanded
    and recorded. The launcher stops upstream first, so nothing new comes.
    """
    import signal
    from rclpy.signals import SignalHandlerOptions
    apply_scheduling(os.environ.get(SCHED_ENV, ""))  # before rclpy starts its threads
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: request_stop())
    nodes: list[Any] = []  # GapTrackingNode and rclpy Node both
    code = 0
    try:
        for make in factories:
            nodes.append(make())
        if len(nodes) > 1 and os.environ.get(INTRA_PROCESS_ENV, "1") != "0":
            LOCAL_BUS.bind()
        else:
            LOCAL_BUS.readers.clear()
        executor = make_executor()
        for n in nodes:
            executor.add_node(n)
        # What start-up built lives as long as the node: take it out of the
        # collector's sight, so a full collection never walks it mid-stream.
        gc.collect()
        gc.freeze()
        tail = TailAccount()
        tail.start()
        spin(executor, lambda: _STOP[0])
        tail.stop()
        for n in nodes:
            n.on_stop()
        deadline = time.monotonic() + DRAIN_MAX_S
        while rclpy.ok() and not all(n.drained() for n in nodes) and \
                time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        for n in nodes:
            n.on_drained()
            line = n.diag.stage_summary() if hasattr(n, "diag") else None
            if line:
                n.get_logger().info(line)
        if nodes:
            nodes[0].get_logger().info(f"{'+'.join(n.get_name() for n in nodes)}: "
                                       f"{tail.line()}")
        # A reliable writer that goes away takes what its readers have not yet
        # acknowledged with it (a lagging recorder lost the last 100 ms of frames):
        # wait until every message sent has reached every matched reader.
        for n in nodes:
            for pub in n.publishers:
                pub.wait_for_all_acked(Duration(seconds=max(deadline - time.monotonic(), 1.0)))
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ParameterException as exc:  # rclpy refused a parameter (type, range, name)
        print(f"gap_tracking: refused parameter: {exc}", file=sys.stderr, flush=True)
        code = 2
    except GapTrackingError as exc:  # our own checks: a bad parameter value, bag, weights
        print(f"gap_tracking: cannot start: {exc}", file=sys.stderr, flush=True)
        code = 2
    finally:
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown()
    return code or max((n.exit_code for n in nodes), default=0)
