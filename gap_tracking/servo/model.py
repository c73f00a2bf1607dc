"""A lateral servo axis: dead time, first-order lag, velocity and travel limits.

Input: a velocity command (mm/s) or an absolute offset setpoint (mm), each
with the time it was sent. The axis sees a command ``dead_time_s`` later
(the robot interface cycle), follows it with a first-order lag
(``time_constant_s``), never faster than ``max_velocity_mm_s`` nor past
``travel_mm``. ``step`` advances it to a given time in fixed sub-steps.
Like a real robot's correction interface (KUKA RSI, ABB EGM), it stops on
its own when the commands stop: ``command_timeout_s`` after the last command
was sent it holds still (velocity 0) until the next one, and says so
(``timed_out``).
"""

from __future__ import annotations

import math
from collections import deque

from gap_tracking.config import ServoParams


class ServoAxis:
    """The simulated axis; times in seconds, positions in mm."""

    def __init__(self, params: ServoParams) -> None:
        self.params = params
        self.reset()

    def reset(self, position_mm: float = 0.0) -> None:
        """At rest at ``position_mm``, no pending commands."""
        self.position_mm = position_mm
        self.velocity_mm_s = 0.0
        self.time_s: float | None = None
        self._queue: deque[tuple[float, str, float]] = deque()
        self._mode, self._value = "velocity", 0.0
        self._last_sent_s: float | None = None
        self.timed_out = False

    def command_velocity(self, sent_s: float, velocity_mm_s: float) -> None:
        """A velocity command sent at ``sent_s``."""
        if math.isfinite(velocity_mm_s):
            self._queue.append((sent_s + self.params.dead_time_s, "velocity", velocity_mm_s))
            self._last_sent_s = sent_s

    def command_offset(self, sent_s: float, offset_mm: float) -> None:
        """An absolute offset setpoint sent at ``sent_s``."""
        if math.isfinite(offset_mm):
            self._queue.append((sent_s + self.params.dead_time_s, "offset", offset_mm))
            self._last_sent_s = sent_s

    def step(self, now_s: float) -> float:
        """Advance to ``now_s``; returns the position (mm)."""
        if self.time_s is None:
            self.time_s = now_s
        p = self.params
        sub = p.substep_s
        while self.time_s < now_s - 1e-12:
            h = min(sub, now_s - self.time_s)
            t = self.time_s + h
            while self._queue and self._queue[0][0] <= t:
                _, self._mode, self._value = self._queue.popleft()
            timeout = p.command_timeout_s
            self.timed_out = bool(timeout) and self._last_sent_s is not None and \
                t - self._last_sent_s > timeout + p.dead_time_s
            if self.timed_out:
                self._mode, self._value = "velocity", 0.0
            if self._mode == "velocity":
                target_v = self._value
            else:  # position loop: a P controller whose bandwidth is the lag's
                target_v = (self._value - self.position_mm) / max(p.time_constant_s, h)
            alpha = h / (p.time_constant_s + h)
            v = self.velocity_mm_s + alpha * (target_v - self.velocity_mm_s)
            v = max(-p.max_velocity_mm_s, min(p.max_velocity_mm_s, v))
            x = self.position_mm + v * h
            if abs(x) > p.travel_mm:
                x, v = math.copysign(p.travel_mm, x), 0.0
            self.position_mm, self.velocity_mm_s, self.time_s = x, v, t
        return self.position_mm
