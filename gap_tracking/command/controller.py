"""Offset command law: aim where the gap will be, inside velocity, acceleration and travel limits.

The camera rides on the head, so a frame shows the deviation d (gap - beam)
relative to where the head was *when the frame was exposed*. The gap's
position in the path frame at that stamp is therefore

    g(stamp) = head(stamp) + d(stamp)

whatever the latency since. By the time a command takes effect the gap has
moved on: the command leaves ``age_s`` after the exposure and the robot
interface acts ``lead_dead_time_s`` later. The setpoint is the gap's
predicted position then:

    goal = g + seam_rate * (age_s + lead_dead_time_s)

``update_path`` takes g from the estimator (``/gap/path_position``: the head
position it filtered the frame at + its estimate), so estimate and aim use
the same head position. ``update`` builds it itself from the deviation and
the stamped head feedback, as g = head(stamp) + offset_gain * d, only for
frames whose head position is already known (never extrapolating the head,
whose motion is the loop's own), and predicts over the feedback's lag behind
the frame as well. The seam rate (mm/s) is the least-squares slope of g over
the last ``rate_window_frames`` frames (0 when the positions do not lie on a
line within ``rate_fit_max_rms_mm``), limited to ``max_seam_rate_mm_s``: a
step in the seam is met rather than extrapolated. The absolute offset
setpoint (mm; the KUKA RSI / ABB EGM path-correction style) moves toward the
goal no faster than ``max_velocity_mm_s`` and with no more than
``max_accel_mm_s2`` (it brakes in time to stop at the goal); it never leaves
+-``max_offset_mm``. The commanded velocity (mm/s; the moveit_servo style,
TwistStamped) is the setpoint's own velocity, so both outputs describe the
same motion.

Without head feedback the law falls back to PI on the deviation for the
velocity (``kp_per_s``, ``ki_per_s2``) and integrates it for the setpoint.

Invalid estimates (NaN), stale ones (a frame older than ``watchdog_s`` when
its command would leave: the tracker fell behind the camera) and the
watchdog: the setpoint brakes to a stop inside the acceleration limit and
holds; after ``watchdog_s`` without a valid estimate the state says
"watchdog". Whatever the input (NaN, huge, alternating, late), the outputs
stay inside the limits.

The law runs on one clock, the frames': the stamps of the frames and the times
``tick`` is given (which the caller keeps on the frames' clock), never going
back. A frame no newer than the newest one seen changes nothing (its command
is the last one); a frame older than the clock (a tick ran ahead of it) moves
nothing until the stamps pass the clock. So between any two commands the
setpoint moves at most ``max_velocity_mm_s`` x the clock's advance, its
velocity changes at most ``max_accel_mm_s2`` x it, through every state
(tracking, holding, watchdog, stale, disabled).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from gap_tracking.config import CommandParams
from gap_tracking.errors import ConfigError
from gap_tracking.servo.feedback import HeadHistory

MAX_STEP_S = 0.1    # a longer gap between two updates is integrated as this long
OFF_CLOCK_S = 1.0   # a frame older than this is not on the command's clock (a replayed bag)
SUBSTEP_S = 0.001   # the setpoint's integration step
MAX_PENDING_FRAMES = 1000  # frames waiting for the head's position at their stamp


@dataclass(frozen=True)
class Command:
    """One command: velocity (mm/s), absolute offset setpoint (mm), state, lead (s)."""

    velocity_mm_s: float
    offset_mm: float
    state: str  # "tracking", "deadband", "disabled", "watchdog", "waiting", "holding"
    lead_s: float = 0.0  # how far ahead the goal was predicted


def on_clock(stamp_ns: int, now_ns: int) -> bool:
    """Whether a frame's stamp is on the clock ``now_ns`` reads: not in the future and
    at most OFF_CLOCK_S old (a replayed bag or a lock-step run carries frame time)."""
    return 0.0 <= (now_ns - stamp_ns) * 1e-9 <= OFF_CLOCK_S


def frame_age_s(stamp_ns: int, now_ns: int) -> float:
    """How old a frame is when its command leaves (s): ``now - stamp``, 0 when the
    stamp is not on the same clock (in the future, or older than OFF_CLOCK_S: a
    replayed bag or a lock-step run, whose stamps are frame time)."""
    return (now_ns - stamp_ns) * 1e-9 if on_clock(stamp_ns, now_ns) else 0.0


AT_REST = ("holding", "watchdog", "stopped", "end of stream")  # states of a resting setpoint


def twist_mm_s(cmd: Command, head_mm: float | None, p: CommandParams) -> float:
    """The velocity command (mm/s) for ``cmd``: the setpoint's own velocity, plus a
    correction toward the setpoint by how far the head (its newest feedback, None: none
    yet) lags it, so an axis that integrates velocity commands stays on the setpoint;
    within the velocity limit. At rest it is zero, whatever the lag."""
    if head_mm is None or p.twist_position_gain_per_s <= 0 or cmd.velocity_mm_s == 0.0 \
            and cmd.state in AT_REST:
        return cmd.velocity_mm_s
    v = cmd.velocity_mm_s + p.twist_position_gain_per_s * (cmd.offset_mm - head_mm)
    return min(max(v, -p.max_velocity_mm_s), p.max_velocity_mm_s)


class SeamRate:
    """Least-squares slope (mm/s) of the gap's path-frame position over a window of frames.

    A seam that does not move along a line over the window (a step, a tack weld, a
    track jump) has no rate to predict with: when the fit's residual RMS exceeds
    ``max_rms_mm`` the rate is 0, so a step is met, never extrapolated into an overshoot.
    """

    def __init__(self, window: int, max_rms_mm: float = math.inf) -> None:
        self.window = window
        self.max_rms_mm = max_rms_mm
        self._points: deque[tuple[float, float]] = deque(maxlen=window)

    def reset(self) -> None:
        """Forget every point."""
        self._points.clear()

    def add(self, t_s: float, position_mm: float) -> float:
        """Add (t, g) and return the slope over the window (0 below 3 points)."""
        pts = self._points
        pts.append((t_s, position_mm))
        n = len(pts)
        if n < 3:
            return 0.0
        t0, x0 = pts[0]
        st = sx = stt = stx = sxx = 0.0
        for t, x in pts:
            t -= t0
            x -= x0
            st += t
            sx += x
            stt += t * t
            stx += t * x
            sxx += x * x
        ctt = stt - st * st / n  # centred sums
        if ctt <= 0:
            return 0.0
        ctx = stx - st * sx / n
        slope = ctx / ctt
        residual = max(sxx - sx * sx / n - slope * ctx, 0.0)
        return slope if residual <= n * self.max_rms_mm ** 2 else 0.0


class OffsetController:
    """The command law; ``update`` per estimate, ``tick`` when none (or no valid one) came."""

    def __init__(self, params: CommandParams) -> None:
        self.params = params
        self.enabled = True
        self.rate = SeamRate(params.rate_window_frames, params.rate_fit_max_rms_mm)
        self.reset()

    def retune(self, params: CommandParams) -> None:
        """New gains and limits, from the next update on. ConfigError (nothing changed) for
        a new window length (the fit's memory) or a travel limit inside which the setpoint
        does not lie now (it would have to jump)."""
        if params.rate_window_frames != self.params.rate_window_frames:
            raise ConfigError("command.rate_window_frames is fixed while the node runs")
        if abs(self.offset_mm) > params.max_offset_mm:
            raise ConfigError(f"command.max_offset_mm = {params.max_offset_mm} is inside the "
                              f"setpoint now ({self.offset_mm:.4f} mm): it would jump")
        self.params = params
        self.rate.max_rms_mm = params.rate_fit_max_rms_mm

    def reset(self, offset_mm: float = 0.0) -> None:
        """Zero velocity and integral; the offset starts at ``offset_mm``."""
        self.offset_mm = offset_mm
        self.velocity_mm_s = 0.0
        self.integral_mm_s = 0.0
        self.seam_rate_mm_s = 0.0
        self.last_good_s: float | None = None
        self.last_s: float | None = None  # the clock (s, the frames')
        self.state = "waiting"
        self.rate.reset()
        self._frames: deque[tuple[int, float]] = deque(maxlen=MAX_PENDING_FRAMES)
        self._last_seen: tuple[int, float] | None = None
        self.newest_frame_ns: int | None = None  # the newest frame's stamp
        self.last_command = Command(0.0, offset_mm, self.state)

    def braking_s(self) -> float:
        """The longest the setpoint takes to stop from any speed (s)."""
        p = self.params
        return p.max_velocity_mm_s / p.max_accel_mm_s2 + 2.0 * SUBSTEP_S

    def _is_old(self, stamp_ns: int) -> bool:
        """A frame no newer than the newest one seen (a duplicate, one out of order):
        nothing to act on. Else it becomes the newest."""
        if self.newest_frame_ns is not None and stamp_ns <= self.newest_frame_ns:
            return True
        self.newest_frame_ns = stamp_ns
        return False

    def _out(self, cmd: Command) -> Command:
        self.last_command = cmd
        return cmd

    # ------------------------------------------------------------ limits
    def _dt(self, now_s: float) -> float:
        """How far the clock advances to ``now_s`` (s; 0 for a time behind it), at most
        MAX_STEP_S of it integrated; the clock never goes back."""
        dt = 0.0 if self.last_s is None else max(0.0, min(now_s - self.last_s, MAX_STEP_S))
        self.last_s = now_s if self.last_s is None else max(self.last_s, now_s)
        return dt

    def _stop_speed(self, distance_mm: float, dt: float) -> float:
        """The highest speed (mm/s) from which steps of ``dt`` braking at the acceleration
        limit stop within ``distance_mm``: v^2 / 2a + v dt / 2 <= distance."""
        a = self.params.max_accel_mm_s2
        half = 0.5 * a * dt
        return -half + math.sqrt(half * half + 2.0 * a * max(distance_mm, 0.0))

    def _move(self, target_mm_s: float, dt: float) -> None:
        """Change the velocity toward ``target_mm_s`` inside the limits and integrate the
        offset over ``dt``, in sub-steps of at most SUBSTEP_S (so a long gap between two
        updates still brakes in time before a travel limit)."""
        p = self.params
        if dt <= 0.0:
            return
        if not math.isfinite(target_mm_s):
            target_mm_s = 0.0
        n = max(1, math.ceil(dt / SUBSTEP_S - 1e-9))
        h = dt / n
        dv = p.max_accel_mm_s2 * h
        x, v = self.offset_mm, self.velocity_mm_s
        for _ in range(n):
            # Travel: never faster toward a limit than one can still stop before it.
            target = min(max(target_mm_s, -self._stop_speed(p.max_offset_mm + x, h)),
                         self._stop_speed(p.max_offset_mm - x, h))
            v = min(max(target, v - dv), v + dv)
            v = min(max(v, -p.max_velocity_mm_s), p.max_velocity_mm_s)
            x += v * h
            if abs(x) > p.max_offset_mm:  # only by rounding: the caps brake in time
                x = math.copysign(p.max_offset_mm, x)
        self.offset_mm, self.velocity_mm_s = x, v

    def _toward(self, goal_mm: float, goal_rate_mm_s: float, dt: float) -> None:
        """Steer the setpoint to a (moving) goal: the fastest approach that can still stop."""
        p = self.params
        goal_mm = min(max(goal_mm, -p.max_offset_mm), p.max_offset_mm)
        e = goal_mm - self.offset_mm
        reach = min(self._stop_speed(abs(e), dt), abs(e) / dt)
        self._move(goal_rate_mm_s + math.copysign(reach, e), dt)

    # ------------------------------------------------------------ inputs
    def update_path(self, path_mm: float, stamp_ns: int, age_s: float = 0.0) -> Command:
        """A new estimate of the gap's lateral position in the path frame (mm; NaN =
        invalid) at the frame stamped ``stamp_ns``, the frame's age when this command
        leaves (s, ``frame_age_s``). The estimator's own path-frame estimate (the head
        position it used + its deviation), so no feedback is needed here."""
        stamp_s = stamp_ns * 1e-9
        if self._is_old(stamp_ns):
            return self.last_command
        if self.is_stale(age_s):
            return self._out(self._stale(stamp_s))
        if not self._accepts(path_mm, stamp_s):
            return self._out(self._idle(stamp_s))
        dt = self._dt(stamp_s)
        self.seam_rate_mm_s = self._seam_rate(stamp_s, path_mm)
        return self._out(self._track(path_mm, 0, age_s, dt))

    def update(self, deviation_mm: float, stamp_ns: int, head: HeadHistory | None = None,
               age_s: float = 0.0) -> Command:
        """A new estimate of the deviation (mm; NaN = invalid) of the frame stamped
        ``stamp_ns``, the head's stamped positions (None: no feedback) and the frame's age
        when this command leaves (s, ``frame_age_s``)."""
        p = self.params
        stamp_s = stamp_ns * 1e-9
        if self._is_old(stamp_ns):
            return self.last_command
        if self.is_stale(age_s):
            return self._out(self._stale(stamp_s))
        if not self._accepts(deviation_mm, stamp_s):
            return self._out(self._idle(stamp_s))
        dt = self._dt(stamp_s)
        error = 0.0 if abs(deviation_mm) <= p.deadband_mm else deviation_mm
        self._frames.append((stamp_ns, error))
        seen = self._seam_points(head) if head is not None else None
        if seen is None:
            # No position feedback: PI on the deviation, the setpoint its integral.
            self.state = "tracking" if error else "deadband"
            self.integral_mm_s += p.ki_per_s2 * error * dt
            limit = p.max_velocity_mm_s
            self.integral_mm_s = max(-limit, min(limit, self.integral_mm_s))  # anti-windup
            self._move(p.kp_per_s * error + self.integral_mm_s, dt)
            return self._out(Command(self.velocity_mm_s, self.offset_mm, self.state))
        seen_ns, g = seen
        return self._out(self._track(g, stamp_ns - seen_ns, age_s, dt))

    def _seam_rate(self, t_s: float, g_mm: float) -> float:
        """The fitted seam rate, no faster than ``max_seam_rate_mm_s``: a step in the seam
        (a tack, a joint mismatch) is met, not extrapolated."""
        limit = self.params.max_seam_rate_mm_s
        return min(max(self.rate.add(t_s, g_mm), -limit), limit)

    def _accepts(self, value: float, stamp_s: float) -> bool:
        if not self.enabled or not math.isfinite(value):
            return False
        self.last_good_s = stamp_s
        return True

    def is_stale(self, age_s: float) -> bool:
        """A frame older than ``watchdog_s`` when its command would leave is too old to
        steer by (a backlog: the tracker fell behind the camera)."""
        return age_s > self.params.watchdog_s

    def _stale(self, stamp_s: float) -> Command:
        """A stale frame is no estimate: brake and hold, as for an invalid one."""
        if not self.enabled:
            return self._idle(stamp_s)
        cmd = self.tick(stamp_s)
        self.state = "stale"
        return Command(cmd.velocity_mm_s, cmd.offset_mm, self.state)

    def _idle(self, stamp_s: float) -> Command:
        if self.enabled:
            return self.tick(stamp_s)
        self.integral_mm_s = 0.0
        self._move(0.0, self._dt(stamp_s))
        self.state = "disabled"
        return Command(self.velocity_mm_s, self.offset_mm, self.state)

    def _track(self, g_mm: float, behind_ns: int, age_s: float, dt: float) -> Command:
        """Steer the setpoint to the gap's predicted position: from a path-frame position
        ``behind_ns`` older than the frame, over the frame's age and the dead time."""
        p = self.params
        lead = min(max(age_s, 0.0) + behind_ns * 1e-9 + p.lead_dead_time_s, p.max_lead_s)
        goal = g_mm + self.seam_rate_mm_s * lead
        if abs(goal - self.offset_mm) <= p.deadband_mm:
            self.state = "deadband"
            self._move(self.seam_rate_mm_s, dt)
        else:
            self.state = "tracking"
            if dt > 0.0:
                self._toward(goal, self.seam_rate_mm_s, dt)
        return Command(self.velocity_mm_s, self.offset_mm, self.state, lead)

    def _seam_points(self, head: HeadHistory) -> tuple[int, float] | None:
        """Turn the frames whose head position is now known into gap positions in the path
        frame (head at the stamp + gain x deviation); fit the seam rate over them.

        Returns the newest such (stamp, position), or None while no head position is known.
        The head is never extrapolated here: its motion is the loop's own, while the seam's
        is not, so only the seam is predicted.
        """
        newest = head.newest_ns
        if newest is None:
            return self._last_seen
        frames = self._frames
        while frames and frames[0][0] <= newest:
            stamp, error = frames.popleft()
            at = head.at(stamp).position_mm
            if at is None:
                continue
            g = at + self.params.offset_gain * error
            self.seam_rate_mm_s = self._seam_rate(stamp * 1e-9, g)
            self._last_seen = (stamp, g)
        return self._last_seen

    def tick(self, now_s: float) -> Command:
        """No valid estimate at ``now_s`` (on the frames' clock): brake to a stop inside the
        limits and hold the offset; the state turns "watchdog" once ``watchdog_s`` passed
        without a valid estimate."""
        self._move(0.0, self._dt(now_s))
        self.integral_mm_s = 0.0
        if self.last_good_s is None:
            self.state = "waiting"
        elif now_s - self.last_good_s > self.params.watchdog_s:
            self.state = "watchdog"
        else:
            self.state = "holding"
        return self._out(Command(self.velocity_mm_s, self.offset_mm, self.state))
