"""Finding the robot's vibration mode sooner, in a window too short for a spectrum.

``QuickLook`` looks at 80 frames (two cycles of 25 Hz). Every ``every``
frames it fits the trend and a sinusoid at each candidate frequency (a fifth
of a cycle per window apart: 2.5 Hz at 80 frames of 1 ms) by least squares and
keeps the best. The sinusoid counts when it takes out ``f_min`` times the
residual's variance per degree of freedom (the F statistic of the fit; on
white noise, F with 2 and 75 degrees of freedom, a value of 30 at a given
frequency has a chance of 3e-10). It must make 1.5 cycles in the window,
or the trend takes its place, so the quick looks search from 1.5 cycles
per window (19 Hz at 80 frames of 1 ms) up.
The best fit must lie inside the band, not at its edge (a disturbance below
the band fits best at the lowest frequency searched), and fit better than
the other thing a short window may hold: the trend and a step (a seam step
or a re-acquisition passing through). Two looks in a row must see the same
sinusoid: its frequency within 15 %, its amplitude within 0.6x and its
phase, carried forward from the first look to the second, within 0.6 rad.
Frames without a measurement are left out of the fits; half the window must
have one.
The frequency of so short a window is good to a few percent; the estimator
refines it with the longer looks.
"""

from __future__ import annotations

import math

import numpy as np

from gap_tracking.errors import ConfigError
from gap_tracking.estimation.vibration import (HALF_AMPLITUDE_RATIO, HALF_PHASE_RAD, Looks,
                                               VibrationMode, fit_at, fit_sinusoids,
                                               minimum_offset, mode_at, normal_equations)

# Quick looks: a sinusoid makes this many cycles in the window to be told from the trend;
# the candidate frequencies lie this many cycles per window apart; two looks in a row see
# the same sinusoid when its frequency agrees within this share (and amplitude and phase
# as in the halves).
QUICK_MIN_CYCLES = 1.5
QUICK_GRID_CYCLES = 0.2
QUICK_HZ_SHARE = 0.15
# A quick look needs half its frames measured: a least-squares fit, unlike a spectrum, takes
# unevenly spaced samples (a tracker behind a wall-clock camera skips frames).
QUICK_MIN_VALID_SHARE = 0.5


