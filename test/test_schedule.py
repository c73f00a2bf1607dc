"""The replay's clock without ROS: pacing, lock-step release, pause and step, and the
wall clock's camera buffer, with the time in the test's hands."""

from __future__ import annotations

import pytest

from gap_tracking.camera.schedule import (HEAD_FRESH_NS, HEAD_WAIT_NS, MAX_BURST,
                                          ReplaySchedule, WallClockDue)

MS = 1_000_000
T0 = 1_700_000_000_000_000_000


def _wall(buffer_frames: int = 10) -> ReplaySchedule:
    s = ReplaySchedule(MS, wall_clock=True, closed_loop=True, buffer_frames=buffer_frames)
    assert (HEAD_FRESH_NS, HEAD_WAIT_NS) == (2 * MS, 20 * MS)  # what the cases below assume
    s.start_wall_clock(T0)
    return s


def _send(s: ReplaySchedule, due: WallClockDue, now: int) -> None:
    for _ in range(due.drop):
        s.dropped_frame()
    for _ in range(due.send):
        s.sent_frame(s.exposure_ns(s.handled), now, now, s.due_ns())


def test_on_the_wall_clock_each_frame_goes_once_its_exposure_and_head_are_there() -> None:
    s = _wall()
    assert s.wall_clock_due(T0 - 1) == WallClockDue(0, 0)  # not exposed yet
    s.head(T0)
    assert s.wall_clock_due(T0 + 100_000) == WallClockDue(0, 1)
    _send(s, WallClockDue(0, 1), T0 + 100_000)
    assert s.wall_clock_due(T0 + 200_000) == WallClockDue(0, 0)  # frame 1 not exposed
    # Frame 1 is exposed; the newest head position (T0) is 1 ms older than its stamp,
    # within HEAD_FRESH_NS: fresh enough.
    assert s.wall_clock_due(T0 + MS) == WallClockDue(0, 1)


def test_a_frame_waits_for_the_head_feedback_at_most_head_wait() -> None:
    s = _wall()
    s.head(T0 - 5 * MS)  # feedback 5 ms older than the first frame: not fresh
    assert s.wall_clock_due(T0 + MS // 2) == WallClockDue(0, 0)
    assert s.wall_clock_due(T0 + 19 * MS) == WallClockDue(10, 0)  # waits; the buffer fills
    s.head(T0 + 9 * MS)  # the feedback reaches frames up to 11 ms
    due = s.wall_clock_due(T0 + 19 * MS)
    assert due == WallClockDue(10, 2)  # frames 10 and 11 of the 10 the buffer holds


def test_a_stall_drops_what_the_camera_buffer_lost_and_leaves_no_backlog() -> None:
    s = _wall(buffer_frames=4)
    s.head(T0 + 10_000 * MS)  # the head is known far ahead: only the buffer counts
    _send(s, s.wall_clock_due(T0), T0)
    assert (s.sent, s.dropped) == (1, 0)
    # The process stalled for 200 ms: 200 frames were exposed meanwhile.
    now = T0 + 200 * MS + MS // 2
    due = s.wall_clock_due(now)
    assert due == WallClockDue(196, 4)
    _send(s, due, now)
    assert (s.sent, s.dropped, s.handled) == (5, 196, 201)
    assert now - s.exposure_ns(s.handled - 1) < MS  # the newest frame went out last
    assert s.late == 0 and max(s.lags_ns) < 4 * MS  # none older than the buffer holds
    assert s.wall_clock_due(now) == WallClockDue(0, 0)  # nothing left behind


def test_pause_holds_the_wall_clock_and_resuming_drops_what_was_missed() -> None:
    s = _wall(buffer_frames=2)
    s.head(T0 + 10_000 * MS)
    s.paused = True
    assert s.wall_clock_due(T0 + 50 * MS) == WallClockDue(0, 0)
    s.paused = False
    assert s.wall_clock_due(T0 + 50 * MS) == WallClockDue(49, 2)


def test_paced_replay_sends_what_is_due_and_restarts_its_pace_after_a_pause() -> None:
    s = ReplaySchedule(MS, rate=2.0)  # twice real time: a frame every 0.5 ms
    mono, wall = 5 * 10**9, T0
    assert s.paced_due(mono, wall) == 1
    s.sent_frame(1, mono, wall, s.due_ns())
    assert s.paced_due(mono + 400_000, wall) == 0
    assert s.paced_due(mono + 1_100_000, wall) == 2  # frames 1 and 2 are due
    assert s.due_ns() == wall + 500_000  # frame 1's paced time on the system clock
    for _ in range(2):
        s.sent_frame(1, mono, wall, s.due_ns())
    assert s.paced_due(mono + 1_000 * MS, wall) == MAX_BURST  # far behind: a burst
    assert s.late > 0
    s.paused = True
    assert s.paced_due(mono + 2_000 * MS, wall) == 0
    s.paused = False
    assert s.paced_due(mono + 3_000 * MS, wall) == 1  # the pace restarts from here


def test_unpaced_replay_sends_a_burst_a_tick_and_keeps_no_lag() -> None:
    s = ReplaySchedule(MS, rate=0.0)
    assert s.paced_due(0, T0) == MAX_BURST
    assert s.due_ns() is None


def test_lockstep_releases_on_the_estimate_and_in_closed_loop_on_the_head_too() -> None:
    s = ReplaySchedule(MS, lockstep=True, closed_loop=True, lockstep_timeout_ns=1000 * MS)
    assert not s.released()  # nothing in flight
    s.sent_frame(T0, 0, T0, s.due_ns())
    assert s.due_ns() is None and not s.lags_ns  # lock-step keeps no send lag
    s.estimate(T0 - MS)
    assert not s.released()  # an older frame's estimate
    s.estimate(T0)
    assert not s.released()  # the head position at the frame's stamp is not back yet
    s.head(T0)
    assert s.released()
    s.paused = True
    assert not s.released()


@pytest.mark.parametrize("paused, timed_out", [(False, True), (True, False)])
def test_lockstep_times_out_when_an_estimate_never_comes(paused: bool, timed_out: bool
                                                         ) -> None:
    s = ReplaySchedule(MS, lockstep=True, lockstep_timeout_ns=1000 * MS)
    s.sent_frame(T0, 0, T0, None)
    assert not s.timed_out(999 * MS)
    s.paused = paused
    assert s.timed_out(1001 * MS) is timed_out


def test_a_schedule_without_a_buffer_is_refused() -> None:
    with pytest.raises(ValueError, match="buffer_frames"):
        ReplaySchedule(MS, buffer_frames=0)
