"""Kalman filter on the same ``GapStateModel``: the baseline and the fallback."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gap_tracking.estimation.model import GapStateModel


@dataclass(frozen=True)
class KfEstimate:
    """One step's result: beam deviation (mm), its variance (mm^2), the seam rate (mm/s)."""

    mean_mm: float
    var_mm2: float
    rate_mm_s: float
    updated: bool


class KalmanFilter:
    """Linear Kalman filter of Eq. 14-15 (Gaussian noise: the Student-t's variance).

    Args:
        model: the state-space model.
        init_std_mm: prior std of x1 and x3 at k = 0.
        init_rate_std_mm_s: prior std of x2.
    """

    def __init__(self, model: GapStateModel, init_std_mm: float = 0.3,
                 init_rate_std_mm_s: float = 1.0) -> None:
        self.model = model
        self.h = model.h
        self.init_std_mm = init_std_mm
        self.init_rate_std_mm_s = init_rate_std_mm_s
        self.reset()

    def reset(self) -> None:
        """Zero state, broad prior."""
        m = self.model
        self.x = np.zeros(m.dim)
        diag = [self.init_std_mm ** 2, self.init_rate_std_mm_s ** 2, self.init_std_mm ** 2]
        diag += [m.vibration_std_mm ** 2] * (m.dim - 3)
        self.p = np.diag(diag)
        self._dt = math.nan

    def predict(self, dt_s: float, head_move_mm: float = 0.0) -> None:
        """x = A x - [dh, 0, 0, ...]; P = A P A^T + Q."""
        dt = self.model.clip_dt(dt_s)
        if dt != self._dt:  # frames come at a fixed rate: build A and Q once per dt
            self._dt = dt
            self._a = self.model.transition_matrix(dt)
            self._q = self.model.process_covariance(dt)
        a = self._a
        self.x = a @ self.x
        self.x[0] -= head_move_mm
        self.p = a @ self.p @ a.T + self._q

    def step(self, y_mm: float, dt_s: float, head_move_mm: float = 0.0) -> KfEstimate:
        """Predict, then update with ``y_mm`` (NaN: predict only)."""
        self.predict(dt_s, head_move_mm)
        h = self.h
        if math.isfinite(y_mm):
            ph = self.p @ h
            s = float(h @ ph) + self.model.measurement_variance()
            k = ph / s
            self.x = self.x + k * (y_mm - float(h @ self.x))
            self.p = self.p - np.outer(k, ph)
            self.p = 0.5 * (self.p + self.p.T)
        return KfEstimate(float(h @ self.x), float(h @ self.p @ h), float(self.x[1]),
                          math.isfinite(y_mm))
