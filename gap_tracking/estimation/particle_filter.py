"""The particle filter of the paper's section 4.1 on ``GapStateModel``.

Algorithm, per frame: propagate every particle with Eq. 14 (the real time
step, the head's known move), weight by the measurement likelihood
(log-weights), normalise, estimate the weighted mean and variance, resample
when the effective sample size falls below ``ess_threshold * N``
(``ess_threshold = 1``: every frame, as the paper). A NaN measurement is a
predict-only step. When the measurement stays far outside the particle
cloud for ``recover_frames`` frames (all weights collapsed onto the tail),
the cloud is re-drawn around the measurement, keeping the rate estimate.

Particles are one (dim, N) array; the loops over them are compiled
(``particle_kernels``, numba), and noise is drawn in blocks of
``NOISE_BLOCK`` steps as random bytes that the compiled loop maps to
normal samples through a 4096-entry quantile table (``fastrandom``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from gap_tracking.errors import ConfigError
from gap_tracking.estimation import particle_kernels as kernels
from gap_tracking.estimation.model import (R_ESS, R_RECOVER, R_SCHEME, RECORD_SIZE,
                                           GapStateModel)
from gap_tracking.estimation.resampling import SCHEMES
from gap_tracking.fastrandom import NORMAL_LUT_4096, random_u16

NOISE_BLOCK = 8  # rows drawn at once: 50 us a refill (64 rows: 350 us, one frame in 64)


class PfEstimate(NamedTuple):
    """One step's result: beam deviation (mm), its variance (mm^2), the seam rate (mm/s)."""

    mean_mm: float        # weighted mean of the deviation after the update
    var_mm2: float        # its weighted variance
    rate_mm_s: float      # weighted mean of x2
    prior_mean_mm: float  # mean deviation after propagation, before the measurement
    ess: float            # effective sample size after the update
    updated: bool         # False for a predict-only step


