"""Seeded random helpers shared by the renderer and the scenarios."""

from __future__ import annotations

import math

import numpy as np

from gap_tracking.fastrandom import fast_normal

__all__ = ["Ar1", "coloured_noise", "fast_normal"]


class Ar1:
    """Unit-variance first-order Gauss-Markov process, one step per frame.

    ``corr_frames`` is the correlation time in frames (0 gives white noise).
    """

    def __init__(self, rng: np.random.Generator, corr_frames: float) -> None:
        self._rng = rng
        self._a = math.exp(-1.0 / corr_frames) if corr_frames > 0 else 0.0
        self._b = math.sqrt(1.0 - self._a * self._a)
        self.value = float(rng.standard_normal())

    def step(self) -> float:
        """Advance one frame and return the new value."""
        self.value = self._a * self.value + self._b * float(self._rng.standard_normal())
        return self.value


def coloured_noise(rng: np.random.Generator, n: int, std: float, corner_hz: float,
                   rate_hz: float) -> np.ndarray:
    """``n`` samples of second-order low-pass filtered white noise with the given std.

    Models robot / servo path jitter: coloured, not white.
    """
    if std <= 0.0 or n == 0:
        return np.zeros(n)
    a = math.exp(-2.0 * math.pi * corner_hz / rate_hz)
    white = rng.standard_normal(n + 200)
    x = np.zeros_like(white)
    y = np.zeros_like(white)
    for k in range(1, white.size):  # two cascaded one-pole low-passes
        x[k] = a * x[k - 1] + (1 - a) * white[k]
        y[k] = a * y[k - 1] + (1 - a) * x[k]
    y = y[200:]
    return std * (y - y.mean()) / (y.std() or 1.0)