class QuickLook(Looks):
    """Looks for a vibration mode in a short window: least-squares sinusoids (module doc).

    Args:
        period_s: the nominal frame period.
        window: frames per look.
        every: frames between two looks once the window is full.
        min_hz, max_hz: the band searched (from 1.5 cycles per window up).
        f_min: the fit's F statistic a sinusoid must reach.
        confirm: looks in a row that must see the same sinusoid.
    """

    def __init__(self, period_s: float, window: int = 80, every: int = 8,
                 min_hz: float = 8.0, max_hz: float = 200.0, f_min: float = 30.0,
                 confirm: int = 2) -> None:
        lo = max(min_hz, QUICK_MIN_CYCLES / (window * period_s))
        if window < 16 or every < 1 or confirm < 1 or f_min <= 0.0:
            raise ConfigError("quick vibration looks: window >= 16, every >= 1, confirm >= 1 "
                              "and f_min > 0 are needed")
        if not lo + 2.0 * QUICK_GRID_CYCLES / (window * period_s) <= max_hz <= 0.5 / period_s:
            raise ConfigError(f"quick vibration looks of {window} frames: no band left between "
                              f"{lo:g} Hz (1.5 cycles a window) and {max_hz:g} Hz")
        super().__init__(window, every)
        self.period_s, self.f_min, self.confirm = period_s, f_min, confirm
        self.grid_hz = QUICK_GRID_CYCLES / (window * period_s)
        self.grid = np.arange(lo, max_hz + 1e-9, self.grid_hz)
        self._t = (np.arange(window) - (window - 1)) * period_s  # the newest frame at t = 0
        self._trend = np.vander(self._t, 3)
        self._trend_q = np.linalg.qr(self._trend)[0]
        w = 2.0 * math.pi * self.grid[:, None] * self._t[None, :]
        basis = np.concatenate((np.broadcast_to(self._trend, w.shape + (3,)),
                                np.cos(w)[..., None], np.sin(w)[..., None]), axis=2)
        # (frequencies x 5, window): the orthonormal basis of each fit, one row a vector
        self._q = np.ascontiguousarray(np.linalg.qr(basis)[0].transpose(0, 2, 1)
                                       .reshape(-1, window))
        # The other explanation of a short window: the trend and a step after frame j.
        j = self._step_at = np.arange(4, window - 3)
        steps = (np.arange(window)[None, :] >= j[:, None]).astype(float)
        basis = np.concatenate((np.broadcast_to(self._trend, steps.shape + (3,)),
                                steps[..., None]), axis=2)
        self._step_q = np.ascontiguousarray(np.linalg.qr(basis)[0].transpose(0, 2, 1)
                                            .reshape(-1, window))
        self._streak = 0
        self._last: tuple[float, complex] | None = None  # the last look's (Hz, phasor)

    def _look(self) -> VibrationMode | None:
        y = np.fromiter(self._values, float, self.window)
        ok = np.isfinite(y)
        n_ok = int(ok.sum())
        if n_ok < QUICK_MIN_VALID_SHARE * self.window:
            self._streak, self._last = 0, None
            return None
        self.looks += 1
        if n_ok == self.window:
            rss, trend_rss = self._residuals(y, self._q, 5)
        else:  # frames without a measurement (skipped on the wall clock) left out
            rss = fit_sinusoids(self.grid, self._t, self._trend, y, ok)[1]
            c, *_ = np.linalg.lstsq(self._trend[ok], y[ok], rcond=None)
            r = y[ok] - self._trend[ok] @ c
            trend_rss = float(r @ r)
        i = int(np.argmin(rss))
        f_stat = 0.5 * (trend_rss - rss[i]) / max(rss[i] / (n_ok - 5), 1e-300)
        if f_stat < self.f_min or not 0 < i < self.grid.size - 1 \
                or np.min(self._step_residuals(y, ok)) <= rss[i]:
            self._streak, self._last = 0, None
            return None
        hz = float(self.grid[i])
        fit, _ = fit_at(hz, self._t, self._trend, y, ok)
        phasor = complex(fit[3], -fit[4])  # a cos + b sin = Re((a - ib) e^{iwt})
        last, self._last = self._last, (hz, phasor)
        same = last is not None and _same(last, self._last, self.every * self.period_s)
        self._streak = self._streak + 1 if same else 1
        if self._streak < self.confirm:
            return None
        hz += minimum_offset(*rss[i - 1:i + 2]) * self.grid_hz  # through the best three
        return mode_at(hz, self._t, self._trend, y, ok, f_stat)

    def _step_residuals(self, y: np.ndarray, ok: np.ndarray) -> np.ndarray:
        """Residual sums of squares of the trend and a step after each frame j (the
        frames without a measurement left out; their normal equations from suffix sums)."""
        if ok.all():
            return self._residuals(y, self._step_q, 4)[0]
        trend, y = self._trend * ok[:, None], np.where(ok, y, 0.0)
        after = lambda v: np.cumsum(v[::-1], axis=0)[::-1][self._step_at]  # noqa: E731
        gram = np.empty((self._step_at.size, 4, 4))
        gram[:, :3, :3] = trend.T @ trend
        gram[:, 3, :3] = gram[:, :3, 3] = after(trend)
        gram[:, 3, 3] = after(ok.astype(float))
        rhs = np.empty((self._step_at.size, 4))
        rhs[:, :3] = trend.T @ y
        rhs[:, 3] = after(y)
        return normal_equations(gram, rhs, float(y @ y))[1]

    def _residuals(self, y: np.ndarray, q: np.ndarray, k: int) -> tuple[np.ndarray, float]:
        """Residual sums of squares of the least-squares fits to a full window ``y`` whose
        orthonormal bases (``k`` vectors each) are the rows of ``q``, and of the trend
        alone."""
        yy = float(y @ y)
        c = self._trend_q.T @ y
        p = q @ y
        return yy - (p * p).reshape(-1, k).sum(axis=1), yy - float(c @ c)


def _same(first: tuple[float, complex], second: tuple[float, complex], dt_s: float) -> bool:
    """Two looks ``dt_s`` apart saw the same sinusoid ((Hz, phasor at its newest frame)):
    frequency within ``QUICK_HZ_SHARE``, amplitude and phase (the first carried forward)
    as a mode holds over a window's halves."""
    (hz0, z0), (hz1, z1) = first, second
    carried = z0 * np.exp(1j * math.pi * (hz0 + hz1) * dt_s)
    a, b = abs(carried), abs(z1)
    return abs(hz1 - hz0) <= QUICK_HZ_SHARE * hz1 \
        and min(a, b) >= HALF_AMPLITUDE_RATIO * max(a, b) \
        and abs(np.angle(z1 / carried)) <= HALF_PHASE_RAD
