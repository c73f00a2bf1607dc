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

import numpy as np

from gap_tracking.estimation import particle_kernels as kernels
from gap_tracking.estimation.filter_base import NOISE_BLOCK, ParticleFilterBase
from gap_tracking.estimation.model import GapStateModel
from gap_tracking.fastrandom import NORMAL_LUT_4096, random_u16


class ParticleFilter(ParticleFilterBase):
    """Bootstrap particle filter on the gap state model: each particle one sampled state,
    ``x`` (dim, N); arguments as ``ParticleFilterBase``."""

    def reset(self) -> None:
        """Uniform particles, weights 1/N (paper step 1)."""
        n, m, s = self.n, self.model, self.settings
        self.x = np.zeros((m.dim, n))
        self.x[0] = self.rng.uniform(-s.init_range_mm, s.init_range_mm, n)
        self.x[1] = self.rng.uniform(-s.init_rate_mm_s, s.init_rate_mm_s, n)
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

    def _kernel_step(self, row: int, y_mm: float, head_move_mm: float
                     ) -> tuple[float, float, float, float, float, bool]:
        self.x, self._uniform, *result = kernels.filter_step(
            self.x, self.logw, self._uniform, self._bits[row], NORMAL_LUT_4096,
            self._uniforms[row], head_move_mm, y_mm, self._record)
        return tuple(result)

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

    def drop_vibration(self, model: GapStateModel) -> None:
        """Go on without the vibration mode (``model`` has none): each particle keeps the
        deviation it observes (x1 + o1), its rate and its weight."""
        self._check_drop(model)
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
        rate_spread = self.settings.init_rate_mm_s
        self.x[1] = rate + self.rng.uniform(-rate_spread, rate_spread, self.n)
        self.x[2] = self.x[0]
        if self.model.has_vibration:
            self.x[0] -= self.x[3]
        self.logw = np.full(self.n, -math.log(self.n))
        self._uniform = True
        self._lost = 0
        self.recoveries += 1
