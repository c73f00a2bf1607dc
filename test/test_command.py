"""The command law, the head-position history and the ROS-free closed loop (no rclpy)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gap_tracking.camera.scenarios import get_scenario
from gap_tracking.closed_loop import LoopTiming, beam_on_gap, run_closed_loop
from gap_tracking.command.controller import Command, OffsetController, SeamRate, frame_age_s
from gap_tracking.config import CommandParams, Config
from gap_tracking.estimation.estimator import load_compensator
from gap_tracking.servo.feedback import HeadHistory

MS = 1_000_000


# ------------------------------------------------------------------ history
def test_history_interpolates_between_samples_and_extrapolates_a_little() -> None:
    h = HeadHistory(max_extrapolation_s=0.01)
    assert h.at(5).source == "unknown" and h.at(5).position_mm is None
    for k in range(0, 11):  # 1 mm/s, a sample every 4 ms
        h.add(k * 4 * MS, 0.004 * k)
    mid = h.at(6 * MS)
    assert mid.source == "interpolated" and mid.position_mm == pytest.approx(0.006)
    ahead = h.at(44 * MS)
    assert ahead.source == "extrapolated" and ahead.position_mm == pytest.approx(0.044)
    stale = h.at(100 * MS)  # 60 ms past the newest: held at the 10 ms limit
    assert stale.source == "stale" and stale.position_mm == pytest.approx(0.050)
    assert h.at(-1).source == "held" and h.at(-1).position_mm == 0.0


def test_history_velocity_ignores_samples_that_arrive_together() -> None:
    h = HeadHistory()
    for k in range(10):
        h.add(k * MS, 0.001 * k)            # 1 mm/s
    h.add(9 * MS + 10_000, 0.0091)          # 10 us later, 0.1 um further: 10 mm/s locally
    at = h.at(19 * MS)
    assert at.source == "extrapolated"
    assert at.position_mm == pytest.approx(0.019, abs=0.002)  # not 0.1 mm away


def test_history_keeps_late_samples_sorted_and_ignores_nan() -> None:
    h = HeadHistory()
    h.add(2 * MS, 0.2)
    h.add(1 * MS, 0.1)
    h.add(3 * MS, math.nan)
    assert h.at(1500_000).position_mm == pytest.approx(0.15)
    assert h.newest_ns == 2 * MS


# --------------------------------------------------------------- controller
def test_seam_rate_is_the_least_squares_slope() -> None:
    rate = SeamRate(20)
    for k in range(30):
        slope = rate.add(k * 1e-3, 0.5 + 2.0 * k * 1e-3)  # 2 mm/s
    assert slope == pytest.approx(2.0)


def test_frame_age_is_zero_for_stamps_not_on_the_clock() -> None:
    assert frame_age_s(1_000 * MS, 1_003 * MS) == pytest.approx(0.003)
    assert frame_age_s(1_000 * MS, 999 * MS) == 0.0                  # from the future
    assert frame_age_s(1_000 * MS, 1_000 * MS + 5 * 10**9) == 0.0    # a replayed bag


def test_path_law_aims_where_the_gap_will_be() -> None:
    """A gap moving at 3 mm/s, commanded 10 ms after exposure: the setpoint leads by
    age + dead time, so once settled it sits on the gap's position when it acts."""
    p = CommandParams(lead_dead_time_s=0.004, deadband_mm=0.0)
    c = OffsetController(p)
    for k in range(400):
        cmd = c.update_path(3.0 * k * 1e-3, k * MS, age_s=0.010)
    g_then = 3.0 * (399 * 1e-3 + 0.014)
    assert cmd.offset_mm == pytest.approx(g_then, abs=0.004)  # within a frame's motion
    assert cmd.lead_s == pytest.approx(0.014)
    assert cmd.velocity_mm_s == pytest.approx(3.0, abs=0.05)


