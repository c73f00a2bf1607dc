"""When the replay sends each frame: the replay's clock, without ROS.

The frame source nodes (``camera_replay``, ``weld_sim``) own publishers,
timers and callbacks; this class owns every decision about time, so it can be
tested frame by frame with the clock in the test's hands. Four ways of sending:

* **paced** (a bag, ``rate`` > 0): frame k leaves ``k / (frame rate x rate)``
  after the first (the pace restarts from where it is after a pause); a
  replay that falls behind sends what is due, at most ``MAX_BURST`` at once.
* **unpaced** (``rate`` 0): as fast as the ticks come, ``MAX_BURST`` a tick.
* **lock-step**: frame k+1 leaves once the estimate of frame k (and in closed
  loop the head position at its stamp) has come back, or after
  ``lockstep_timeout_ns`` without it.
* **wall clock** (closed loop as a cell runs): frame k is *exposed* at
  ``t0 + k`` frame periods, whatever the tracker does. It waits to be read
  out, as by a camera driver, in a buffer of ``buffer_frames``; when the
  reader falls further behind (a process stalled, the machine busy), the
  oldest frames are overwritten: they are dropped and never sent, so the
  tracker always works on frames at most ``buffer_frames`` periods old and a
  stall never leaves a backlog behind (``BUFFER_FRAMES``: why the buffer is
  short). A frame is rendered where the head really was, so it also waits
  until the head's feedback reaches its stamp (within ``HEAD_FRESH_NS``), at
  most ``HEAD_WAIT_NS``.

Pause (``paused``) holds every mode; ``step()`` lets one frame out while paused.
"""

from __future__ import annotations

from array import array
from dataclasses import dataclass
from typing import Any

import numpy as np

MAX_BURST = 50  # frames sent in one tick at most (paced: a replay catching up; unpaced)
PACED_LATE_FRAMES = 5  # paced: a replay this many frames behind counts them late
# Wall clock: a tracker that cannot take every frame works, frame after frame, on the
# oldest the buffer holds, so each buffered frame is a frame period of dead time in the
# loop. Two frames absorb a jitter of one period and no more: on a machine that
# ran the whole graph in one process at 400 frames/s, 10 frames gave 16-17 ms
# exposure-to-command latency (p50) and 85-93 % beam on gap on the sine seam, 2
# frames 3-4 ms and 99.5-100 %.
BUFFER_FRAMES = 2
# Wall clock: a frame waits for the head's feedback at its stamp (the camera sees the head
# where it really was; the feedback history then extrapolates over at most HEAD_FRESH_NS,
# 0.5 a t^2 = 10 um at the command's 5000 mm/s^2), for HEAD_WAIT_NS at most.
HEAD_FRESH_NS = 2_000_000
HEAD_WAIT_NS = 20_000_000
LATE_NS = 2 * HEAD_FRESH_NS  # wall clock: a frame sent later than this after its exposure


@dataclass(frozen=True)
class WallClockDue:
    """What a wall-clock tick does: drop the ``drop`` oldest due frames (overwritten in
    the camera's buffer), then send ``send`` frames."""

    drop: int
    send: int


