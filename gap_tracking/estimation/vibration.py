"""Finding the robot's lateral vibration mode in the measurements, while welding.

A robot arm carrying the welding head vibrates at its structural frequency
(tens of Hz). The camera sees it as a sinusoid on the measured deviation;
the paper's constant-rate model cannot follow it, and the filter gets worse
than the raw measurement. With the mode in the model (``GapStateModel``,
``vibration_hz``) it is followed, but a user must know the frequency.

``VibrationFinder`` finds it: over the last ``window`` frames it removes a
trend (the seam's own path, slow next to a vibration: a cubic), takes the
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
peak in the spectrum does not, and is not taken for a mode. A mode found
before is still there while a look's spectrum shows its peak ``snr`` times
above the band's median (``sees``), whether or not the peak passes the other
tests: a curved seam leaves power at the lowest bins, where it can fail the
flank test.

``quick_look.QuickLook`` finds a mode sooner, from a window too short for a
spectrum.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from gap_tracking.errors import ConfigError

# A look's band starts where a sinusoid makes this many cycles in its window (256 frames
# of 1 ms: 7.8 Hz; of 0.5 ms: 15.6 Hz): slower, a curved seam's cubic trend fits it too.
DETREND_CUBIC_CYCLES = 2.0
FLANK_RATIO = 10.0  # a peak over the power four bins to either side (a sinusoid: > 100)
# The two halves of a window, each fitted alone: a vibration keeps amplitude and phase
# (seen here: ratio 0.77-0.98, phase within 0.2 rad on the vibration scene), a loop's
# transient does not (ratio 0.02-0.54, phase 0.3-5.7 rad off).
HALF_AMPLITUDE_RATIO = 0.6
HALF_PHASE_RAD = 0.6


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
    noise_mm: float = math.nan  # the fit's residual std (the measurement's noise)


class Looks:
    """A look at the last ``window`` measured deviations every ``every`` frames (a
    subclass's ``_look``)."""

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


class VibrationFinder(Looks):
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
        # A sinusoid makes DETREND_CUBIC_CYCLES in the window to be told from the seam's
        # curve (one cycle of a 256-frame look at 2000 frames/s is 8 Hz: a curved seam
        # fits it as well): the band starts there at the lowest.
        min_hz = max(min_hz, DETREND_CUBIC_CYCLES / (window * period_s))
        if min_hz >= max_hz:
            raise ConfigError(f"vibration search band up to {max_hz:g} Hz: a {window}-frame "
                              f"look makes {DETREND_CUBIC_CYCLES:g} cycles from {min_hz:g} Hz "
                              f"only (a longer vibration_window_frames searches lower)")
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
        # The spectrum's trend: a cubic (the band's lowest frequency makes
        # DETREND_CUBIC_CYCLES in the window, so it takes little of the band out). A curved
        # seam's path leaves less power at the lowest bins.
        self._detrend = np.vander(self._t, 4)
        self._detrend_pinv = np.linalg.pinv(self._detrend)  # the fit when every frame is valid
        self._streak = 0
        self._last_bin = -10
        # The last look's power spectrum and its floor (the band's median power, the peak
        # left out), for ``sees``.
        self._power: np.ndarray | None = None
        self._floor = math.inf

    def _look(self) -> VibrationMode | None:
        y = np.fromiter(self._values, float, self.window)
        ok = np.isfinite(y)
        n_ok = int(ok.sum())
        self._power = None
        if n_ok < 0.8 * self.window:  # too many frames without a measurement: no look
            self._streak = 0
            return None
        self.looks += 1
        t, trend, detrend = self._t, self._trend, self._detrend
        if n_ok == self.window:
            r = y - detrend @ (self._detrend_pinv @ y)
        else:
            coef, *_ = np.linalg.lstsq(detrend[ok], y[ok], rcond=None)
            r = np.where(ok, y - detrend @ coef, 0.0)
        spectrum = np.fft.rfft(r * self._hann)
        power = spectrum.real ** 2 + spectrum.imag ** 2
        band = power[self._band]
        k = int(np.argmax(band))
        rest = np.concatenate((band[:max(k - 2, 0)], band[k + 3:]))
        self._power, self._floor = power, max(float(np.median(rest)), 1e-300)
        snr = float(band[k] / self._floor)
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
        hz = best_frequency(peak * self.bin_hz, self.bin_hz, t, trend, y, ok)
        if not self.min_hz <= hz <= self.max_hz or not self._holds(hz, y, ok):
            self._streak = 0
            return None
        return mode_at(hz, t, trend, y, ok, snr)

    def sees(self, hz: float) -> bool:
        """The last look's spectrum shows a peak at ``hz`` (its bin or one beside it
        ``snr`` times above the band's median power), whether or not it passed the tests
        for finding a mode: a mode found before is still there. False when the last
        frame's look did not look (too few measurements)."""
        if self._power is None:
            return False
        b = int(round(hz / self.bin_hz))
        if not 0 < b < self._power.size - 1:
            return False
        return float(self._power[b - 1:b + 2].max()) >= self.snr * self._floor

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
        hz = best_frequency(mode.hz, 1.0 / (n * self.period_s), t, trend, y, ok)
        return mode_at(hz, t, trend, y, ok, mode.snr)

    def _holds(self, hz: float, y: np.ndarray, ok: np.ndarray) -> bool:
        """The sinusoid at ``hz`` has the same amplitude and phase in either half of the
        window (each half fitted alone, with its own trend)."""
        half = self.window // 2
        parts = []
        for sl in (slice(0, half), slice(half, self.window)):
            t = self._t[sl]
            fit, _ = fit_at(hz, t, np.vander(t, 3), y[sl], ok[sl])
            parts.append(complex(fit[3], fit[4]))
        a, b = abs(parts[0]), abs(parts[1])
        if min(a, b) < HALF_AMPLITUDE_RATIO * max(a, b):
            return False
        return abs(np.angle(parts[1] / parts[0])) <= HALF_PHASE_RAD


def best_frequency(hz: float, half_width_hz: float, t: np.ndarray, trend: np.ndarray,
                   y: np.ndarray, ok: np.ndarray) -> float:
    """The frequency within ``half_width_hz`` of ``hz`` whose sinusoid (with the trend) fits
    best: 21 fits, then a parabola through the best three."""
    grid = hz + np.linspace(-1.0, 1.0, 21) * half_width_hz
    residuals = fit_sinusoids(grid, t, trend, y, ok)[1]
    best = int(np.argmin(residuals))
    hz = float(grid[best])
    if 0 < best < grid.size - 1:
        hz += minimum_offset(*residuals[best - 1:best + 2]) * (grid[1] - grid[0])
    return hz


def minimum_offset(a: float, b: float, c: float) -> float:
    """Where the parabola through (-1, a), (0, b), (1, c) is lowest (0 unless it opens
    upwards)."""
    curvature = a - 2.0 * b + c
    return 0.5 * (a - c) / curvature if curvature > 0 else 0.0


def mode_at(hz: float, t: np.ndarray, trend: np.ndarray, y: np.ndarray, ok: np.ndarray,
            snr: float) -> VibrationMode:
    """The mode of the sinusoid at ``hz`` fitted with the trend, at the newest frame."""
    fit, rss = fit_sinusoids(np.array([hz]), t, trend, y, ok)
    alpha, beta = float(fit[0, 3]), float(fit[0, 4])
    noise = math.sqrt(max(float(rss[0]), 0.0) / max(int(ok.sum()) - 5, 1))
    # At t = 0: o1 = alpha cos 0 + beta sin 0; o2 = alpha sin 0 - beta cos 0.
    return VibrationMode(hz, math.hypot(alpha, beta), float(fit[0, 2]), float(fit[0, 1]),
                         alpha, -beta, snr, noise)


def fit_sinusoids(hz: np.ndarray, t: np.ndarray, trend: np.ndarray, y: np.ndarray,
                  ok: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least squares of the trend (n, 3) and a sinusoid at each frequency of ``hz`` (m,) to
    the samples of ``y`` where ``ok``: coefficients (m, 5: the trend's, cos, sin) and the
    residual sums of squares (m,). One set of normal equations per frequency, all solved
    together, the trend's part shared."""
    trend, y = trend[ok], y[ok]
    w = 2.0 * math.pi * hz[:, None] * t[ok][None, :]
    cos, sin = np.cos(w), np.sin(w)
    gram = np.empty((hz.size, 5, 5))
    gram[:, :3, :3] = trend.T @ trend
    gram[:, 3, :3] = gram[:, :3, 3] = cos @ trend
    gram[:, 4, :3] = gram[:, :3, 4] = sin @ trend
    gram[:, 3, 3] = np.einsum("mn,mn->m", cos, cos)
    gram[:, 4, 4] = np.einsum("mn,mn->m", sin, sin)
    gram[:, 3, 4] = gram[:, 4, 3] = np.einsum("mn,mn->m", cos, sin)
    rhs = np.empty((hz.size, 5))
    rhs[:, :3] = trend.T @ y
    rhs[:, 3], rhs[:, 4] = cos @ y, sin @ y
    return normal_equations(gram, rhs, float(y @ y))


def normal_equations(gram: np.ndarray, rhs: np.ndarray, yy: float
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


def fit_at(hz: float, t: np.ndarray, trend: np.ndarray, y: np.ndarray, ok: np.ndarray
           ) -> tuple[np.ndarray, float]:
    """Least squares of the trend and a sinusoid at ``hz``: coefficients (t^2, t, 1,
    cos, sin) and the residual sum of squares."""
    fit, rss = fit_sinusoids(np.array([hz]), t, trend, y, ok)
    return fit[0], float(rss[0])
