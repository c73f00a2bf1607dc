"""The head's position at any instant, from stamped (late, lower-rate) feedback.

A robot's position feedback arrives late and at its own rate (250 Hz to
1 kHz), while each camera frame needs the head's position at its own
exposure stamp: the camera rides on the head, so that is the position the
frame was seen from. ``HeadHistory`` keeps the recent stamped positions and
answers ``at(stamp_ns)``:

* between two samples: linear interpolation (``"interpolated"``);
* after the newest sample: linear extrapolation with the velocity between
  the newest sample and the newest one at least ``VELOCITY_BASE_NS`` (2 ms)
  older (two samples that arrive together must not make a velocity), over
  at most ``max_extrapolation_s`` (``"extrapolated"``);
  further out the position stays where that limit puts it (``"stale"``);
* before the oldest sample kept: the oldest position (``"held"``);
* no sample yet: ``None`` (``"unknown"``); the caller chooses the fallback.

Stamps are integer nanoseconds on the clock of the frames; positions in mm.
"""

from __future__ import annotations

import math
from bisect import bisect_left
from dataclasses import dataclass

from gap_tracking.errors import ConfigError
from gap_tracking.units import NS

VELOCITY_BASE_NS = 2_000_000  # extrapolation: velocity over at least this much feedback
# On the wall clock a frame's measurement waits this long at most for the head's feedback
# at its stamp: a 1 kHz feedback's period and its way here, with room (a 250 Hz robot
# interface, KUKA RSI's 4 ms, wants more). The wait is dead time the command law leads
# over (it knows each frame's age), while an extrapolated head is an error the loop feeds
# back: on a 2-core VM, the cell deployment on sine extrapolating, the estimator's head
# was off the axis' by up to 0.8 mm (rms 0.2) in a run whose beam stayed on the gap 57 %
# of the time, and the vibration looks found the loop's own ringing (29-38 Hz) as a mode.
HEAD_WAIT_S = 0.005


@dataclass(frozen=True)
class HeadSample:
    """The head's lateral position (mm) at a stamp, and how it was found."""

    position_mm: float | None
    source: str  # "interpolated", "extrapolated", "stale", "held", "unknown"


class HeadHistory:
    """Recent stamped head positions.

    Args:
        max_extrapolation_s: how far past the newest sample to extrapolate (s).
        capacity: samples kept (1000 = 1 s of a 1 kHz feedback).
    """

    def __init__(self, max_extrapolation_s: float = 0.02, capacity: int = 1000) -> None:
        if not (math.isfinite(max_extrapolation_s) and max_extrapolation_s >= 0):
            raise ConfigError(f"max_extrapolation_s must be >= 0, got {max_extrapolation_s!r}")
        if capacity < 2:
            raise ConfigError(f"capacity must be >= 2, got {capacity!r}")
        self.max_extrapolation_ns = int(max_extrapolation_s * NS)
        self.capacity = capacity
        self._t: list[int] = []
        self._x: list[float] = []

    def __len__(self) -> int:
        return len(self._t)

    @property
    def newest_ns(self) -> int | None:
        """Stamp of the newest sample, or None."""
        return self._t[-1] if self._t else None

    def add(self, stamp_ns: int, position_mm: float) -> None:
        """One feedback sample; non-finite positions are ignored, a repeated stamp replaces."""
        if not math.isfinite(position_mm):
            return
        t, x = self._t, self._x
        if not t or stamp_ns > t[-1]:
            t.append(stamp_ns)
            x.append(position_mm)
        else:  # late or repeated: keep the list sorted
            i = bisect_left(t, stamp_ns)
            if i < len(t) and t[i] == stamp_ns:
                x[i] = position_mm
            else:
                t.insert(i, stamp_ns)
                x.insert(i, position_mm)
        if len(t) > 2 * self.capacity:
            del t[:-self.capacity], x[:-self.capacity]

    def at(self, stamp_ns: int) -> HeadSample:
        """The position at ``stamp_ns`` (see the module docstring for the cases)."""
        t, x = self._t, self._x
        if not t:
            return HeadSample(None, "unknown")
        if stamp_ns >= t[-1]:
            if stamp_ns == t[-1] or len(t) == 1:
                return HeadSample(x[-1], "interpolated" if stamp_ns == t[-1] else "stale")
            ahead = stamp_ns - t[-1]
            j = max(bisect_left(t, t[-1] - VELOCITY_BASE_NS + 1) - 1, 0)
            rate = (x[-1] - x[j]) / (t[-1] - t[j]) if t[j] < t[-1] else 0.0
            if ahead > self.max_extrapolation_ns:
                return HeadSample(x[-1] + rate * self.max_extrapolation_ns, "stale")
            return HeadSample(x[-1] + rate * ahead, "extrapolated")
        if stamp_ns <= t[0]:
            return HeadSample(x[0], "held")
        i = bisect_left(t, stamp_ns)
        t0, t1 = t[i - 1], t[i]
        w = (stamp_ns - t0) / (t1 - t0)
        return HeadSample(x[i - 1] + w * (x[i] - x[i - 1]), "interpolated")