class ReplaySchedule:
    """The replay's clock: which frame goes out when (see the module doc).

    Args:
        period_ns: the camera's frame period.
        rate: paced replay speed (1 = real time, 0 = unpaced); 1 on the wall clock.
        lockstep: release each frame on the previous frame's estimate.
        wall_clock: frames exposed on the system clock (closed loop, no lock-step).
        closed_loop: lock-step also waits for the head position at the frame's stamp.
        lockstep_timeout_ns: lock-step: an estimate that does not come back within this
            releases the next frame anyway.
        buffer_frames: wall clock: frames the camera holds for the reader at most.
    """

    def __init__(self, period_ns: int, *, rate: float = 1.0, lockstep: bool = False,
                 wall_clock: bool = False, closed_loop: bool = False,
                 lockstep_timeout_ns: int = 1_000_000_000, buffer_frames: int = BUFFER_FRAMES
                 ) -> None:
        if period_ns <= 0 or buffer_frames < 1:
            raise ValueError("period_ns > 0 and buffer_frames >= 1 are needed")
        self.period_ns = period_ns
        self.rate = rate
        self.lockstep = lockstep
        self.wall_clock = wall_clock
        self.closed_loop = closed_loop
        self.lockstep_timeout_ns = lockstep_timeout_ns
        self.buffer_frames = buffer_frames
        self.paused = False
        self.sent = 0  # frames sent
        self.dropped = 0  # wall clock: frames overwritten before they were read
        self.late = 0  # frames counted late (paced: behind; wall clock: sent > LATE_NS)
        self.worst_late_ns = 0
        self.lags_ns = array("q")  # how long after its due time each frame left
        self.t0_ns = 0  # wall clock: the first frame's exposure
        self.estimate_ns = -1  # lock-step: the newest stamp whose estimate came back
        self.head_ns = -1  # the newest stamp of head feedback
        self.waiting_for: int | None = None  # lock-step: the stamp whose estimate is due
        self.sent_at_ns = 0  # monotonic time of the last frame sent
        self._anchor: tuple[int, int, int] | None = None  # paced: monotonic, frames, wall

    # ------------------------------------------------------------- wall clock
    def start_wall_clock(self, first_exposure_ns: int) -> None:
        """Frames are exposed from ``first_exposure_ns`` on (system clock)."""
        self.t0_ns = first_exposure_ns

    @property
    def handled(self) -> int:
        """Frames sent or dropped: the index of the next frame to expose or send."""
        return self.sent + self.dropped

    def exposure_ns(self, k: int) -> int:
        """Wall clock: frame k's exposure time (its stamp)."""
        return self.t0_ns + k * self.period_ns

    def wall_clock_due(self, now_ns: int) -> WallClockDue:
        """At ``now_ns``: the frames to drop (older than the buffer holds) and to send
        (exposed, and the head's feedback has reached them or waited long enough)."""
        if self.paused:
            return WallClockDue(0, 0)
        exposed = (now_ns - self.t0_ns) // self.period_ns + 1 - self.handled
        if exposed <= 0:
            return WallClockDue(0, 0)
        drop = max(exposed - self.buffer_frames, 0)
        send = 0
        for k in range(self.handled + drop, self.handled + exposed):
            stamp = self.exposure_ns(k)
            if self.head_ns < stamp - HEAD_FRESH_NS and now_ns - stamp < HEAD_WAIT_NS:
                break
            send += 1
        return WallClockDue(drop, send)

    def dropped_frame(self) -> int:
        """Wall clock: the next frame was overwritten; its exposure time (its stamp)."""
        stamp = self.exposure_ns(self.handled)
        self.dropped += 1
        return stamp

    # ----------------------------------------------------------------- paced
    def paced_due(self, now_mono_ns: int, now_wall_ns: int) -> int:
        """Paced or unpaced replay at ``now``: how many frames to send."""
        if self.paused:
            self._anchor = None  # the pace restarts from where it is
            return 0
        if self.rate <= 0:
            return MAX_BURST
        if self._anchor is None:
            self._anchor = (now_mono_ns, self.sent, now_wall_ns)
        behind = self._anchor[1] + int((now_mono_ns - self._anchor[0]) * self.rate
                                       / self.period_ns) + 1 - self.sent
        if behind > PACED_LATE_FRAMES:
            self.late += behind - 1
        return max(min(behind, MAX_BURST), 0)

    def due_ns(self) -> int | None:
        """When the frame about to be sent is due (system clock): its exposure on the wall
        clock, its paced time in a paced replay; None when nothing sets a due time
        (lock-step, unpaced, a pace not yet anchored)."""
        a = self._anchor
        if self.wall_clock:
            return self.exposure_ns(self.handled)
        if a is None or self.lockstep or self.rate <= 0:
            return None
        return a[2] + int((self.sent - a[1]) * self.period_ns / self.rate)

    # ------------------------------------------------------------- lock-step
    def released(self) -> bool:
        """Lock-step: the frame in flight has come back (estimate, and in closed loop the
        head position at its stamp) and the next may go."""
        w = self.waiting_for
        if w is None or not self.lockstep or self.paused:
            return False
        return self.estimate_ns >= w and (not self.closed_loop or self.head_ns >= w)

    def timed_out(self, now_mono_ns: int) -> bool:
        """Lock-step: the frame in flight never came back within the timeout."""
        return self.waiting_for is not None and not self.paused and \
            now_mono_ns - self.sent_at_ns > self.lockstep_timeout_ns

    def estimate(self, stamp_ns: int) -> None:
        """An estimate of the frame stamped ``stamp_ns`` came back."""
        self.estimate_ns = max(self.estimate_ns, stamp_ns)

    def head(self, stamp_ns: int) -> None:
        """Head feedback stamped ``stamp_ns`` came."""
        self.head_ns = max(self.head_ns, stamp_ns)

    # ---------------------------------------------------------------- common
    def sent_frame(self, stamp_ns: int, now_mono_ns: int, sent_wall_ns: int,
                   due_wall_ns: int | None) -> None:
        """A frame stamped ``stamp_ns`` left at ``sent_wall_ns``; ``due_wall_ns``: when it
        was due (None: unpaced, no lag kept)."""
        self.sent += 1
        self.waiting_for = stamp_ns
        self.sent_at_ns = now_mono_ns
        if due_wall_ns is None:
            return
        lag = sent_wall_ns - due_wall_ns
        self.lags_ns.append(lag)
        if self.wall_clock and lag > LATE_NS:
            self.late += 1
            self.worst_late_ns = max(self.worst_late_ns, lag)

    def lag_percentiles_ms(self) -> tuple[float, float, float] | None:
        """How long after due the frames left: p50, p99, max (ms); None when none kept."""
        if not self.lags_ns:
            return None
        lag = np.frombuffer(self.lags_ns, dtype=np.int64) / 1e6
        return float(np.percentile(lag, 50)), float(np.percentile(lag, 99)), float(lag.max())

    def figures(self) -> dict[str, Any]:
        """What the schedule did (``sent``; paced: ``sent_after_due_ms``; on the wall clock
        ``kept_real_time``, ``late``, ``worst_late_ms``, ``dropped``)."""
        out: dict[str, Any] = {"sent": self.sent, "wall_clock": self.wall_clock}
        lag = self.lag_percentiles_ms()
        if lag is not None:
            out["sent_after_due_ms"] = {"p50_ms": lag[0], "p99_ms": lag[1], "max_ms": lag[2]}
        if self.wall_clock:
            out.update(kept_real_time=not (self.late or self.dropped), late=self.late,
                       worst_late_ms=self.worst_late_ns / 1e6, dropped=self.dropped)
        return out