class ParticleFilter:
    """Bootstrap particle filter on the gap state model.

    Args:
        model: the state-space model (Eq. 13-15).
        n_particles: N.
        rng: the generator every draw comes from.
        resampling: a name in ``SCHEMES`` (residual is the paper's).
        ess_threshold: resample when ESS < ess_threshold * N (1.0 = every step).
        init_range_mm: x1 drawn uniformly in +-init_range_mm at k = 0 (paper: uniform).
        init_rate_mm_s: x2 drawn uniformly in +-init_rate_mm_s.
        recover_sigma: a measurement this many spreads away from the cloud counts as lost.
        recover_frames: re-draw the cloud after this many lost frames in a row.
    """

    def __init__(self, model: GapStateModel, n_particles: int, rng: np.random.Generator,
                 resampling: str = "residual", ess_threshold: float = 1.0,
                 init_range_mm: float = 0.5, init_rate_mm_s: float = 1.0,
                 recover_sigma: float = 10.0, recover_frames: int = 5) -> None:
        if n_particles < 2:
            raise ConfigError(f"n_particles must be >= 2, got {n_particles}")
        if resampling not in SCHEMES:
            raise ConfigError(f"resampling {resampling!r} unknown (choose from "
                              f"{', '.join(SCHEMES)})")
        if not 0.0 < ess_threshold <= 1.0:
            raise ConfigError(f"ess_threshold must be in (0, 1], got {ess_threshold!r}")
        self.model = model
        self.n = n_particles
        self.rng = rng
        self.ess_threshold = ess_threshold
        self.resampling = resampling
        self.init_range_mm = init_range_mm
        self.init_rate_mm_s = init_rate_mm_s
        self.recover_sigma = recover_sigma
        self.recover_frames = recover_frames
        self.recoveries = 0
        self._read_model()
        self.reset()

    def _read_model(self) -> None:
        """The parameter record of the compiled step: the filter's settings, and the
        model's terms (rewritten when the time step changes)."""
        self._record = np.zeros(RECORD_SIZE)
        self._record[R_ESS] = self.ess_threshold
        self._record[R_SCHEME] = SCHEMES[self.resampling]
        self._record[R_RECOVER] = self.recover_sigma
        self._record_dt = math.nan

    def reset(self) -> None:
        """Uniform particles, weights 1/N (paper step 1)."""
        n, m = self.n, self.model
        self.x = np.zeros((m.dim, n))
        self.x[0] = self.rng.uniform(-self.init_range_mm, self.init_range_mm, n)
        self.x[1] = self.rng.uniform(-self.init_rate_mm_s, self.init_rate_mm_s, n)
        self.x[2] = self.x[0]
        if m.has_vibration:
            self.x[3:] = m.vibration_std_mm * self.rng.standard_normal((2, n))
        self.logw = np.full(n, -math.log(n))
        self._uniform = True
        self._lost = 0
        self._row = NOISE_BLOCK  # draw a block at the first step

    def _refill(self) -> None:
        """Draw the next NOISE_BLOCK steps' random uint16 rows and resampling uniforms."""
        rows = 4 + 2 * self.model.has_vibration
        self._bits = random_u16(self.rng, (NOISE_BLOCK, rows, self.n))
        self._uniforms = self.rng.random((NOISE_BLOCK, self.n))
        self._row = 0

    def step(self, y_mm: float, dt_s: float, head_move_mm: float = 0.0) -> PfEstimate:
        """Predict, then update with measurement ``y_mm`` (NaN: predict only)."""
        dt = self.model.clip_dt(dt_s)
        if dt != self._record_dt:
            self.model.step_record(dt, self._record)
            self._record_dt = dt
        if self._row >= NOISE_BLOCK:
            self._refill()
        row = self._row
        self._row += 1
        self.x, self._uniform, mean, var, rate, prior, ess, lost = kernels.filter_step(
            self.x, self.logw, self._uniform, self._bits[row], NORMAL_LUT_4096,
            self._uniforms[row], head_move_mm, y_mm, self._record)
        updated = math.isfinite(y_mm)
        if updated:
            self._lost = self._lost + 1 if lost else 0
            if self._lost >= self.recover_frames:
                self._recover(y_mm, rate)
        return PfEstimate(mean, var, rate, prior, ess, updated)

    def adopt(self, model: GapStateModel, state: np.ndarray, spread: np.ndarray) -> None:
        """Go on with another model (a vibration mode found: another state size), the
        particles drawn around ``state`` (dim,) with std ``spread`` (dim,), x3 = x1,
        equal weights."""
        self.model = model
        self._read_model()
        self.x = state[:, None] + spread[:, None] * self.rng.standard_normal((model.dim, self.n))
        self.x[2] = self.x[0]
        self.logw = np.full(self.n, -math.log(self.n))
        self._uniform = True
        self._lost = 0
        self._row = NOISE_BLOCK  # the noise rows follow the state size

    def retune(self, model: GapStateModel) -> None:
        """Go on with another model of the same state size (a refined vibration
        frequency), the particles as they are."""
        if model.dim != self.model.dim:
            raise ConfigError(f"retune keeps the state size ({self.model.dim}), got {model.dim}")
        self.model = model
        self._read_model()

    def drop_vibration(self, model: GapStateModel) -> None:
        """Go on without the vibration mode (``model`` has none): each particle keeps the
        deviation it observes (x1 + o1), its rate and its weight."""
        if model.has_vibration or not self.model.has_vibration:
            raise ConfigError("drop_vibration goes from a model with a vibration mode to "
                              "one without")
        seen = self.x[0] + self.x[3]
        self.x = np.vstack((seen, self.x[1], seen))
        self.model = model
        self._read_model()
        self._row = NOISE_BLOCK  # the noise rows follow the state size

    def reinit(self, y_mm: float) -> None:
        """Re-draw the cloud's deviations around a measurement after a long unobserved
        stretch. Each particle keeps its rate: predicted through the stretch, the rates
        have spread as much as the model says they may have changed, and a seam that was
        moving when the gap was lost is still moving (a rate drawn anew in
        +-init_rate_mm_s left the estimate behind a curved seam for tens of frames
        after a tack weld)."""
        rates = self.x[1].copy()
        self._recover(y_mm, 0.0)
        self.x[1] = rates
        self._lost = 0

    def _recover(self, y_mm: float, rate: float) -> None:
        """Weights have collapsed onto the tail: re-draw the cloud around the measurement."""
        spread = 3.0 * self.model.meas_std_mm
        self.x[0] = y_mm + self.rng.uniform(-spread, spread, self.n)
        self.x[1] = rate + self.rng.uniform(-self.init_rate_mm_s, self.init_rate_mm_s, self.n)
        self.x[2] = self.x[0]
        if self.model.has_vibration:
            self.x[0] -= self.x[3]
        self.logw = np.full(self.n, -math.log(self.n))
        self._uniform = True
        self._lost = 0
        self.recoveries += 1
