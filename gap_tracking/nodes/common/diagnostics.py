"""A node's /diagnostics status, its counters and its rate-limited log lines."""

from __future__ import annotations

import math
import time
from array import array
from typing import Any, Callable, TypeVar

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node

from gap_tracking import topics
from gap_tracking.errors import GapTrackingError

T = TypeVar("T")
# A node keeps this many compute-time samples of a run for its closing summary (10 min at
# 2000 frames/s: 9.6 MB).
RUN_STAGE_SAMPLES = 1_200_000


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
        self.last_input_s = self.last_work_s = time.monotonic()
        self._had_input = False
        node.create_timer(period_s, self.publish)

    def count(self, key: str, n: int = 1) -> None:
        """Add n to a counter."""
        self.counts[key] = self.counts.get(key, 0) + n

    def received(self, work: bool = True) -> None:
        """Note that an input message came (for the no-input warning); ``work``: one to
        finish before stopping (for ``quiet``), not a repeat of the same state."""
        self.last_input_s = time.monotonic()
        self._had_input = True
        if work:
            self.last_work_s = self.last_input_s

    def quiet(self, seconds: float) -> bool:
        """No input message that was work for ``seconds``."""
        return time.monotonic() - self.last_work_s > seconds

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

    def stage_figures(self) -> dict[str, float] | None:
        """The node's own compute time per message over the whole run (``p50_ms``,
        ``p99_ms``, ``max_ms``, ``messages``); None when it computed none."""
        if not self._run_stage:
            return None
        ms = np.asarray(self._run_stage) * 1e3
        return {"p50_ms": float(np.percentile(ms, 50)), "p99_ms": float(np.percentile(ms, 99)),
                "max_ms": float(ms.max()), "messages": int(ms.size)}

    def stage_summary(self) -> str | None:
        """``stage_figures`` as one line; None when it computed none."""
        f = self.stage_figures()
        if f is None:
            return None
        return (f"stage time ({self.name}): p50 {f['p50_ms']:.3f} ms, p99 "
                f"{f['p99_ms']:.3f} ms, max {f['max_ms']:.3f} ms over {f['messages']} "
                "messages (its own compute; the latency line has the frame's whole trip)")

    def publish(self) -> None:
        """Publish the status (counters, rates since the last one, latency percentiles)."""
        now = time.monotonic()
        dt = max(now - self._last_s, 1e-9)
        level, message = self.level, self.message
        quiet = self._had_input and now - self.last_input_s > self.stale_s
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
