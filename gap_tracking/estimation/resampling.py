"""Resampling schemes, one signature: ``scheme(weights (N,), rng) -> indices (N,) int``.

``weights`` are normalised (sum 1). Every scheme returns N indices whose
counts have expectation N * weights, in ascending order. The inverse-CDF
walk is compiled (numba): uniforms are drawn sorted, so one merge pass over
the cumulative weights serves them all.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
from numba import njit

Resampler = Callable[[np.ndarray, np.random.Generator], np.ndarray]


@njit(cache=True, nogil=True)
def merge_inverse_cdf(weights: np.ndarray, u_sorted: np.ndarray) -> np.ndarray:
    """Index of each sorted uniform in the cumulative weights, (M,) int64."""
    n = weights.size
    out = np.empty(u_sorted.size, dtype=np.int64)
    i = 0
    cdf = weights[0]
    for j in range(u_sorted.size):
        while u_sorted[j] >= cdf and i < n - 1:
            i += 1
            cdf += weights[i]
        out[j] = i
    return out


@njit(cache=True, nogil=True)
def _residual_indices(weights: np.ndarray, u: np.ndarray) -> np.ndarray:
    """floor(N w) copies of each particle, then one residual draw per uniform still needed.

    ``u`` holds N uniforms; the first R = N - sum(floor(N w)) are used, each
    located in the residual CDF by bisection (no sorting needed).
    """
    n = weights.size
    counts = np.empty(n, dtype=np.int64)
    cdf = np.empty(n)
    total = 0
    acc = 0.0
    for i in range(n):
        scaled = n * weights[i]
        c = int(scaled)
        counts[i] = c
        total += c
        acc += scaled - c
        cdf[i] = acc
    rest = n - total
    for k in range(rest):
        target = u[k] * acc
        lo, hi = 0, n - 1
        while lo < hi:
            mid = (lo + hi) // 2
            if cdf[mid] > target:
                hi = mid
            else:
                lo = mid + 1
        counts[lo] += 1
    out = np.empty(n, dtype=np.int64)
    k = 0
    for i in range(n):
        for _ in range(counts[i]):
            out[k] = i
            k += 1
    return out


def multinomial(weights: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """N independent draws from the weights."""
    return resample_by_code(3, weights, rng.random(weights.size))


def stratified(weights: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One uniform draw in each of N equal strata of [0, 1)."""
    return resample_by_code(2, weights, rng.random(weights.size))


def systematic(weights: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One uniform offset, N evenly spaced points."""
    return resample_by_code(1, weights, rng.random(1))


def residual(weights: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The paper's scheme: floor(N w_i) copies of each particle, the rest multinomial.

    The deterministic part keeps exactly floor(N * w_i) copies of particle i;
    the R = N - sum(floor) remaining slots are drawn from the residual
    weights N w_i - floor(N w_i).
    """
    return resample_by_code(0, weights, rng.random(weights.size))


SCHEMES: dict[str, Resampler] = {
    "residual": residual,
    "systematic": systematic,
    "stratified": stratified,
    "multinomial": multinomial,
}


# Scheme codes for the compiled filter step (particle_kernels.filter_step).
CODES = {"residual": 0, "systematic": 1, "stratified": 2, "multinomial": 3}


@njit(cache=True, nogil=True)
def resample_by_code(code: int, weights: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The scheme ``code`` (see CODES) on ``weights`` with N uniforms ``u`` (unsorted)."""
    n = weights.size
    if code == 0:
        return _residual_indices(weights, u)
    if code == 1:
        return merge_inverse_cdf(weights, (np.arange(n) + u[0]) / n)
    if code == 2:
        return merge_inverse_cdf(weights, (np.arange(n) + u) / n)
    return merge_inverse_cdf(weights, np.sort(u))