def replay_line(f: dict[str, Any], late_ms: float, settle_ms: float) -> str:
    """A replay's figures (``ReplaySchedule.figures`` with ``elapsed_s``, ``frames_per_s``
    and, in closed loop, ``beam_on_gap`` and ``max_abs_deviation_mm``) as its last line;
    ``late_ms``: when a frame counts late, ``settle_ms``: when beam on gap starts."""
    line = (f"replay finished: {f['sent']} frames in {f['elapsed_s']:.2f} s "
            f"({f['frames_per_s']:.0f} frames/s)")
    lag = f.get("sent_after_due_ms")
    if lag is not None:
        line += (f"; sent after due p50 {lag['p50_ms']:.3f} ms, p99 {lag['p99_ms']:.3f} ms, "
                 f"max {lag['max_ms']:.3f} ms")
    if f["wall_clock"]:
        line += ("; kept real time" if f["kept_real_time"] else
                 f"; did NOT keep real time: {f['late']} frames sent more than "
                 f"{late_ms:g} ms late (worst {f['worst_late_ms']:.1f} ms), "
                 f"{f['dropped']} dropped by the camera (the tracker was behind)")
    if "beam_on_gap" in f:
        line += (f"; beam on gap {f['beam_on_gap']:.2%} after {settle_ms:.0f} ms, max "
                 f"|deviation| {f['max_abs_deviation_mm']:.4f} mm")
    return line
