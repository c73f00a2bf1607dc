"""Resampling schemes, one signature: ``scheme(weights (N,), rng) -> indices (N,) int``.

``weights`` are normalised (sum 1). Every scheme returns N indices whose
counts have expectation N * weights.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

Resampler = Callable[[np.ndarray, np.random.Generator], np.ndarray]


def _inverse_cdf(weights: np.ndarray, u: np.ndarray) -> np.ndarray:
    cdf = np.cumsum(weights)
    cdf[-1] = 1.0  # guard against round-off: every u < 1 finds an index
    return np.searchsorted(cdf, u, side="right")


def multinomial(weights: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """N independent draws from the weights."""
    return _inverse_cdf(weights, rng.random(weights.size))


def stratified(weights: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One uniform draw in each of N equal strata of [0, 1)."""
    n = weights.size
    return _inverse_cdf(weights, (np.arange(n) + rng.random(n)) / n)


def systematic(weights: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One uniform offset, N evenly spaced points."""
    n = weights.size
    return _inverse_cdf(weights, (np.arange(n) + rng.random()) / n)


def residual(weights: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The paper's scheme: floor(N w_i) copies of each particle, the rest multinomial.

    The deterministic part keeps exactly floor(N * w_i) copies of particle i;
    the R = N - sum(floor) remaining slots are drawn from the residual
    weights N w_i - floor(N w_i).
    """
    n = weights.size
    scaled = n * weights
    counts = np.floor(scaled).astype(np.int64)
    rest = n - int(counts.sum())
    if rest > 0:
        res = scaled - counts
        res /= res.sum()
        counts += np.bincount(_inverse_cdf(res, rng.random(rest)), minlength=n)
    return np.repeat(np.arange(n), counts)


SCHEMES: dict[str, Resampler] = {
    "residual": residual,
    "systematic": systematic,
    "stratified": stratified,
    "multinomial": multinomial,
}
