"""Kalman filter on the same ``GapStateModel``: the baseline and the fallback."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gap_tracking.estimation.model import H, GapStateModel


@dataclass(frozen=True)
class KfEstimate:
    """One step's result (mm, mm^2, mm/s)."""

    mean_mm: float
    var_mm2: float
    rate_mm_s: float
    updated: bool


class KalmanFilter:
    """Linear Kalman filter of Eq. 14-15 (Gaussian noise: the Student-t's variance).

    Args:
        model: the state-space model.
        init_var_mm2: prior variance of x1 and x3 at k = 0 (x2 gets init_var / s^2).
    """

    def __init__(self, model: GapStateModel, init_std_mm: float = 0.3,
                 init_rate_std_mm_s: float = 1.0) -> None:
        self.model = model
        self.init_std_mm = init_std_mm
        self.init_rate_std_mm_s = init_rate_std_mm_s
        self.reset()

    def reset(self) -> None:
        """Zero state, broad prior."""
        self.x = np.zeros(3)
        self.p = np.diag([self.init_std_mm ** 2, self.init_rate_std_mm_s ** 2,
                          self.init_std_mm ** 2])

    def predict(self, dt_s: float, head_move_mm: float = 0.0) -> None:
        """x = A x - [dh, 0, 0]; P = A P A^T + Q."""
        dt = self.model.clip_dt(dt_s)
        a = self.model.transition_matrix(dt)
        self.x = a @ self.x
        self.x[0] -= head_move_mm
        self.p = a @ self.p @ a.T + self.model.process_covariance(dt)

    def step(self, y_mm: float, dt_s: float, head_move_mm: float = 0.0) -> KfEstimate:
        """Predict, then update with ``y_mm`` (NaN: predict only)."""
        self.predict(dt_s, head_move_mm)
        if math.isfinite(y_mm):
            s = float(H @ self.p @ H) + self.model.measurement_variance()
            k = self.p @ H / s
            self.x = self.x + k * (y_mm - float(H @ self.x))
            self.p = self.p - np.outer(k, H @ self.p)
            self.p = 0.5 * (self.p + self.p.T)
        return KfEstimate(float(self.x[0]), float(self.p[0, 0]), float(self.x[1]),
                          math.isfinite(y_mm))
