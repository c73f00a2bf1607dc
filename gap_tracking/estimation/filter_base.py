"""What both particle filters share: their settings, their step's frame, their estimate.

A filter here is a set of N weighted particles on ``GapStateModel`` with one step per
frame: predict with the real time step and the head's known move, update with the
measurement (NaN: predict only), resample by ``ess_threshold``. When the measurement stays
far outside the particles for ``recover_frames`` frames, they start over around it. The
compiled loop of each filter (its ``*_kernels`` module) reads the filter's settings and the
model's per-step terms from one parameter record; the random numbers it needs are drawn
in blocks of ``NOISE_BLOCK`` steps.

Subclasses say how particles are represented and drawn: ``reset``, ``_refill`` (the next
block's random numbers), ``_kernel_step`` (one compiled step), ``adopt``,
``drop_vibration``, ``reinit`` and ``_recover``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import NamedTuple

import numpy as np

from gap_tracking.errors import ConfigError
from gap_tracking.estimation.model import (R_ESS, R_RECOVER, R_SCHEME, RECORD_SIZE,
                                           GapStateModel)
from gap_tracking.estimation.resampling import SCHEMES

NOISE_BLOCK = 8  # rows drawn at once: 50 us a refill (64 rows: 350 us, one frame in 64)


class PfEstimate(NamedTuple):
    """One step's result: beam deviation (mm), its variance (mm^2), the seam rate (mm/s)."""

    mean_mm: float        # weighted mean of the deviation after the update
    var_mm2: float        # its weighted variance
    rate_mm_s: float      # weighted mean of x2
    prior_mean_mm: float  # mean deviation after propagation, before the measurement
    ess: float            # effective sample size after the update
    updated: bool         # False for a predict-only step


@dataclass(frozen=True)
class PfSettings:
    """How a particle filter starts, resamples and recovers.

    resampling: a name in ``SCHEMES`` (residual is the paper's). ess_threshold: resample
    when ESS < ess_threshold * N (1.0 = every step). init_range_mm: x1 uniform in
    +-init_range_mm at k = 0 (paper: uniform). init_rate_mm_s: x2 uniform in
    +-init_rate_mm_s at k = 0. recover_sigma: a measurement this many spreads away from
    the particles is lost. recover_frames: start the particles over after this many lost
    frames in a row.
    """

    resampling: str = "residual"
    ess_threshold: float = 1.0
    init_range_mm: float = 0.5
    init_rate_mm_s: float = 1.0
    recover_sigma: float = 10.0
    recover_frames: int = 5

    @classmethod
    def of(cls, params: object) -> "PfSettings":
        """The settings of the same names on ``params`` (a config's ``FilterParams``)."""
        return cls(**{f.name: getattr(params, f.name) for f in fields(cls)})


class ParticleFilterBase:
    """A particle filter on the gap state model (``model``, Eq. 13-15) with
    ``n_particles`` particles, every draw from ``rng``, started, resampled and recovered
    as ``settings`` say."""

    def __init__(self, model: GapStateModel, n_particles: int, rng: np.random.Generator,
                 settings: PfSettings = PfSettings()) -> None:
        if n_particles < 2:
            raise ConfigError(f"n_particles must be >= 2, got {n_particles}")
        if settings.resampling not in SCHEMES:
            raise ConfigError(f"resampling {settings.resampling!r} unknown (choose from "
                              f"{', '.join(SCHEMES)})")
        if not 0.0 < settings.ess_threshold <= 1.0:
            raise ConfigError(f"ess_threshold must be in (0, 1], got "
                              f"{settings.ess_threshold!r}")
        self.model = model
        self.n = n_particles
        self.rng = rng
        self.settings = settings
        self.recoveries = 0
        self._lost = 0
        self._read_model()
        self.reset()

    def _read_model(self) -> None:
        """The parameter record of the compiled step: the filter's settings now, the
        model's terms at the next step (rewritten whenever the time step changes)."""
        self._record = np.zeros(RECORD_SIZE)
        self._record[R_ESS] = self.settings.ess_threshold
        self._record[R_SCHEME] = SCHEMES[self.settings.resampling]
        self._record[R_RECOVER] = self.settings.recover_sigma
        self._record_dt = math.nan

    def _new_time_step(self, dt: float) -> None:
        """Hook: the time step changed to ``dt`` (the record already rewritten)."""

    def reset(self) -> None:
        """Every particle from the prior (x1 in +-init_range_mm, x2 in +-init_rate_mm_s),
        weights 1/N."""
        raise NotImplementedError

    def _refill(self) -> None:
        raise NotImplementedError

    def _kernel_step(self, row: int, y_mm: float, head_move_mm: float
                     ) -> tuple[float, float, float, float, float, bool]:
        """One compiled step on noise row ``row``, the particles rewritten: (mean, var,
        rate, prior mean, ESS, lost), lost when y fell far outside the particles."""
        raise NotImplementedError

    def _recover(self, y_mm: float, rate: float) -> None:
        raise NotImplementedError

    def step(self, y_mm: float, dt_s: float, head_move_mm: float = 0.0) -> PfEstimate:
        """Predict, then update with measurement ``y_mm`` (NaN: predict only)."""
        dt = self.model.clip_dt(dt_s)
        if dt != self._record_dt:
            self.model.step_record(dt, self._record)
            self._new_time_step(dt)
            self._record_dt = dt
        if self._row >= NOISE_BLOCK:
            self._refill()
        row = self._row
        self._row += 1
        mean, var, rate, prior, ess, lost = self._kernel_step(row, y_mm, head_move_mm)
        updated = math.isfinite(y_mm)
        if updated:
            self._lost = self._lost + 1 if lost else 0
            if self._lost >= self.settings.recover_frames:
                self._recover(y_mm, rate)
        return PfEstimate(mean, var, rate, prior, ess, updated)

    def oscillation_mm(self) -> float:
        """The vibration mode's part of the deviation (mm): the weighted mean of o1 over
        the particles as the last step left them; 0 without a mode."""
        if not self.model.has_vibration:
            return 0.0
        w = np.exp(self.logw - self.logw.max())
        return float(w @ self.x[3] / w.sum())

    def retune(self, model: GapStateModel) -> None:
        """Go on with another model of the same state size (a refined vibration
        frequency), the particles as they are."""
        if model.dim != self.model.dim:
            raise ConfigError(f"retune keeps the state size ({self.model.dim}), got {model.dim}")
        self.model = model
        self._read_model()

    def _check_drop(self, model: GapStateModel) -> None:
        """``drop_vibration`` goes from a model with the mode to ``model`` without it."""
        if model.has_vibration or not self.model.has_vibration:
            raise ConfigError("drop_vibration goes from a model with a vibration mode to "
                              "one without")