@pytest.mark.parametrize("law", ["path", "deviation"])
def test_limits_hold_for_any_input(law: str) -> None:
    """Alternating +-0.5 mm, NaN bursts, huge values, stamp gaps: velocity, acceleration
    and travel stay inside the limits."""
    p = CommandParams()
    c = OffsetController(p)
    head = HeadHistory()
    rng = np.random.default_rng(3)
    t = prev_t = 0
    last_v = last_x = 0.0
    for k in range(3000):
        t += int(rng.choice([1, 1, 1, 2, 7, 40])) * MS
        y = [0.5, -0.5][k % 2] if k < 1000 else float(rng.choice([0.3, -1e6, 1e6, math.nan]))
        head.add(t, c.offset_mm)
        cmd = c.update_path(y, t) if law == "path" else c.update(y, t, head)
        assert abs(cmd.velocity_mm_s) <= p.max_velocity_mm_s + 1e-9
        assert abs(cmd.offset_mm) <= p.max_offset_mm + 1e-12
        if k:  # (the controller integrates at most 0.1 s of a longer gap)
            step_s = min((t - prev_t) * 1e-9, 0.1)
            assert abs(cmd.velocity_mm_s - last_v) <= p.max_accel_mm_s2 * step_s + 1e-6
            assert abs(cmd.offset_mm - last_x) <= p.max_velocity_mm_s * step_s + 1e-9
        prev_t, last_v, last_x = t, cmd.velocity_mm_s, cmd.offset_mm


def test_invalid_estimates_brake_and_hold_then_say_watchdog() -> None:
    p = CommandParams()
    c = OffsetController(p)
    for k in range(100):
        c.update_path(0.01 * k, k * MS)
    moving = c.velocity_mm_s
    assert moving > 1.0
    states = [c.update_path(math.nan, (100 + k) * MS).state for k in range(100)]
    assert states[0] == "holding" and states[-1] == "watchdog"
    assert c.velocity_mm_s == 0.0  # braked within the acceleration limit, then held


# -------------------------------------------------------------- closed loop
@pytest.fixture(scope="module")
def loop_inputs(config: Config):
    compensator, _ = load_compensator(config)
    return config, compensator


@pytest.mark.parametrize("latency_frames, feedback_hz, feedback_delay_s, floor", [
    (0, 1000.0, 0.0, 0.99),
    (5, 1000.0, 0.001, 0.99),
    (10, 250.0, 0.004, 0.99),   # a 4 ms robot interface cycle, reported one cycle late
    (20, 1000.0, 0.001, 0.95),
])
@pytest.mark.slow
def test_closed_loop_holds_with_latency_and_late_lower_rate_feedback(
        loop_inputs, latency_frames: int, feedback_hz: float, feedback_delay_s: float,
        floor: float) -> None:
    """The cores in closed loop (sine, scenario seed) with a transport delay between a
    frame and its command and the head known only through late, lower-rate feedback."""
    config, compensator = loop_inputs
    frames = list(run_closed_loop(get_scenario("sine"), config, compensator,
                                  timing=LoopTiming(latency_frames, feedback_hz,
                                                    feedback_delay_s)))
    on_gap, worst = beam_on_gap(frames, config.camera.frame_rate_hz)
    assert on_gap >= floor, (on_gap, worst)
    head = np.array([f.head_mm for f in frames])
    assert np.ptp(head) > 0.4  # the head really followed the 0.3 mm sine


def test_seam_rate_is_zero_across_a_step() -> None:
    """A step in the seam is not a rate: predicting with one would overshoot."""
    rate = SeamRate(20, max_rms_mm=0.01)
    slopes = [rate.add(k * 1e-3, 0.0 if k < 30 else 0.15) for k in range(60)]
    assert all(s == 0.0 for s in slopes[30:49])  # the window holds both sides
    assert slopes[-1] == 0.0 and slopes[25] == 0.0
    ramp = SeamRate(20, max_rms_mm=0.01)
    assert [ramp.add(k * 1e-3, 2e-3 * k) for k in range(30)][-1] == pytest.approx(2.0)


def test_the_axis_stops_on_its_own_when_commands_stop(config: Config) -> None:
    """Like RSI / EGM: commands that stop coming (the command node died) stop the axis."""
    from gap_tracking.servo.model import ServoAxis
    axis = ServoAxis(config.servo)
    for k in range(200):  # a setpoint running away at 10 mm/s
        axis.command_offset(k * 1e-3, 10.0 * k * 1e-3)
        axis.step(k * 1e-3)
    assert axis.velocity_mm_s > 5.0 and not axis.timed_out
    at_loss = axis.position_mm
    for k in range(200, 400):
        axis.step(k * 1e-3)
    assert axis.timed_out and abs(axis.velocity_mm_s) < 1e-3
    stopped = axis.position_mm
    assert stopped - at_loss < 0.3  # dead time + timeout + lag, not the runaway's 2 mm
    axis.step(0.5)
    assert axis.position_mm == pytest.approx(stopped, abs=1e-6)
    for k in range(500, 600):  # commands back: it obeys again
        axis.command_offset(k * 1e-3, stopped + 0.1)
        axis.step(k * 1e-3)
    assert not axis.timed_out and axis.position_mm == pytest.approx(stopped + 0.1, abs=1e-3)


