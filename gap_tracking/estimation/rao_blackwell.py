"""The Rao-Blackwellised particle filter (mixture Kalman filter) on ``GapStateModel``.

Given which frames each particle takes for a seam step (the jump component) and what
measurement-noise precision it draws for each frame (the Student-t likelihood is a Gaussian
whose precision is Gamma(dof/2, dof/2) distributed), the model is linear and Gaussian. So
each particle carries a Kalman filter's mean and covariance instead of one sampled state:
the seam's position and rate are integrated exactly, and only the discrete and the heavy-
tailed parts are sampled. Per frame: predict every particle's Kalman filter with Eq. 14
(the real time step, the head's known move; a jumping particle's position variance grows by
``jump_mm^2``), weight it by its predictive likelihood of the measurement, update it,
estimate the weighted mean and variance (within and between particles), resample when the
effective sample size falls below ``ess_threshold * N``.

Why: the bootstrap filter (``particle_filter``) represents the seam's rate by sampled
values that only the acceleration noise spreads, and resampling thins them, so at the
measurement's real noise it loses the rate and must be run on a wider model than the data's.
Here the rate is exact in every particle: the same model as the bootstrap filter's,
at the measurement's own noise, tracks a curved seam as a Kalman filter does, keeps the
heavy-tailed likelihood against spatter outliers, and needs far fewer particles.

The same interface as ``ParticleFilter`` (both extend ``ParticleFilterBase``: ``step``,
``reinit``, ``adopt``, ``retune``, ``drop_vibration``): the estimator runs either.
"""

from __future__ import annotations

import math

import numpy as np

from gap_tracking.estimation import rao_blackwell_kernels as kernels
from gap_tracking.estimation.filter_base import NOISE_BLOCK, ParticleFilterBase
from gap_tracking.estimation.model import GapStateModel
from gap_tracking.fastrandom import random_u16


class RaoBlackwellParticleFilter(ParticleFilterBase):
    """Particles of Kalman filters on the gap state model; arguments as
    ``ParticleFilterBase``.

    ``x`` (dim, N) holds the particles' Kalman means, ``p`` (dim, dim, N) their
    covariances. At k = 0 every particle has the uniform prior's mean and variance
    (x1 in +-init_range_mm, x2 in +-init_rate_mm_s).
    """

    def _read_model(self) -> None:
        super()._read_model()
        self._h = self.model.h

    def _prior(self, mean: np.ndarray, var: np.ndarray) -> None:
        """Every particle at ``mean`` (dim,) with the diagonal variance ``var`` (dim,); x3,
        the previous deviation, equal to x1."""
        n = self.n
        self.x = np.repeat(np.asarray(mean, dtype=float)[:, None], n, axis=1)
        self.x[2] = self.x[0]
        cov = np.diag(np.asarray(var, dtype=float))
        cov[2, 2] = cov[0, 2] = cov[2, 0] = cov[0, 0]
        self.p = np.repeat(cov[:, :, None], n, axis=2)
        self.logw = np.full(n, -math.log(n))
        self._lost = 0

    def reset(self) -> None:
        """Every particle the uniform prior's moments, weights 1/N."""
        m = self.model
        var = np.zeros(m.dim)
        var[0] = self.settings.init_range_mm ** 2 / 3.0
        var[1] = self.settings.init_rate_mm_s ** 2 / 3.0
        if m.has_vibration:
            var[3:] = m.vibration_std_mm ** 2
        self._prior(np.zeros(m.dim), var)
        self._row = NOISE_BLOCK  # draw a block at the first step

    def _refill(self) -> None:
        """Draw the next NOISE_BLOCK steps' jump bits, noise precisions and resampling
        uniforms."""
        m, shape = self.model, (NOISE_BLOCK, self.n)
        self._jumps = random_u16(self.rng, shape)
        if m.meas_dof > 0.0:
            self._precision = self.rng.gamma(0.5 * m.meas_dof, 2.0 / m.meas_dof, shape)
        else:
            self._precision = np.ones(shape)
        self._uniforms = self.rng.random(shape)
        self._row = 0

    def _new_time_step(self, dt: float) -> None:
        m = self.model
        self._a = m.transition_matrix(dt)
        self._q = m.process_covariance(dt)
        self._q[0, 0] -= m.jump_prob * m.jump_mm ** 2  # the particles draw the jumps

    def _kernel_step(self, row: int, y_mm: float, head_move_mm: float
                     ) -> tuple[float, float, float, float, float, bool]:
        self.x, self.p, *result = kernels.filter_step(
            self.x, self.p, self.logw, self._a, self._q, self._h, self._jumps[row],
            self._precision[row], self._uniforms[row], head_move_mm, y_mm, self._record)
        return tuple(result)

    def adopt(self, model: GapStateModel, state: np.ndarray, spread: np.ndarray) -> None:
        """Go on with another model (a vibration mode found: another state size), every
        particle at ``state`` (dim,) with std ``spread`` (dim,), x3 = x1, equal weights."""
        self.model = model
        self._read_model()
        self._prior(state, np.asarray(spread, dtype=float) ** 2)
        self._row = NOISE_BLOCK

    def drop_vibration(self, model: GapStateModel) -> None:
        """Go on without the vibration mode (``model`` has none): each particle keeps the
        deviation it observes (x1 + o1) with its variance, its rate and its weight."""
        self._check_drop(model)
        t = np.array([[1.0, 0.0, 0.0, 1.0, 0.0], [0.0, 1.0, 0.0, 0.0, 0.0],
                      [1.0, 0.0, 0.0, 1.0, 0.0]])
        self.x = t @ self.x
        self.p = np.ascontiguousarray(np.einsum("ij,jkn,lk->iln", t, self.p, t))
        self.model = model
        self._read_model()
        self._row = NOISE_BLOCK

    def reinit(self, y_mm: float) -> None:
        """Re-centre every particle's deviation on a measurement after a long unobserved
        stretch or a confirmed step. Each particle keeps its rate and the rate's variance:
        a seam that was moving when the gap was lost is still moving."""
        rates, rate_var = self.x[1].copy(), self.p[1, 1].copy()
        self._recover(y_mm, 0.0)
        self.x[1], self.p[1, 1] = rates, rate_var
        self._lost = 0

    def _recover(self, y_mm: float, rate: float) -> None:
        """The measurement is far outside the particles: start them over around it (the
        vibration mode's state kept), the rate around ``rate``."""
        m = self.model
        mean = np.zeros(m.dim)
        var = np.zeros(m.dim)
        mean[0], mean[1] = y_mm, rate
        var[0] = 3.0 * m.meas_std_mm ** 2  # uniform in +-3 scales
        var[1] = self.settings.init_rate_mm_s ** 2 / 3.0
        if m.has_vibration:
            osc, osc_p = self.x[3:].copy(), self.p[3:, 3:].copy()
        self._prior(mean, var)
        if m.has_vibration:
            self.x[3:], self.p[3:, 3:] = osc, osc_p
            self.x[0] -= self.x[3]
            self.x[2] = self.x[0]
        self.recoveries += 1
