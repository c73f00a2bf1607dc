"""How the seam curves, as the filter sees it: the acceleration noise it asks for, and
how far it bends while the filter coasts.

The filter's own rate over the last ``coast_curve_frames`` measured frames gives
the seam's acceleration (their least-squares slope). Two uses:

* **following** (``accel_follow_ratio`` > 0): every ``ACCEL_EVERY`` frames the
  acceleration noise the model should have, ``accel_follow_ratio`` times the
  seam's RMS acceleration (its square smoothed over ``ACCEL_SMOOTH_FRAMES``),
  never below ``accel_std_mm_s2``; the model is changed when it differs by
  ``ACCEL_STEP``. A seam curving faster than the configured model allows is
  lagged otherwise (a 3 Hz, 0.3 mm seam: 1.2x the measurement's error).
* **coasting**: without a measurement the model goes on straight at the last
  rate, a curved seam does not; it goes on as the rate last changed, 0.5 a t^2
  since the last measurement.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Callable

import numpy as np

from gap_tracking.config import FilterParams

ACCEL_EVERY = 16
ACCEL_SMOOTH_FRAMES = 200
ACCEL_STEP = 1.2


class SeamCurve:
    """The seam's acceleration from the filter's rates; the noise to follow it with."""

    def __init__(self, params: FilterParams) -> None:
        self.params = params
        self.reset()

    def reset(self) -> None:
        """Forget every rate: the configured acceleration noise again."""
        p = self.params
        self.accel_std_mm_s2 = p.accel_std_mm_s2  # the model's, as it follows the seam
        self._accel_ms = 0.0  # the seam's acceleration, mean square (mm^2/s^4)
        self._accel_frames = 0
        # The filter's seam rate over the last coast_curve_frames measured frames (stamp s,
        # mm/s), and while coasting: the seam's acceleration then and the time since.
        self._rates: deque[tuple[float, float]] = deque(maxlen=max(p.coast_curve_frames, 1))
        self._coast_accel = 0.0
        self._coast_s: float | None = None

    def add_rate(self, t_s: float, rate_mm_s: float) -> None:
        """The filter's rate after a measured frame stamped ``t_s``."""
        if self.params.coast_curve_frames > 0:
            self._rates.append((t_s, rate_mm_s))

    def acceleration(self) -> float:
        """The least-squares slope of the filter's rate over the last measured frames
        (mm/s^2); 0 until ``coast_curve_frames`` of them are in."""
        n = self.params.coast_curve_frames
        if n < 2 or len(self._rates) < n:
            return 0.0
        t, rate = np.array(self._rates).T
        t = t - t.mean()
        return float(t @ (rate - rate.mean()) / max(float(t @ t), 1e-300))

    def follow(self) -> float | None:
        """Once a frame: the acceleration noise (mm/s^2) the model should change to now,
        or None (keep it)."""
        p = self.params
        self._accel_frames += 1
        if p.accel_follow_ratio <= 0 or self._accel_frames % ACCEL_EVERY \
                or len(self._rates) < p.coast_curve_frames:
            return None
        a = self.acceleration()
        self._accel_ms += (a * a - self._accel_ms) * min(1.0, ACCEL_EVERY / ACCEL_SMOOTH_FRAMES)
        want = max(p.accel_std_mm_s2, p.accel_follow_ratio * math.sqrt(self._accel_ms))
        if abs(math.log(want / self.accel_std_mm_s2)) <= math.log(ACCEL_STEP):
            return None
        self.accel_std_mm_s2 = want
        return want

    def bend(self, dt_s: float, coasting: bool, clip_dt: Callable[[float], float]) -> float:
        """How far the seam curves in this frame (mm, path frame) while the filter coasts
        (``clip_dt``: the model's time step for ``dt_s``); 0 when not coasting, or with
        fewer frames behind it."""
        if not coasting:
            self._coast_s = None
            return 0.0
        if self._coast_s is None:  # the first frame without a measurement
            self._coast_s, self._coast_accel = 0.0, self.acceleration()
        before = self._coast_s
        self._coast_s = before + clip_dt(dt_s)
        return 0.5 * self._coast_accel * (self._coast_s ** 2 - before ** 2)