# ------------------------------------------------------------- law details
def test_deadband_holds_the_setpoint_still_for_a_still_gap() -> None:
    p = CommandParams(deadband_mm=0.005)
    c = OffsetController(p)
    for k in range(100):
        cmd = c.update_path(0.003, k * MS)  # a still gap 3 um off the setpoint
    assert cmd.state == "deadband" and cmd.offset_mm == 0.0 and cmd.velocity_mm_s == 0.0


def test_pi_fallback_without_feedback_winds_up_no_further_than_the_velocity_limit() -> None:
    p = CommandParams()
    c = OffsetController(p)
    for k in range(2000):  # a deviation that never goes away, no head feedback
        c.update(1.0, k * MS)
    assert c.integral_mm_s <= p.max_velocity_mm_s
    for k in range(2000, 2100):  # the deviation reverses: the law turns within 100 ms
        cmd = c.update(-1.0, k * MS)
    assert cmd.velocity_mm_s < 0.0


def test_disable_brakes_and_holds_then_enable_resumes_tracking() -> None:
    p = CommandParams(deadband_mm=0.0)
    c = OffsetController(p)
    for k in range(100):
        c.update_path(0.3 + 3e-3 * k, k * MS)
    c.enabled = False
    states = [c.update_path(0.6 + 3e-3 * k, (100 + k) * MS) for k in range(100)]
    assert all(s.state == "disabled" for s in states)
    held = states[-1].offset_mm
    assert states[-1].velocity_mm_s == 0.0 and states[-2].offset_mm == held
    c.enabled = True
    for k in range(200, 400):
        cmd = c.update_path(3e-3 * k, k * MS)
    assert cmd.state == "tracking" and cmd.offset_mm == pytest.approx(3e-3 * 399, abs=0.02)


def test_tracking_resumes_after_the_watchdog() -> None:
    c = OffsetController(CommandParams(deadband_mm=0.0))
    for k in range(50):
        c.update_path(0.1, k * MS)
    assert c.tick(0.2).state == "watchdog"
    for k in range(300, 500):
        cmd = c.update_path(0.3, k * MS)
    assert cmd.state in ("tracking", "deadband")
    assert cmd.offset_mm == pytest.approx(0.3, abs=1e-3)


def test_a_stale_frame_is_not_steered_by() -> None:
    """Frames older than watchdog_s when their command leaves (the tracker fell behind the
    camera): the setpoint brakes and holds on them, and tracks again on fresh ones."""
    p = CommandParams(deadband_mm=0.0)
    c = OffsetController(p)
    for k in range(50):
        c.update_path(0.1, k * MS, age_s=0.002)
    stale = [c.update_path(0.3, k * MS, age_s=p.watchdog_s + 0.01) for k in range(50, 100)]
    assert all(s.state == "stale" for s in stale)
    assert stale[-1].velocity_mm_s == 0.0 and stale[-1].offset_mm == stale[-2].offset_mm
    assert stale[-1].offset_mm == pytest.approx(0.1, abs=1e-3)
    for k in range(100, 200):
        cmd = c.update_path(0.3, k * MS, age_s=0.002)
    assert cmd.state in ("tracking", "deadband") and cmd.offset_mm == pytest.approx(0.3, abs=1e-3)


def test_frames_behind_the_clock_move_nothing_and_a_tick_that_stops_short_resumes_at_once(
        ) -> None:
    """One clock, the frames': ticks carried it 0.3 s past the frames (a lock-step run
    stalled on the wall clock), so the frames behind it move nothing (on their clock the
    setpoint would have jumped) until their stamps pass it. The node ticks a run in frame
    time only as far as braking needs (``braking_s``): then the frames after move at once."""
    def tracked() -> OffsetController:
        c = OffsetController(CommandParams(deadband_mm=0.0))
        for k in range(50):
            c.update_path(0.1, k * MS)
        return c

    c = tracked()
    for q in range(1, 61):  # 60 watchdog ticks, 5 ms apart
        c.tick(0.049 + 0.005 * q)
    held = c.offset_mm
    moves = [c.update_path(0.3, k * MS).offset_mm for k in range(50, 500)]
    assert all(x == held for x in moves[:299])  # stamps 50-348 ms: behind the clock
    assert moves[-1] == pytest.approx(0.3, abs=1e-3)
    c = tracked()
    for _ in range(60):
        c.tick(0.049 + c.braking_s())
    moves = [c.update_path(0.3, k * MS).offset_mm for k in range(50, 150)]
    assert moves[10] > held + 0.005  # moving within 10 frames
    assert moves[-1] == pytest.approx(0.3, abs=1e-3)
    assert all(b >= a - 1e-9 for a, b in zip(moves, moves[1:]))  # and never back


