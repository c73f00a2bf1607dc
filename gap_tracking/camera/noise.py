"""Seeded random helpers shared by the renderer and the scenarios."""

from __future__ import annotations

import math
from statistics import NormalDist

import numpy as np

# 65536 equiprobable standard-normal quantiles: an index drawn from 2 random
# bytes gives a N(0, 1) sample (tails to +-4.3 sigma) at a fraction of the
# cost of Generator.standard_normal, which dominated the render time.
_NORMAL_LUT = np.array([NormalDist().inv_cdf((i + 0.5) / 65536.0) for i in range(65536)],
                       dtype=np.float32)


def fast_normal(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """Standard-normal float32 array of ``shape`` drawn from ``rng`` (deterministic)."""
    count = int(np.prod(shape))
    index = np.frombuffer(rng.bytes(2 * count), dtype=np.uint16)
    return np.take(_NORMAL_LUT, index).reshape(shape)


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
