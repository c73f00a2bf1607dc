"""The state-space model of the paper's Eqs. 13-15, with the head's motion as a known input.

State X = [x1, x2, x3] = [seam deviation y_dev(k) (mm), its rate v(k)
(mm/s), y_dev(k-1) (mm)]. Transition (Eq. 14) with the real time t between
frames:

    X(k) = A(t) X(k-1) + B(t) W(k) - [dh, 0, 0],   A = [[1, t, 0], [0, 1, 0], [1, 0, 0]],
    B = [t^2/2, t, 0]

W is the seam's acceleration noise (mm/s^2). ``dh`` is the lateral move of
the head since the previous frame (mm, known from position feedback or the
commands sent): the deviation is gap - beam, so when the head moves toward
the gap the deviation shrinks by exactly that much, and the filter must not
read it as seam motion (the closed loop). The rate x2 is the
seam's own rate, head motion excluded.

Measurement (Eq. 15): Y(k) = H X(k) + M(k), H = [1, 0, 0].

Optional extensions, all off in the paper's model:

* a direct **position noise** (``pos_std_mm`` per frame, a random walk) for
  the robot's own path jitter;
* a **jump** component (probability ``jump_prob`` per frame, spread
  ``jump_mm``) for tacks and fixture steps the constant-rate model cannot
  follow;
* a **vibration mode** of the robot (``vibration_hz`` > 0): two more states
  [o1, o2], a lightly damped oscillator at the cell's known structural
  frequency driven by noise, stationary std ``vibration_std_mm``. The beam
  deviation is then x1 + o1 (H = [1, 0, 0, 1, 0]).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gap_tracking.config import FilterParams
from gap_tracking.errors import ConfigError

# The parameter record of one compiled particle step (float64, ``RECORD_SIZE``): the
# model's slots, written by ``GapStateModel.step_record``, then the filter's own settings,
# written once by the particle filter.
(R_DT, R_ACCEL, R_POS, R_JUMP_LEVEL, R_JUMP_MM, R_VIBRATION, R_OSC_C, R_OSC_S, R_OSC_Q,
 R_SCALE, R_DOF, R_ESS, R_SCHEME, R_RECOVER) = range(14)
RECORD_SIZE = 14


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
        vibration_hz: frequency of the robot's vibration mode (0 = none, the paper).
        vibration_std_mm: its stationary std.
        vibration_damping: its damping ratio.
        pos_std_mm: std of a direct position noise on x1 per ``pos_period_s`` (random
            walk): the robot's own path jitter; keeps a collapsed particle cloud alive.
        pos_period_s: the period ``pos_std_mm`` is given per (the nominal frame period).

    No defaults of its own: ``from_params`` builds it from ``FilterParams``.
    """

    accel_std_mm_s2: float
    meas_std_mm: float
    meas_dof: float
    jump_prob: float
    jump_mm: float
    max_dt_s: float
    vibration_hz: float
    vibration_std_mm: float
    vibration_damping: float
    pos_std_mm: float
    pos_period_s: float

    @classmethod
    def from_params(cls, params: FilterParams, period_s: float = 1e-3) -> "GapStateModel":
        """The model of the filter parameters, the one source of its numbers (``period_s``:
        the nominal frame period, the period ``pos_std_mm`` is given per)."""
        return cls(accel_std_mm_s2=params.accel_std_mm_s2, meas_std_mm=params.meas_std_mm,
                   meas_dof=params.meas_dof, jump_prob=params.jump_prob,
                   jump_mm=params.jump_mm, max_dt_s=params.max_dt_s,
                   vibration_hz=params.vibration_hz,
                   vibration_std_mm=params.vibration_std_mm,
                   vibration_damping=params.vibration_damping,
                   pos_std_mm=params.pos_std_mm, pos_period_s=period_s)

    def __post_init__(self) -> None:
        for name in ("accel_std_mm_s2", "meas_std_mm", "jump_mm", "max_dt_s",
                     "vibration_std_mm", "vibration_damping"):
            value = getattr(self, name)
            if not math.isfinite(value) or value <= 0.0:
                raise ConfigError(f"GapStateModel.{name} must be > 0, got {value!r}")
        if not 0.0 <= self.jump_prob < 1.0 or not math.isfinite(self.jump_prob):
            raise ConfigError(f"GapStateModel.jump_prob must be in [0, 1), got {self.jump_prob!r}")
        for name in ("meas_dof", "vibration_hz", "pos_std_mm"):
            value = getattr(self, name)
            if not math.isfinite(value) or value < 0.0:
                raise ConfigError(f"GapStateModel.{name} must be >= 0, got {value!r}")

    # ------------------------------------------------------------- structure
    @property
    def has_vibration(self) -> bool:
        """True when the state carries the vibration mode."""
        return self.vibration_hz > 0.0

    @property
    def dim(self) -> int:
        """State dimension: 3 (paper) or 5 (with the vibration mode)."""
        return 5 if self.has_vibration else 3

    @property
    def h(self) -> np.ndarray:
        """Measurement row H, (dim,)."""
        return np.array([1.0, 0.0, 0.0, 1.0, 0.0][: self.dim])

    def clip_dt(self, dt_s: float) -> float:
        """The time step actually used: positive, at most max_dt_s."""
        if not math.isfinite(dt_s) or dt_s <= 0.0:
            raise ConfigError(f"time step must be > 0 s, got {dt_s!r} (stamps out of order?)")
        return min(dt_s, self.max_dt_s)

    def oscillator(self, dt_s: float) -> tuple[float, float, float]:
        """(rho cos, rho sin, noise std per step) of the vibration mode over dt."""
        omega = 2.0 * math.pi * self.vibration_hz
        rho = math.exp(-self.vibration_damping * omega * dt_s)
        q = self.vibration_std_mm * math.sqrt(max(1.0 - rho * rho, 1e-12))
        return rho * math.cos(omega * dt_s), rho * math.sin(omega * dt_s), q

    # ------------------------------------------------------ linear-Gaussian view
    def transition_matrix(self, dt_s: float) -> np.ndarray:
        """A(t), (dim, dim)."""
        a = np.eye(self.dim)
        a[:3, :3] = [[1.0, dt_s, 0.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]
        if self.has_vibration:
            c, s, _ = self.oscillator(dt_s)
            a[3:, 3:] = [[c, -s], [s, c]]
        return a

    def noise_gain(self, dt_s: float) -> np.ndarray:
        """B(t) of Eq. 14, (3,)."""
        return np.array([0.5 * dt_s * dt_s, dt_s, 0.0])

    def process_covariance(self, dt_s: float) -> np.ndarray:
        """Q = B B^T var(W) (+ the jump's variance on x1, for the Gaussian filters)."""
        q = np.zeros((self.dim, self.dim))
        b = self.noise_gain(dt_s)
        q[:3, :3] = np.outer(b, b) * self.accel_std_mm_s2 ** 2
        q[0, 0] += self.jump_prob * self.jump_mm ** 2
        q[0, 0] += self.pos_std_mm ** 2 * dt_s / self.pos_period_s
        if self.has_vibration:
            q[3, 3] = q[4, 4] = self.oscillator(dt_s)[2] ** 2
        return q

    def measurement_variance(self) -> float:
        """Variance of M (mm^2); the Student-t's variance when meas_dof > 2."""
        r2 = self.meas_std_mm ** 2
        return r2 * self.meas_dof / (self.meas_dof - 2.0) if self.meas_dof > 2.0 else r2

    # ------------------------------------------------------------ particles
    def step_record(self, dt_s: float, out: np.ndarray) -> None:
        """Write the model's numbers for one particle step over ``dt_s`` (already clipped)
        into the kernel's parameter record ``out`` (the ``R_*`` slots): what the compiled
        step applies, from this one source."""
        out[R_DT] = dt_s
        out[R_ACCEL] = self.accel_std_mm_s2
        out[R_POS] = self.pos_std_mm * math.sqrt(dt_s / self.pos_period_s)
        out[R_JUMP_LEVEL] = round(self.jump_prob * 65536.0)  # P(uint16 draw < level)
        out[R_JUMP_MM] = self.jump_mm
        out[R_VIBRATION] = float(self.has_vibration)  # the state carries o1, o2
        out[R_OSC_C], out[R_OSC_S], out[R_OSC_Q] = \
            self.oscillator(dt_s) if self.has_vibration else (1.0, 0.0, 0.0)
        out[R_SCALE] = self.meas_std_mm
        out[R_DOF] = self.meas_dof