AGES_MS = st.sampled_from([0.0, 0.0, 1.0, 3.0, 20.0, 60.0, 2000.0])  # 60: stale; 2000: replay
STAMP_STEPS_MS = st.sampled_from([1, 1, 1, 2, 0, -1, -3, 40, 150])  # 0, < 0: duplicate, back
EVENT = st.one_of(
    st.tuples(st.just("frame"), STAMP_STEPS_MS, AGES_MS,
              st.one_of(st.floats(-0.6, 0.6), st.just(math.nan),
                        st.sampled_from([1e6, -1e6, 5.0, math.inf]))),
    st.tuples(st.just("tick"), st.sampled_from([0, 1, 5, 30, 120]), st.just(0.0),
              st.just(0.0)))


@settings(max_examples=200, deadline=None)
@given(events=st.lists(EVENT, min_size=10, max_size=400),
       law=st.sampled_from(["path", "deviation"]))
def test_on_the_frames_clock_the_limits_hold_through_every_state(events: list,
                                                                 law: str) -> None:
    """Random streams: NaN and huge estimates, duplicate, reversed, late and stale frames,
    watchdog ticks between them (their times never going back, as the node gives them).
    A frame no newer than the newest one seen changes nothing; between any two commands
    the setpoint moves at most max_velocity_mm_s x the clock's advance and its velocity
    changes at most max_accel_mm_s2 x it, through tracking, holding, watchdog, stale."""
    p = CommandParams(deadband_mm=0.0)
    c = OffsetController(p)
    head = HeadHistory()
    stamp = send = 1_000 * MS
    clock = None  # the frames' clock: the newest stamp or tick time so far (s)
    newest = None
    last = Command(0.0, 0.0, "waiting")
    for kind, step, age_ms, value in events:
        if kind == "frame":
            stamp += step * MS
            send = max(send, stamp + int(age_ms * MS))
            head.add(stamp, c.offset_mm)
            age = frame_age_s(stamp, send)
            cmd = c.update_path(value, stamp, age) if law == "path" else \
                c.update(value, stamp, head, age)
            if newest is not None and stamp <= newest:
                assert cmd == last  # changes nothing
                continue
            newest = stamp
            at = stamp * 1e-9
        else:
            send += step * MS
            at = max(send, newest or 0) * 1e-9
            cmd = c.tick(at)
        advance = 0.0 if clock is None else max(at - clock, 0.0)
        clock = at if clock is None else max(clock, at)
        assert abs(cmd.velocity_mm_s) <= p.max_velocity_mm_s + 1e-9
        assert abs(cmd.offset_mm) <= p.max_offset_mm + 1e-12
        assert abs(cmd.offset_mm - last.offset_mm) <= p.max_velocity_mm_s * advance + 1e-9
        assert abs(cmd.velocity_mm_s - last.velocity_mm_s) <= p.max_accel_mm_s2 * advance + 1e-6
        last = cmd


# -------------------------------------------------------------- servo model
def test_servo_dead_time_lag_and_limits(config: Config) -> None:
    from dataclasses import replace

    from gap_tracking.servo.model import ServoAxis
    p = replace(config.servo, command_timeout_s=0.0)
    axis = ServoAxis(p)
    axis.step(0.0)
    axis.command_offset(0.0, 0.1)
    assert axis.step(p.dead_time_s - 1e-4) == 0.0          # nothing before the dead time
    axis.step(p.dead_time_s + p.time_constant_s)
    assert 0.0 < axis.position_mm < 0.1                    # a lag, not a jump
    axis.step(0.2)
    assert axis.position_mm == pytest.approx(0.1, abs=1e-4)
    axis.command_offset(0.2, 100.0)                        # far beyond the travel
    speeds = []
    for k in range(1, 400):
        before = axis.position_mm
        axis.step(0.2 + k * 1e-3)
        speeds.append((axis.position_mm - before) / 1e-3)
    assert max(speeds) <= p.max_velocity_mm_s + 1e-6
    assert axis.position_mm == pytest.approx(p.travel_mm)
