"""Skipping live inputs too old to act on (``max_frame_age_s``)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from gap_tracking import wire
from gap_tracking.errors import ConfigError
from gap_tracking.nodes.common.diagnostics import Diagnostics
from gap_tracking.nodes.common.params import declare_read_only
from gap_tracking.units import NS

if TYPE_CHECKING:
    from gap_tracking.nodes.common.process import GapTrackingNode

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


class ExposureCount:
    """The exposures of a camera at a fixed frame period, as seen by the frames a node
    takes: ``missed`` counts the exposures between two frames taken (by their stamps) that
    never reached it (dropped by the camera or its driver, or replaced in the node's
    one-deep queue by a newer frame while it was busy); ``span`` the frames taken and the
    exposures missed. A stamp not after the newest starts over from it (a camera
    restarted, a replay looped back)."""

    def __init__(self, period_ns: int) -> None:
        self.period_ns = max(int(period_ns), 1)
        self.missed = 0
        self.span = 0
        self._newest: int | None = None

    def take(self, stamp_ns: int) -> int:
        """One frame taken; the exposures missed since the one before (0: none)."""
        newest, self._newest = self._newest, stamp_ns
        if newest is None or stamp_ns <= newest:
            self.span += 1
            return 0
        steps = max(round((stamp_ns - newest) / self.period_ns), 1)
        self.span += steps
        self.missed += steps - 1
        return steps - 1
