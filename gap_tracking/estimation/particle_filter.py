"""The particle filter of the paper's section 4.1 on ``GapStateModel``.

Algorithm, per frame: propagate every particle with Eq. 14 (the real time
step, the head's known move), weight by the measurement likelihood
(log-weights), normalise, estimate the weighted mean and variance, resample
when the effective sample size falls below ``ess_threshold * N``
(``ess_threshold = 1``: every frame, as the paper). A NaN measurement is a
predict-only step. When the measurement stays far outside the particle
cloud for ``recover_frames`` frames (all weights collapsed onto the tail),
the cloud is re-drawn around the measurement, keeping the rate estimate.

Particles are one (dim, N) array, so a resampling step is one fancy-index
copy; noise is drawn in blocks of ``NOISE_BLOCK`` steps to amortise the
generator's per-call overhead.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gap_tracking.errors import ConfigError
from gap_tracking.estimation.model import GapStateModel
from gap_tracking.estimation.resampling import SCHEMES

NOISE_BLOCK = 64


@dataclass(frozen=True)
class PfEstimate:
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
        self.resample = SCHEMES[resampling]
        self.ess_threshold = ess_threshold
        self.init_range_mm = init_range_mm
        self.init_rate_mm_s = init_rate_mm_s
        self.recover_sigma = recover_sigma
        self.recover_frames = recover_frames
        self.recoveries = 0
        self.reset()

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
        self._lost = 0
        self._noise = np.empty((0, m.noise_rows, n))
        self._jumps = np.empty((0, n))
        self._row = 0

    def _draws(self) -> tuple[np.ndarray, np.ndarray | None]:
        if self._row >= self._noise.shape[0]:
            self._noise = self.rng.standard_normal((NOISE_BLOCK, self.model.noise_rows, self.n))
            if self.model.jump_prob > 0.0:
                self._jumps = self.rng.random((NOISE_BLOCK, self.n))
            self._row = 0
        row = self._row
        self._row += 1
        jumps = self._jumps[row] if self.model.jump_prob > 0.0 else None
        return self._noise[row], jumps

    def weights(self) -> np.ndarray:
        """Normalised weights (N,)."""
        w = np.exp(self.logw - self.logw.max())
        return w / w.sum()

    def predict(self, dt_s: float, head_move_mm: float = 0.0) -> None:
        """Propagate the particles one frame (Eq. 14)."""
        w, jumps = self._draws()
        self.model.propagate(self.x, self.model.clip_dt(dt_s), head_move_mm, w)
        if jumps is not None:
            hit = jumps < self.model.jump_prob
            if hit.any():
                self.x[0, hit] += self.model.jump_mm * self.rng.standard_normal(int(hit.sum()))
                self.x[1, hit] = 0.0

    def step(self, y_mm: float, dt_s: float, head_move_mm: float = 0.0) -> PfEstimate:
        """Predict, then update with measurement ``y_mm`` (NaN: predict only)."""
        self.predict(dt_s, head_move_mm)
        w = self.weights()
        dev = self.model.observe(self.x)
        prior_mean = float(w @ dev)
        if not math.isfinite(y_mm):
            return self._summary(w, dev, prior_mean, updated=False)
        spread = math.sqrt(max(float(w @ (dev - prior_mean) ** 2), 0.0))
        if abs(y_mm - prior_mean) > self.recover_sigma * (spread + self.model.meas_std_mm):
            self._lost += 1
            if self._lost >= self.recover_frames:
                self._recover(y_mm, w)
                dev = self.model.observe(self.x)
        else:
            self._lost = 0
        self.logw += self.model.log_likelihood(y_mm, dev)
        top = self.logw.max()
        w = np.exp(self.logw - top)
        total = w.sum()
        self.logw -= top + math.log(total)
        w /= total
        est = self._summary(w, dev, prior_mean, updated=True)
        if est.ess < self.ess_threshold * self.n:
            self.x = self.x[:, self.resample(w, self.rng)]
            self.logw.fill(-math.log(self.n))
        return est

    def _summary(self, w: np.ndarray, dev: np.ndarray, prior_mean: float,
                 updated: bool) -> PfEstimate:
        mean = float(w @ dev)
        var = float(w @ (dev - mean) ** 2)
        return PfEstimate(mean, max(var, 0.0), float(w @ self.x[1]), prior_mean,
                          1.0 / float(w @ w), updated)

    def _recover(self, y_mm: float, w: np.ndarray) -> None:
        """Weights have collapsed onto the tail: re-draw the cloud around the measurement."""
        spread = 3.0 * self.model.meas_std_mm
        rate = float(w @ self.x[1])
        self.x[0] = y_mm + self.rng.uniform(-spread, spread, self.n)
        self.x[1] = rate + self.rng.uniform(-self.init_rate_mm_s, self.init_rate_mm_s, self.n)
        self.x[2] = self.x[0]
        if self.model.has_vibration:
            self.x[0] -= self.x[3]
        self.logw = np.full(self.n, -math.log(self.n))
        self._lost = 0
        self.recoveries += 1
