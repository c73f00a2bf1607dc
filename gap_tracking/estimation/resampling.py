"""Resampling schemes: ``resample(name, weights (N,), rng) -> indices (N,) int``.

``weights`` are normalised (sum 1). Every scheme returns N indices whose
counts have expectation N * weights, in ascending order. Each is a code of
the one compiled dispatch ``resample_by_code``, which the particle filter's
compiled step calls too; ``SCHEMES`` (name -> code) is their one
registration. The inverse-CDF walk is compiled (numba): uniforms are drawn
sorted, so one merge pass over the cumulative weights serves them all.

* ``residual`` (the paper's): floor(N w_i) copies of each particle, the
  R = N - sum(floor) remaining slots drawn from the residual weights
  N w_i - floor(N w_i);
* ``systematic``: one uniform offset, N evenly spaced points;
* ``stratified``: one uniform draw in each of N equal strata of [0, 1);
* ``multinomial``: N independent draws from the weights.
"""

from __future__ import annotations

import numpy as np
from numba import njit

RESIDUAL, SYSTEMATIC, STRATIFIED, MULTINOMIAL = 0, 1, 2, 3
SCHEMES: dict[str, int] = {"residual": RESIDUAL, "systematic": SYSTEMATIC,
                           "stratified": STRATIFIED, "multinomial": MULTINOMIAL}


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


def resample(name: str, weights: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The scheme ``name`` (a key of SCHEMES) on ``weights``, its uniforms drawn from
    ``rng`` (one for systematic, N for the others)."""
    code = SCHEMES[name]
    return resample_by_code(code, weights, rng.random(1 if code == SYSTEMATIC else weights.size))


@njit(cache=True, nogil=True)
def resample_by_code(code: int, weights: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The scheme ``code`` (see SCHEMES) on ``weights`` with uniforms ``u`` (unsorted; N,
    or one for systematic)."""
    n = weights.size
    if code == RESIDUAL:
        return _residual_indices(weights, u)
    if code == SYSTEMATIC:
        return merge_inverse_cdf(weights, (np.arange(n) + u[0]) / n)
    if code == STRATIFIED:
        return merge_inverse_cdf(weights, (np.arange(n) + u) / n)
    return merge_inverse_cdf(weights, np.sort(u))
