"""Cheap, seeded random draws for the per-frame hot paths (renderer, particle filter).

Both come from the raw output of the caller's generator (its bit
generator), so a run stays reproducible from its seed. Samples are quantised to 65 536
levels, far below any noise they model.
"""

from __future__ import annotations

import math
from statistics import NormalDist

import numpy as np

# 65536 equiprobable standard-normal quantiles (tails to +-4.3 sigma): an index
# drawn from 2 random bytes gives a N(0, 1) sample at a fraction of the cost of
# Generator.standard_normal.
_NORMAL_LUT = np.array([NormalDist().inv_cdf((i + 0.5) / 65536.0) for i in range(65536)],
                       dtype=np.float64)
NORMAL_LUT32 = _NORMAL_LUT.astype(np.float32)


def _indices(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    # Raw 64-bit words straight from the bit generator, four uint16 each:
    # five times faster than Generator.bytes.
    count = math.prod(shape)
    words = rng.bit_generator.random_raw((count + 3) // 4)
    return words.view(np.uint16)[:count].reshape(shape)


def fast_normal(rng: np.random.Generator, shape: tuple[int, ...],
                dtype: type = np.float32) -> np.ndarray:
    """Standard-normal array of ``shape`` (float32 or float64) drawn from ``rng``."""
    lut = NORMAL_LUT32 if dtype == np.float32 else _NORMAL_LUT
    return np.take(lut, _indices(rng, shape))


# 4096 quantiles (32 KB, stays in L1 cache) for compiled loops that look a
# sample up per particle: index = a random uint16 >> 4.
NORMAL_LUT_4096 = np.array([NormalDist().inv_cdf((i + 0.5) / 4096.0) for i in range(4096)],
                           dtype=np.float64)


def random_u16(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """Random uint16 array of ``shape`` from ``rng``'s bytes (for compiled lookups)."""
    return _indices(rng, shape)


def fast_uniform(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """Uniform [0, 1) float64 array of ``shape`` (65 536 levels) drawn from ``rng``."""
    return (_indices(rng, shape) + 0.5) * (1.0 / 65536.0)
