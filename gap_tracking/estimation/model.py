"""The state-space model of the paper's Eqs. 13-15, with the head's motion as a known input.

State X = [x1, x2, x3] = [deviation y_dev(k) (mm), its rate v(k) (mm/s),
y_dev(k-1) (mm)]. Transition (Eq. 14) with the real time t between frames:

    X(k) = A(t) X(k-1) + B(t) W(k) - [dh, 0, 0],   A = [[1, t, 0], [0, 1, 0], [1, 0, 0]],
    B = [t^2/2, t, 0]

W is the seam's acceleration noise (mm/s^2). ``dh`` is the lateral move of
the head since the previous frame (mm, known from position feedback or the
commands sent): the deviation is gap - beam, so when the head moves toward
the gap the deviation shrinks by exactly that much, and the filter must not
read it as seam motion (SPEC section 2, closed loop). The rate x2 is the
seam's own rate, head motion excluded.

Measurement (Eq. 15): Y(k) = H X(k) + M(k), H = [1, 0, 0].

An optional jump component (probability ``jump_prob`` per frame, spread
``jump_mm``) models tacks and fixture steps the constant-rate model cannot
follow; ``jump_prob = 0`` is the paper's model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gap_tracking.errors import ConfigError

H = np.array([1.0, 0.0, 0.0])


@dataclass(frozen=True)
class GapStateModel:
    """Eq. 14-15 with known head input, Gaussian or Student-t measurement noise.

    Args:
        accel_std_mm_s2: std of W, the seam's lateral acceleration.
        meas_std_mm: scale of the measurement noise M.
        meas_dof: Student-t degrees of freedom of M; 0 means Gaussian.
        jump_prob: probability per frame that the deviation jumps (0 = paper).
        jump_mm: std of such a jump.
        max_dt_s: longest time step taken as one step (longer gaps are clipped).
    """

    accel_std_mm_s2: float = 40.0
    meas_std_mm: float = 0.03
    meas_dof: float = 4.0
    jump_prob: float = 0.0
    jump_mm: float = 0.15
    max_dt_s: float = 0.05

    def __post_init__(self) -> None:
        for name in ("accel_std_mm_s2", "meas_std_mm", "jump_mm", "max_dt_s"):
            value = getattr(self, name)
            if not math.isfinite(value) or value <= 0.0:
                raise ConfigError(f"GapStateModel.{name} must be > 0, got {value!r}")
        if not 0.0 <= self.jump_prob < 1.0 or not math.isfinite(self.jump_prob):
            raise ConfigError(f"GapStateModel.jump_prob must be in [0, 1), got {self.jump_prob!r}")
        if not math.isfinite(self.meas_dof) or self.meas_dof < 0.0:
            raise ConfigError(f"GapStateModel.meas_dof must be >= 0, got {self.meas_dof!r}")

    def clip_dt(self, dt_s: float) -> float:
        """The time step actually used: positive, at most max_dt_s."""
        if not math.isfinite(dt_s) or dt_s <= 0.0:
            raise ConfigError(f"time step must be > 0 s, got {dt_s!r} (stamps out of order?)")
        return min(dt_s, self.max_dt_s)

    def transition_matrix(self, dt_s: float) -> np.ndarray:
        """A(t), (3, 3)."""
        return np.array([[1.0, dt_s, 0.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])

    def noise_gain(self, dt_s: float) -> np.ndarray:
        """B(t), (3,)."""
        return np.array([0.5 * dt_s * dt_s, dt_s, 0.0])

    def process_covariance(self, dt_s: float) -> np.ndarray:
        """Q = B B^T var(W) (+ the jump's variance on x1, for the Gaussian filters), (3, 3)."""
        b = self.noise_gain(dt_s)
        q = np.outer(b, b) * self.accel_std_mm_s2 ** 2
        q[0, 0] += self.jump_prob * self.jump_mm ** 2
        return q

    def measurement_variance(self) -> float:
        """Variance of M (mm^2); the Student-t's variance when meas_dof > 2."""
        r2 = self.meas_std_mm ** 2
        return r2 * self.meas_dof / (self.meas_dof - 2.0) if self.meas_dof > 2.0 else r2

    def propagate(self, x1: np.ndarray, x2: np.ndarray, x3: np.ndarray, dt_s: float,
                  head_move_mm: float, w: np.ndarray) -> None:
        """Eq. 14 in place on particle arrays (N,), with noise draws ``w`` ~ N(0, 1) (N,)."""
        accel = self.accel_std_mm_s2 * w
        x3[:] = x1
        x1 += dt_s * x2 + (0.5 * dt_s * dt_s) * accel - head_move_mm
        x2 += dt_s * accel

    def log_likelihood(self, y_mm: float, x1: np.ndarray) -> np.ndarray:
        """log p(y | x1) up to a constant, (N,)."""
        z2 = ((y_mm - x1) / self.meas_std_mm) ** 2
        if self.meas_dof > 0.0:
            return -0.5 * (self.meas_dof + 1.0) * np.log1p(z2 / self.meas_dof)
        return -0.5 * z2
