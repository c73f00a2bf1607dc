"""Offset command law: PI on the estimated deviation, with deadband, limits and a watchdog.

The camera rides on the head, so the deviation d (gap - beam) is measured
relative to where the head is; moving the head by dh lowers d by dh. The law
commands a lateral velocity (mm/s):

    v = kp * d + ki * integral(d dt)      (0 inside the deadband)

then limits its rate of change (acceleration), its size (velocity) and the
offset it leads to (travel). The integral term removes the lag on a ramp.
v is the moveit_servo style (TwistStamped). The absolute offset setpoint
(mm; the KUKA RSI / ABB EGM path-correction style) is, when the head's
position is known, where the gap is: head + offset_gain * d, moved no faster
than the velocity limit; without head feedback it is the integral of v.
Setpoint control does not wind up over the interface's dead time: the
setpoint is the gap's position, however late the head gets there.

Watchdog: when no valid estimate has arrived for ``watchdog_s``, the output
goes to zero velocity with the offset held, until good estimates return.
Whatever the input (NaN, huge, late), the output stays inside the limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from gap_tracking.config import CommandParams


@dataclass(frozen=True)
class Command:
    """One command: velocity (mm/s), absolute offset setpoint (mm), state."""

    velocity_mm_s: float
    offset_mm: float
    state: str  # "tracking", "deadband", "disabled", "watchdog", "waiting"


class OffsetController:
    """The command law; call ``update`` per estimate and ``tick`` when none arrives."""

    def __init__(self, params: CommandParams) -> None:
        self.params = params
        self.enabled = True
        self.reset()

    def reset(self, offset_mm: float = 0.0) -> None:
        """Zero velocity and integral; the offset starts at ``offset_mm``."""
        self.offset_mm = offset_mm
        self.velocity_mm_s = 0.0
        self.integral_mm_s = 0.0
        self.last_good_s: float | None = None
        self.last_s: float | None = None
        self.state = "waiting"

    def _limited(self, target_mm_s: float, dt_s: float) -> float:
        p = self.params
        dv = max(-p.max_accel_mm_s2 * dt_s, min(p.max_accel_mm_s2 * dt_s,
                                                target_mm_s - self.velocity_mm_s))
        v = max(-p.max_velocity_mm_s, min(p.max_velocity_mm_s, self.velocity_mm_s + dv))
        # Travel: never command past the offset limit.
        nxt = self.offset_mm + v * dt_s
        if abs(nxt) > p.max_offset_mm:
            v = (math.copysign(p.max_offset_mm, nxt) - self.offset_mm) / dt_s if dt_s > 0 else 0.0
            v = max(-p.max_velocity_mm_s, min(p.max_velocity_mm_s, v))
        return v

    def _advance(self, target_mm_s: float, now_s: float, state: str) -> Command:
        dt = 0.0 if self.last_s is None else max(0.0, min(now_s - self.last_s, 0.1))
        self.last_s = now_s
        v = self._limited(target_mm_s, dt) if dt > 0 else 0.0
        nxt = self.offset_mm + v * dt
        self.velocity_mm_s = v
        self.offset_mm = max(-self.params.max_offset_mm, min(self.params.max_offset_mm, nxt))
        self.state = state
        return Command(v, self.offset_mm, state)

    def update(self, deviation_mm: float, now_s: float, head_mm: float | None = None
               ) -> Command:
        """A new estimate of the deviation (mm; NaN = invalid) at time ``now_s`` (s),
        with the head's lateral position (mm) when it is known."""
        p = self.params
        if not self.enabled:
            self.integral_mm_s = 0.0
            return self._advance(0.0, now_s, "disabled")
        if not math.isfinite(deviation_mm):
            return self.tick(now_s)
        self.last_good_s = now_s
        dt = 0.0 if self.last_s is None else max(0.0, min(now_s - self.last_s, 0.1))
        error = 0.0 if abs(deviation_mm) <= p.deadband_mm else deviation_mm
        self.integral_mm_s += p.ki_per_s2 * error * dt
        limit = p.max_velocity_mm_s
        self.integral_mm_s = max(-limit, min(limit, self.integral_mm_s))  # anti-windup
        target = p.kp_per_s * error + self.integral_mm_s
        state = "tracking" if error else "deadband"
        if head_mm is None or not math.isfinite(head_mm):
            return self._advance(target, now_s, state)
        # Setpoint law: the gap's position, slew-limited.
        self.last_s = now_s
        goal = max(-p.max_offset_mm, min(p.max_offset_mm, head_mm + p.offset_gain * error))
        step = p.max_velocity_mm_s * dt if dt > 0 else 0.0
        self.offset_mm = max(self.offset_mm - step, min(self.offset_mm + step, goal))
        self.velocity_mm_s = self._limited(target, dt) if dt > 0 else 0.0
        self.state = state
        return Command(self.velocity_mm_s, self.offset_mm, state)

    def tick(self, now_s: float) -> Command:
        """No (valid) estimate now: hold the command, or stop once the watchdog expires."""
        if self.last_good_s is None or now_s - self.last_good_s > self.params.watchdog_s:
            self.integral_mm_s = 0.0
            self.velocity_mm_s = 0.0
            self.last_s = now_s
            self.state = "watchdog" if self.last_good_s is not None else "waiting"
            return Command(0.0, self.offset_mm, self.state)
        return self._advance(self.velocity_mm_s, now_s, self.state)
