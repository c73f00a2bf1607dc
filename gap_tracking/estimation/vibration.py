"""Finding the robot's lateral vibration mode in the measurements, while welding.

A robot arm carrying the welding head vibrates at its structural frequency
(tens of Hz). The camera sees it as a sinusoid on the measured deviation;
the paper's constant-rate model cannot follow it, and the filter gets worse
than the raw measurement. With the mode in the model (``GapStateModel``,
``vibration_hz``) it is followed, but a user must know the frequency.

``VibrationFinder`` finds it: over the last ``window`` frames it removes a
cubic trend (the seam's own path, slow next to a vibration; a quadratic where
the band's lowest frequency makes fewer than two cycles a window), takes the
Hann-windowed power spectrum and looks for a peak in
[``min_hz``, ``max_hz``] that stands ``snr`` times above the band's median
power. A white measurement noise puts a bin that high about once in
exp(-snr ln 2) bins (snr 50: 1e-15). A sinusoid's power (Hann window) falls
off within two bins of its peak, so the peak must also stand ``snr`` times
above the power four bins to either side: a step in the seam or a
re-acquisition leaves a smooth, falling spectrum that this rejects. A peak
must be found in ``confirm`` looks in a row. The frequency is then the one
whose least-squares sinusoid (with the trend) fits the window best, searched
within a bin of the peak; the trend, the sinusoid's amplitude and its phase
at the newest frame come from that fit, so the filter can start the mode
where it is. Last, the mode must hold over the whole window: fitted on each
half alone, the sinusoid at that frequency must keep its amplitude (within
``HALF_AMPLITUDE_RATIO``) and its phase (within ``HALF_PHASE_RAD``). A
structural vibration does; a transient of the loop (the head braked and
catching up after the tracker stalled, a correction ringing out) that puts a
peak in the spectrum does not, and is not taken for a mode. A mode found is
kept while the looks' spectra show a peak at its bin standing ``snr`` above
the median (``sees``), whether or not it is the band's highest or passes the
flank test: a curved seam's leftover power at the lowest bins can fail that.

``QuickLook`` finds a mode sooner, from a window too short for a spectrum
(80 frames: two cycles of 25 Hz). Every ``every`` frames it fits the trend
and a sinusoid at each candidate frequency (a fifth of a cycle per window
apart: 2.5 Hz at 80 frames of 1 ms) by least squares and
keeps the best. The sinusoid counts when it takes out ``f_min`` times the
residual's variance per degree of freedom (the F statistic of the fit; on
white noise, F with 2 and 75 degrees of freedom, a value of 30 at a given
frequency has a chance of 3e-10). It must
make 1.5 cycles in the window, or the trend takes its place, so the quick
looks search from 1.5 cycles per window (19 Hz at 80 frames of 1 ms) up.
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
from collections import deque
from dataclasses import dataclass

import numpy as np

from gap_tracking.errors import ConfigError

FLANK_RATIO = 10.0  # a peak over the power four bins to either side (a sinusoid: > 100)
# The two halves of a window, each fitted alone: a vibration keeps amplitude and phase
# (seen here: ratio 0.77-0.98, phase within 0.2 rad on the vibration scene), a loop's
# transient does not (ratio 0.02-0.54, phase 0.3-5.7 rad off).
HALF_AMPLITUDE_RATIO = 0.6
HALF_PHASE_RAD = 0.6
PEAKS_KEPT = 4  # the spectra's peak bins whose frequency-search matrices are kept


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


@dataclass(frozen=True)
class VibrationMode:
    """A vibration found in the last window: frequency (Hz), amplitude (mm), and at the
    newest frame the trend's value (mm) and slope (mm/s), the sinusoid's value and its
    quadrature (mm: the oscillator states o1, o2 of ``GapStateModel``); snr: how far it
    stands out (``VibrationFinder``: the peak's power over the band's median;
    ``QuickLook``: the fit's F statistic)."""

    hz: float
    amplitude_mm: float
    trend_mm: float
    trend_rate_mm_s: float
    o1_mm: float
    o2_mm: float
    snr: float


class _Looks:
    """A look at the last ``window`` measured deviations every ``every`` frames."""

    def __init__(self, window: int, every: int) -> None:
        self.window, self.every = window, every
        self._values: deque[float] = deque(maxlen=window)
        self._since = 0
        self.looks = 0  # looks over a window with enough measurements to judge

    def add(self, measured_mm: float) -> VibrationMode | None:
        """Take one frame's measured deviation (NaN: none); a mode when this frame's look
        confirms one, else None."""
        self._values.append(measured_mm)
        self._since += 1
        if len(self._values) < self.window or self._since < self.every:
            return None
        self._since = 0
        return self._look()

    @property
    def held(self) -> int:
        """Frames in the window (fewer than ``window`` while it fills)."""
        return len(self._values)

    def _look(self) -> VibrationMode | None:
        raise NotImplementedError


class VibrationFinder(_Looks):
    """Looks for a vibration mode in a stream of measured deviations.

    Args:
        period_s: the nominal frame period (the spectrum's time base).
        window: frames per look (a power of two is fastest).
        every: frames between two looks once the window is full.
        min_hz, max_hz: the band searched.
        snr: a peak's power over the band's median power to count.
        confirm: looks in a row that must find the same peak (within two bins).
    """

    def __init__(self, period_s: float, window: int = 256, every: int = 32,
                 min_hz: float = 8.0, max_hz: float = 200.0, snr: float = 50.0,
                 confirm: int = 2) -> None:
        nyquist = 0.5 / period_s
        if not 0.0 < min_hz < max_hz <= nyquist:
            raise ConfigError(f"vibration search band {min_hz}-{max_hz} Hz must lie in "
                              f"(0, {nyquist:g}] Hz (half the frame rate)")
        if window < 16 or every < 1 or confirm < 1 or snr <= 1.0:
            raise ConfigError("vibration finder: window >= 16, every >= 1, confirm >= 1 and "
                              "snr > 1 are needed")
        super().__init__(window, every)
        self.period_s = period_s
        self.snr, self.confirm = snr, confirm
        freqs = np.fft.rfftfreq(window, period_s)
        # A bin below min_hz too: a mode just above it may peak there; its refined
        # frequency must then lie in the band.
        self._band = np.flatnonzero((freqs >= min_hz - freqs[1]) & (freqs <= max_hz))
        self.min_hz, self.max_hz = min_hz, max_hz
        if self._band.size < 5:
            raise ConfigError(f"vibration search band {min_hz}-{max_hz} Hz holds fewer than "
                              f"5 bins of a {window}-frame window")
        self.bin_hz = float(freqs[1])
        self._hann = np.hanning(window)
        self._t = (np.arange(window) - (window - 1)) * period_s  # the newest frame at t = 0
        self._trend = np.vander(self._t, 3)
        # The spectrum's trend is a cubic where the band's lowest frequency makes two
        # cycles a window (a cubic takes in part of a slower sinusoid): a curved seam's
        # path (1.5 Hz, 0.3 mm) less a quadratic leaves, over 256 frames, enough power at
        # the lowest bins to fail the flank test a few bins above in most looks, and to
        # hold up a low mode that has died out; less a cubic, it fails in 1 %.
        cubic = min_hz * window * period_s >= 2.0
        self._detrend = np.vander(self._t, 4 if cubic else 3)
        self._detrend_pinv = np.linalg.pinv(self._detrend)  # every frame measured
        half = window // 2
        self._halves = [(sl, np.vander(self._t[sl], 3))  # each half's own trend
                        for sl in (slice(0, half), slice(half, window))]
        self._streak = 0
        self._last_bin = -10
        # ``_peak_frequency``'s matrices, by peak bin
        self._peaks: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._power = np.zeros(window // 2 + 1)  # the last look's spectrum (``sees``)
        # False: the looks only take the spectrum, for ``sees`` (a mode is kept, and
        # nothing this finder would find is wanted)
        self.finding = True

    def _look(self) -> VibrationMode | None:
        y = np.fromiter(self._values, float, self.window)
        ok = np.isfinite(y)
        n_ok = int(ok.sum())
        if n_ok < 0.8 * self.window:  # too many frames without a measurement: no look
            self._streak = 0
            return None
        self.looks += 1
        trend = self._detrend
        if n_ok == self.window:
            r = y - trend @ (self._detrend_pinv @ y)
        else:
            coef, *_ = np.linalg.lstsq(trend[ok], y[ok], rcond=None)
            r = np.where(ok, y - trend @ coef, 0.0)
        spectrum = np.fft.rfft(r * self._hann)
        power = spectrum.real ** 2 + spectrum.imag ** 2
        self._power = power
        if not self.finding:
            self._streak = 0
            return None
        band = power[self._band]
        k = int(np.argmax(band))
        rest = np.concatenate((band[:max(k - 2, 0)], band[k + 3:]))
        snr = float(band[k] / max(np.median(rest), 1e-300))
        peak = int(self._band[k])
        flanks = [power[j] for j in (peak - 4, peak + 4) if 0 <= j < power.size]
        if snr < self.snr or not 0 < peak < power.size - 1 \
                or power[peak] < max(power[peak - 1], power[peak + 1]) \
                or band[k] < FLANK_RATIO * max(flanks):
            self._streak = 0
            return None
        self._streak = self._streak + 1 if abs(peak - self._last_bin) <= 2 else 1
        self._last_bin = peak
        if self._streak < self.confirm:
            return None
        hz = self._peak_frequency(peak, y, ok)
        mode = self._holding_mode(hz, y, ok, snr) if self.min_hz <= hz <= self.max_hz \
            else None
        if mode is None:
            self._streak = 0
        return mode

    def sees(self, hz: float) -> bool:
        """Whether the last look's spectrum still shows a mode at ``hz``: within a bin of
        it, a local peak standing ``snr`` times above the band's median power (the mode's
        own bins left out). What keeps a mode found: unlike finding one, it is not judged
        by the band's highest peak nor by the flanks, which a curved seam's leftover
        power at the lowest bins can fail."""
        power = self._power
        b = int(round(hz / self.bin_hz))
        if not 1 <= b < power.size - 2:
            return False
        j = b - 1 + int(np.argmax(power[b - 1:b + 2]))
        if power[j] < max(power[j - 1], power[j + 1]):
            return False
        rest = self._band[np.abs(self._band - j) > 2]
        return bool(power[j] >= self.snr * max(float(np.median(power[rest])), 1e-300))

    def _peak_frequency(self, peak: int, y: np.ndarray, ok: np.ndarray) -> float:
        """``_best_frequency`` within a bin of the spectrum's ``peak`` bin. The 21 fits'
        phasors and normal matrices over the whole window depend on the bin alone; they
        are kept for the bins last peaked at (a mode stays at its bin), so a look solves
        only for this window's data (``_kept_fits``)."""
        grid = _search_grid(peak * self.bin_hz, self.bin_hz)
        kept = self._peaks.pop(peak, None)
        if kept is None:
            kept = _whole_window(grid, self._t, self._trend)
        if len(self._peaks) >= PEAKS_KEPT:
            self._peaks.pop(next(iter(self._peaks)))
        self._peaks[peak] = kept
        return _refined(grid, _kept_fits(*kept, self._trend, y, ok)[1])

    def refine(self, mode: VibrationMode) -> VibrationMode | None:
        """``mode`` fitted again to the frames the window holds while it fills (a mode a
        quick look found, before this finder's first look): the frequency searched within
        one bin of that many frames around the mode's, a longer and so finer fit with every
        frame; None while fewer than 96 frames have a measurement."""
        n = self.held
        y = np.fromiter(self._values, float, n)
        ok = np.isfinite(y)
        if n >= self.window or ok.sum() < 96:
            return None
        t = self._t[-n:]
        trend = self._trend[-n:]
        hz = _best_frequency(mode.hz, 1.0 / (n * self.period_s), t, trend, y, ok)
        return _mode(hz, t, trend, y, ok, mode.snr)

    def _holding_mode(self, hz: float, y: np.ndarray, ok: np.ndarray, snr: float
                      ) -> VibrationMode | None:
        """The mode of the sinusoid at ``hz`` fitted with the trend to the window, if it
        has the same amplitude and phase in either half of the window (each half fitted
        alone, with its own trend); else None. The three fits share their sinusoid and
        are solved together."""
        w = 2.0 * math.pi * hz * self._t
        cos, sin = np.cos(w), np.sin(w)
        gram, rhs = np.empty((3, 5, 5)), np.empty((3, 5))
        for i, (sl, trend) in enumerate([(slice(None), self._trend), *self._halves]):
            use = ok[sl]
            x = np.column_stack((trend, cos[sl], sin[sl]))[use]
            gram[i], rhs[i] = x.T @ x, x.T @ y[sl][use]
        fit = _normal_equations(gram, rhs, 0.0)[0]
        first, second = complex(fit[1, 3], fit[1, 4]), complex(fit[2, 3], fit[2, 4])
        a, b = abs(first), abs(second)
        if min(a, b) < HALF_AMPLITUDE_RATIO * max(a, b) \
                or abs(np.angle(second / first)) > HALF_PHASE_RAD:
            return None
        return _mode_of(hz, fit[0], snr)

    @staticmethod
    def _fit(hz: float, t: np.ndarray, trend: np.ndarray, y: np.ndarray, ok: np.ndarray
             ) -> tuple[np.ndarray, float]:
        """Least squares of the trend and a sinusoid at ``hz``: coefficients (t^2, t, 1,
        cos, sin) and the residual sum of squares."""
        fit, rss = fit_sinusoids(np.array([hz]), t, trend, y, ok)
        return fit[0], float(rss[0])


def _best_frequency(hz: float, half_width_hz: float, t: np.ndarray, trend: np.ndarray,
                    y: np.ndarray, ok: np.ndarray) -> float:
    """The frequency within ``half_width_hz`` of ``hz`` whose sinusoid (with the trend) fits
    best: 21 fits, then a parabola through the best three."""
    grid = _search_grid(hz, half_width_hz)
    return _refined(grid, fit_sinusoids(grid, t, trend, y, ok)[1])


def _search_grid(hz: float, half_width_hz: float) -> np.ndarray:
    """The 21 frequencies a search fits: ``hz`` +- ``half_width_hz``."""
    return hz + np.linspace(-1.0, 1.0, 21) * half_width_hz


def _refined(grid: np.ndarray, residuals: np.ndarray) -> float:
    """The grid's frequency of least residual, moved to the parabola's minimum through it
    and its neighbours."""
    best = int(np.argmin(residuals))
    hz = float(grid[best])
    if 0 < best < grid.size - 1:
        hz += _minimum_offset(*residuals[best - 1:best + 2]) * (grid[1] - grid[0])
    return hz


def _minimum_offset(a: float, b: float, c: float) -> float:
    """Where the parabola through (-1, a), (0, b), (1, c) is lowest (0 unless it opens
    upwards)."""
    curvature = a - 2.0 * b + c
    return 0.5 * (a - c) / curvature if curvature > 0 else 0.0


def _mode(hz: float, t: np.ndarray, trend: np.ndarray, y: np.ndarray, ok: np.ndarray,
          snr: float) -> VibrationMode:
    """The mode of the sinusoid at ``hz`` fitted with the trend, at the newest frame."""
    return _mode_of(hz, fit_sinusoids(np.array([hz]), t, trend, y, ok)[0][0], snr)


def _mode_of(hz: float, fit: np.ndarray, snr: float) -> VibrationMode:
    """The mode of a fit's coefficients (t^2, t, 1, cos, sin; the newest frame at t = 0)."""
    alpha, beta = float(fit[3]), float(fit[4])
    # At t = 0: o1 = alpha cos 0 + beta sin 0; o2 = alpha sin 0 - beta cos 0.
    return VibrationMode(hz, math.hypot(alpha, beta), float(fit[2]), float(fit[1]),
                         alpha, -beta, snr)


def fit_sinusoids(hz: np.ndarray, t: np.ndarray, trend: np.ndarray, y: np.ndarray,
                  ok: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least squares of the trend (n, 3) and a sinusoid at each frequency of ``hz`` (m,) to
    the samples of ``y`` where ``ok``: coefficients (m, 5: the trend's, cos, sin) and the
    residual sums of squares (m,). One set of normal equations per frequency, all solved
    together, the trend's part shared; the sinusoids' sums come from the phasors
    z = cos + i sin (sum cos^2 = (n + Re sum z^2) / 2, and so on)."""
    trend, y, t = trend[ok], y[ok], t[ok]
    yy = float(y @ y)
    if hz.size == 1:  # one frequency: one design matrix, fewer calls
        w = 2.0 * math.pi * float(hz[0]) * t
        x = np.column_stack((trend, np.cos(w), np.sin(w)))
        return _normal_equations((x.T @ x)[None], (x.T @ y)[None], yy)
    z = _phasors(hz, t)
    gram = np.empty((hz.size, 5, 5))
    _fill_gram(gram, trend, z)
    zy = z @ y
    rhs = np.empty((hz.size, 5))
    rhs[:, :3] = trend.T @ y
    rhs[:, 3], rhs[:, 4] = zy.real, zy.imag
    return _normal_equations(gram, rhs, yy)


def _whole_window(hz: np.ndarray, t: np.ndarray, trend: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
    """The phasors (m, n) and the normal matrices (m, 5, 5) of the trend and a sinusoid at
    each frequency of ``hz``, over every frame of a window: what ``_kept_fits`` takes."""
    z = _phasors(hz, t)
    gram = np.empty((hz.size, 5, 5))
    _fill_gram(gram, trend, z)
    return z, gram


def _kept_fits(z: np.ndarray, gram: np.ndarray, trend: np.ndarray, y: np.ndarray,
               ok: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``fit_sinusoids`` from a window's kept phasors z and normal matrices (``_whole_
    window``): the frames without a measurement (not ``ok``) are taken out of the normal
    matrices, their own terms subtracted. The same fits, without a cosine or a sine."""
    y = np.where(ok, y, 0.0)
    zy = z @ y
    rhs = np.empty((z.shape[0], 5))
    rhs[:, :3] = trend.T @ y
    rhs[:, 3], rhs[:, 4] = zy.real, zy.imag
    missing = np.flatnonzero(~ok)
    if missing.size:  # the missing frames' own normal matrices, built as the whole's
        gone = np.empty_like(gram)
        _fill_gram(gone, trend[missing], z[:, missing])
        gram = gram - gone
    return _normal_equations(gram, rhs, float(y @ y))


def _fill_gram(gram: np.ndarray, trend: np.ndarray, z: np.ndarray) -> None:
    """The normal matrices (m, 5, 5) of the trend (n, 3) and the sinusoids of the phasors
    z (m, n), written into ``gram``."""
    zt, zz = z @ trend, np.einsum("mn,mn->m", z, z)
    gram[:, :3, :3] = trend.T @ trend
    gram[:, 3, :3] = gram[:, :3, 3] = zt.real
    gram[:, 4, :3] = gram[:, :3, 4] = zt.imag
    gram[:, 3, 3] = 0.5 * (trend.shape[0] + zz.real)
    gram[:, 4, 4] = 0.5 * (trend.shape[0] - zz.real)
    gram[:, 3, 4] = gram[:, 4, 3] = 0.5 * zz.imag


def _phasors(hz: np.ndarray, t: np.ndarray) -> np.ndarray:
    """exp(2 pi i hz t), (m, n), in one call: a loop of small numpy calls would release
    and take back the GIL at each, and in a process whose other nodes keep the GIL busy
    (the cell's tracker) each could wait a switch interval."""
    return np.exp(2j * math.pi * hz[:, None] * t[None, :])


def _normal_equations(gram: np.ndarray, rhs: np.ndarray, yy: float
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Coefficients (m, k) and residual sums of squares (m,) of m least-squares fits given
    their normal equations (``gram`` (m, k, k), ``rhs`` (m, k)) and the data's y'y. A
    singular set (at 0 Hz cos is the constant again; a step with no frame after it) gets
    the fit of least norm."""
    try:
        fit = np.linalg.solve(gram, rhs[..., None])[..., 0]
    except np.linalg.LinAlgError:
        fit = (np.linalg.pinv(gram, rcond=1e-12, hermitian=True) @ rhs[..., None])[..., 0]
    return fit, yy - np.einsum("mk,mk->m", rhs, fit)


class QuickLook(_Looks):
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
        self._whole = _whole_window(self.grid, self._t, self._trend)  # frames missing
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
            rss = _kept_fits(*self._whole, self._trend, y, ok)[1]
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
        fit, _ = VibrationFinder._fit(hz, self._t, self._trend, y, ok)
        phasor = complex(fit[3], -fit[4])  # a cos + b sin = Re((a - ib) e^{iwt})
        last, self._last = self._last, (hz, phasor)
        same = last is not None and _same(last, self._last, self.every * self.period_s)
        self._streak = self._streak + 1 if same else 1
        if self._streak < self.confirm:
            return None
        hz += _minimum_offset(*rss[i - 1:i + 2]) * self.grid_hz  # through the best three
        return _mode(hz, self._t, self._trend, y, ok, f_stat)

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
        return _normal_equations(gram, rhs, float(y @ y))[1]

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
