"""May the robot move: the command node's safety states without ROS."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gap_tracking.command.controller import Command
from gap_tracking.command.supervisor import (MOVING, TRANSITIONS, Event, Motion, StampClock,
                                             Supervisor)
from gap_tracking.errors import ConfigError

MS = 1_000_000
NOW = 1_800_000_000 * 1_000_000_000  # the node's clock (ns)


def _active(watchdog_s: float = 0.05, clock: StampClock = StampClock.AUTO) -> Supervisor:
    s = Supervisor(watchdog_s, clock)
    s.step(Event.CONFIGURE)
    s.step(Event.ACTIVATE)
    return s


def _frame(s: Supervisor, value: float, stamp: int, now: int, steady: float,
           state: str = "tracking") -> list[str]:
    age = s.age_s(stamp, now)
    return s.commanded(Command(0.0, 0.0, state), value, stamp, now, age, steady)


def test_the_lifecycle_gates_the_commands() -> None:
    s = Supervisor(0.05)
    assert s.refused() == "inactive_frames" and s.step(Event.ACTIVATE) is None
    assert s.step(Event.CONFIGURE) is Motion.UNCONFIGURED and s.state is Motion.INACTIVE
    assert s.refused() == "inactive_frames"
    s.step(Event.ACTIVATE)
    assert s.moving and s.refused() is None
    s.step(Event.DEACTIVATE)
    assert s.state is Motion.INACTIVE and not s.moving
    s.step(Event.CLEANUP)
    assert s.state is Motion.UNCONFIGURED


def test_a_stopped_node_never_moves_again() -> None:
    """After the stop nothing in the table leads back to motion."""
    s = _active()
    assert s.step(Event.STOP) is Motion.ACTIVE
    for event in Event:
        if event is not Event.SHUTDOWN:
            s.step(event)
            assert s.state is Motion.STOPPED and s.refused() == "frames_after_stop"
    assert s.look(100.0) is None  # no watchdog braking after the rest command
    s.step(Event.SHUTDOWN)
    assert s.state is Motion.FINALIZED


def test_every_state_but_the_end_can_be_stopped_and_only_estimates_resume() -> None:
    """The table's own promises: STOP from every live state; FINALIZED is the end; the
    only way from WATCHDOG or ENDED back to ACTIVE is a valid estimate."""
    for state in Motion:
        if state is not Motion.FINALIZED:
            assert TRANSITIONS[(state, Event.SHUTDOWN)] is Motion.FINALIZED
        if state not in (Motion.FINALIZED, Motion.STOPPED):
            assert TRANSITIONS[(state, Event.STOP)] is Motion.STOPPED
    assert not [k for k in TRANSITIONS if k[0] is Motion.FINALIZED]
    into_active = {k for k, v in TRANSITIONS.items() if v is Motion.ACTIVE}
    assert into_active == {(Motion.INACTIVE, Event.ACTIVATE), (Motion.WATCHDOG, Event.ESTIMATE),
                           (Motion.ENDED, Event.ESTIMATE)}
    assert MOVING == {Motion.ACTIVE, Motion.WATCHDOG, Motion.ENDED}


def test_the_watchdog_counts_from_the_newest_valid_frames_exposure() -> None:
    """Node clock: a frame 10 ms old when taken; the watchdog trips watchdog_s after its
    exposure, not after its receipt; a valid frame resumes."""
    s = _active(0.05, StampClock.NODE)
    assert s.look(0.0) is None  # nothing to watch before the first valid estimate
    assert _frame(s, 0.1, NOW - 10 * MS, NOW, steady=1.0) == []
    assert s.last_good_s == pytest.approx(0.99)
    look = s.look(1.03)
    assert look.event is None and look.remaining_s == pytest.approx(0.01)
    look = s.look(1.05)
    assert look.event is Event.QUIET
    assert s.step(look.event) is Motion.ACTIVE and s.state is Motion.WATCHDOG
    assert s.label("holding") == "watchdog"
    assert _frame(s, math.nan, NOW, NOW, 1.06) == [] and s.state is Motion.WATCHDOG
    assert _frame(s, 0.1, NOW + MS, NOW + MS, 1.07) == ["resumed"]
    assert s.state is Motion.ACTIVE and s.label("tracking") == "tracking"


def test_the_end_of_stream_stops_without_a_fault() -> None:
    s = _active(0.05, StampClock.FRAME)
    _frame(s, 0.1, 5 * MS, NOW, 1.0)
    s.end_of_stream_ns = 5 * MS
    look = s.look(1.1)
    assert look.event is Event.QUIET_ENDED
    s.step(look.event)
    assert s.state is Motion.ENDED and s.label("holding") == "end of stream"


def test_on_frame_time_an_invalid_frame_keeps_the_watchdog_quiet() -> None:
    """Frame time (a bag, lock-step): the watchdog counts from the newest frame's receipt,
    valid or not, so it acts only when frames stop; the law's own watchdog is said once."""
    s = _active(0.05, StampClock.FRAME)
    assert s.age_s(5 * MS, NOW) == 0.0 and not s.on_clock(NOW, NOW)
    _frame(s, 0.1, 5 * MS, NOW, 1.0)
    assert _frame(s, math.nan, 6 * MS, NOW, 1.04) == [] and s.last_good_s == 1.04
    assert _frame(s, math.nan, 7 * MS, NOW, 1.08, "watchdog") == ["frame watchdog"]
    assert _frame(s, math.nan, 8 * MS, NOW, 1.09, "watchdog") == []  # said once
    assert s.look(1.10).event is None
    assert s.tick_s(1.0, braking_s=0.07) == pytest.approx(8e-3 + 0.07)  # braking only


def test_the_stamp_clock_is_one_setting() -> None:
    """auto guesses from the age (at most 1 s, not ahead); node and frame are told."""
    stale = NOW - 3 * 10**9
    assert Supervisor(1, StampClock.AUTO).on_clock(NOW - MS, NOW)
    assert not Supervisor(1, StampClock.AUTO).on_clock(stale, NOW)
    node = Supervisor(1, StampClock.NODE)
    assert node.on_clock(stale, NOW) and node.age_s(stale, NOW) == pytest.approx(3.0)
    assert node.age_s(NOW + MS, NOW) == 0.0  # a stamp ahead of the clock: no age
    assert not Supervisor(1, StampClock.FRAME).on_clock(NOW, NOW)
    assert StampClock.named("frame") is StampClock.FRAME
    with pytest.raises(ConfigError, match="frame_clock must be one of"):
        StampClock.named("wall")


def test_a_stale_frame_is_said_once_per_run_of_them() -> None:
    s = _active(0.05, StampClock.NODE)
    said = [_frame(s, 0.1, NOW - 80 * MS, NOW, 1.0 + k * 1e-3, "stale") for k in range(3)]
    assert said == [["stale"], [], []] and s.last_good_s is None
    _frame(s, 0.1, NOW, NOW, 1.01)
    assert not s.stale


@settings(max_examples=300, deadline=None)
@given(st.lists(st.sampled_from(list(Event)), max_size=40))
def test_any_sequence_of_events_keeps_the_table(events: list[Event]) -> None:
    """Whatever comes: each step is one of the table's, or none; once stopped, never
    moving again."""
    s = Supervisor(0.05)
    stopped = False
    for event in events:
        before = s.state
        changed = s.step(event)
        assert s.state is TRANSITIONS.get((before, event), before)
        assert (changed is None) == (s.state is before)
        stopped = stopped or s.state is Motion.STOPPED
        assert not (stopped and s.moving)
