"""May the robot move? The command node's safety states, without ROS.

``Motion`` is what the command node may do; ``TRANSITIONS`` is the one table
of how it changes; an event the table does not list changes nothing.

* ``UNCONFIGURED`` -> ``INACTIVE`` -> ``ACTIVE``: the lifecycle (configure,
  activate; deactivate and cleanup back). Only while active (``ACTIVE``,
  ``WATCHDOG``, ``ENDED``: ``MOVING``) do commands go out; deactivating sends
  one zero-velocity command at the held setpoint.
* ``ACTIVE`` -> ``WATCHDOG``: no valid estimate for longer than
  ``watchdog_s`` (estimates stopped, stayed invalid or stayed stale): the
  setpoint brakes inside the limits and holds. ``ENDED`` instead when the
  camera said its stream has ended and its last frame was commanded: the
  same stop, not a fault. A valid estimate goes back to ``ACTIVE``.
* ``STOPPED`` (the process is stopped): after one last zero-velocity command
  nothing is commanded, whatever comes. ``FINALIZED``: the lifecycle's end.

Which clock a frame is stamped on is one setting, ``StampClock``: ``NODE``
(a live camera, a closed loop on the wall clock, ``use_sim_time``: a frame's
age is the node's time less its stamp, and the watchdog counts from the
newest valid frame's exposure), ``FRAME`` (a replayed bag, lock-step: ages
are 0, an invalid frame brakes and holds at its own stamp as offline, and the
watchdog counts from the receipt of the newest frame, valid or not, so it
acts only when frames stop coming), or ``AUTO``: per frame, ``NODE`` when
its stamp is at most ``OFF_CLOCK_S`` old and not in the future.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from gap_tracking.command.controller import Command, on_clock
from gap_tracking.errors import ConfigError


class Motion(enum.Enum):
    """What the command node may do."""

    UNCONFIGURED = "unconfigured"
    INACTIVE = "inactive"
    ACTIVE = "active"
    WATCHDOG = "watchdog"
    ENDED = "end of stream"
    STOPPED = "stopped"
    FINALIZED = "finalized"


class Event(enum.Enum):
    """What happens to it."""

    CONFIGURE = "configure"
    ACTIVATE = "activate"
    DEACTIVATE = "deactivate"
    CLEANUP = "cleanup"
    SHUTDOWN = "shutdown"
    STOP = "stop"              # the process is stopped (SIGINT, SIGTERM, the end)
    QUIET = "quiet"            # no valid estimate for longer than watchdog_s
    QUIET_ENDED = "quiet, ended"  # ... after the stream's last frame was commanded
    ESTIMATE = "estimate"      # a valid estimate


MOVING = frozenset({Motion.ACTIVE, Motion.WATCHDOG, Motion.ENDED})  # commands go out
_ALIVE = frozenset(Motion) - {Motion.FINALIZED}
TRANSITIONS: dict[tuple[Motion, Event], Motion] = {
    (Motion.UNCONFIGURED, Event.CONFIGURE): Motion.INACTIVE,
    (Motion.INACTIVE, Event.ACTIVATE): Motion.ACTIVE,
    (Motion.INACTIVE, Event.CLEANUP): Motion.UNCONFIGURED,
    **{(s, Event.DEACTIVATE): Motion.INACTIVE for s in MOVING},
    (Motion.ACTIVE, Event.QUIET): Motion.WATCHDOG,
    (Motion.ACTIVE, Event.QUIET_ENDED): Motion.ENDED,
    (Motion.WATCHDOG, Event.QUIET_ENDED): Motion.ENDED,
    (Motion.WATCHDOG, Event.ESTIMATE): Motion.ACTIVE,
    (Motion.ENDED, Event.ESTIMATE): Motion.ACTIVE,
    **{(s, Event.STOP): Motion.STOPPED for s in _ALIVE - {Motion.STOPPED}},
    **{(s, Event.SHUTDOWN): Motion.FINALIZED for s in _ALIVE},
}


class StampClock(enum.Enum):
    """The clock the frames are stamped on (see the module doc)."""

    AUTO = "auto"
    NODE = "node"
    FRAME = "frame"

    @classmethod
    def named(cls, name: str) -> StampClock:
        """The setting called ``name``; ConfigError naming the choices otherwise."""
        try:
            return cls(name)
        except ValueError:
            raise ConfigError(f"frame_clock must be one of {[c.value for c in cls]}, "
                              f"got {name!r}") from None


@dataclass(frozen=True)
class Quiet:
    """The watchdog's look at the time: how long since the newest valid estimate (s),
    how long until the watchdog acts (s, <= 0 when it does), and the event to step by
    (None: no change)."""

    quiet_s: float
    remaining_s: float
    event: Event | None


class Supervisor:
    """The node's state (``Motion``), its watchdog and its frames' clock."""

    def __init__(self, watchdog_s: float, clock: StampClock = StampClock.AUTO) -> None:
        self.state = Motion.UNCONFIGURED
        self.watchdog_s = watchdog_s
        self.clock = clock
        # When the newest valid estimate's frame was exposed (steady s): its receipt less
        # its age, so delivery delays never lengthen the watchdog's time; on frame time
        # the receipt of the newest frame.
        self.last_good_s: float | None = None
        self.last_stamp_ns = 0
        self.frames_on_clock = True  # the last frame was stamped on the node's clock
        self.end_of_stream_ns: int | None = None
        self.stale = False  # the last frame was older than watchdog_s
        self.frame_watchdog = False  # the law said "watchdog" at the last frame

    @property
    def moving(self) -> bool:
        """Whether commands go out (the lifecycle is active)."""
        return self.state in MOVING

    def step(self, event: Event) -> Motion | None:
        """Take ``event``: the state before, when the table changes it; else None."""
        after = TRANSITIONS.get((self.state, event))
        if after is None or after is self.state:
            return None
        before, self.state = self.state, after
        return before

    def refused(self) -> str | None:
        """Why a frame is not commanded (the counter to count it in), or None."""
        if self.state is Motion.STOPPED:
            return "frames_after_stop"  # drained after the rest command
        return None if self.moving else "inactive_frames"

    def on_clock(self, stamp_ns: int, now_ns: int) -> bool:
        """Whether a frame stamped ``stamp_ns`` is on the node's clock (reading ``now_ns``)."""
        if self.clock is StampClock.AUTO:
            return on_clock(stamp_ns, now_ns)
        return self.clock is StampClock.NODE

    def age_s(self, stamp_ns: int, now_ns: int) -> float:
        """The frame's age when its command leaves (s): 0 on frame time."""
        return max((now_ns - stamp_ns) * 1e-9, 0.0) if self.on_clock(stamp_ns, now_ns) else 0.0

    def commanded(self, cmd: Command, value: float, stamp_ns: int, now_ns: int, age_s: float,
                  steady_s: float) -> list[str]:
        """After the law commanded a frame (its ``value``, NaN when invalid): the
        watchdog's time and what to say, of "stale" (the first stale frame of a run of
        them), "resumed" (a valid estimate after the watchdog) and "frame watchdog" (the
        law's own watchdog tripped on frame time)."""
        said = []
        on = self.on_clock(stamp_ns, now_ns)
        if cmd.state == "stale":
            if not self.stale:
                said.append("stale")
            self.stale = True
        elif math.isfinite(value):
            self.last_good_s = steady_s - age_s
            self.stale = False
            if self.step(Event.ESTIMATE) is not None:
                said.append("resumed")
        elif not on and self.last_good_s is not None:
            # Frame time: the law has braked and holds on this frame's stamp, as offline;
            # the watchdog is for frames that stop coming.
            self.last_good_s = steady_s
            if cmd.state == "watchdog" and not self.frame_watchdog:
                said.append("frame watchdog")
        self.frame_watchdog = cmd.state == "watchdog"
        self.last_stamp_ns = stamp_ns
        self.frames_on_clock = on
        return said

    @property
    def ended(self) -> bool:
        """The camera's stream has ended and its last frame was commanded."""
        return self.end_of_stream_ns is not None and self.last_stamp_ns >= self.end_of_stream_ns

    def look(self, steady_s: float) -> Quiet | None:
        """The watchdog's look at steady time ``steady_s``: None while there is nothing to
        watch (not active, no valid estimate yet)."""
        if not self.moving or self.last_good_s is None:
            return None
        quiet = steady_s - self.last_good_s
        remaining = self.watchdog_s - quiet
        event = None
        if remaining < 0.0:
            event = Event.QUIET_ENDED if self.ended else Event.QUIET
        return Quiet(quiet, remaining, event)

    def tick_s(self, quiet_s: float, braking_s: float) -> float:
        """The law's clock for a watchdog tick (s, the frames'): on the node's clock the
        quiet time is the frames' too; on frame time it goes only as far as braking
        needs, so the frames that come after are not behind it."""
        ahead = quiet_s if self.frames_on_clock else min(quiet_s, braking_s)
        return self.last_stamp_ns * 1e-9 + ahead

    def label(self, law_state: str) -> str:
        """The state diagnostics show: the supervisor's, or the law's while active."""
        return law_state if self.state is Motion.ACTIVE else self.state.value
