"""Compiled (numba) inner loop of the Rao-Blackwellised particle filter: one pass per stage
over N particles, each a Kalman filter on the linear part of the model.

Pure functions of arrays and scalars; ``rao_blackwell`` owns the state, the generator and
the algorithm's control flow.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from gap_tracking.estimation.model import (R_DOF, R_ESS, R_JUMP_LEVEL, R_JUMP_MM, R_RECOVER,
                                           R_SCALE, R_SCHEME)
from gap_tracking.estimation.resampling import resample_by_code


@njit(cache=True, nogil=True)
def predict(x: np.ndarray, p: np.ndarray, a: np.ndarray, q: np.ndarray, h: np.ndarray,
            jump_bits: np.ndarray, head: float, rec: np.ndarray, dev: np.ndarray,
            s0: np.ndarray) -> None:
    """Eq. 14 on every particle's Kalman mean x (dim, N) and covariance p (dim, dim, N) in
    place: x = A x - [head, 0, ...], P = A P A^T + Q, P[0, 0] += jump_mm^2 for the particles
    whose ``jump_bits`` fall below the jump level (a step in the seam). Writes each
    particle's predicted deviation H x into ``dev`` and its variance H P H^T into ``s0``."""
    d, n = x.shape
    jump_level, jump_var = rec[R_JUMP_LEVEL], rec[R_JUMP_MM] * rec[R_JUMP_MM]
    xi = np.empty(d)
    ap = np.empty((d, d))
    for i in range(n):
        for r in range(d):
            acc = 0.0
            for c in range(d):
                acc += a[r, c] * x[c, i]
            xi[r] = acc
        xi[0] -= head
        for r in range(d):  # A P
            for c in range(d):
                acc = 0.0
                for k in range(d):
                    acc += a[r, k] * p[k, c, i]
                ap[r, c] = acc
        for r in range(d):  # (A P) A^T + Q
            for c in range(r, d):
                acc = q[r, c]
                for k in range(d):
                    acc += ap[r, k] * a[c, k]
                p[r, c, i] = acc
                p[c, r, i] = acc
        if jump_bits[i] < jump_level:
            p[0, 0, i] += jump_var
        dv = 0.0
        var = 0.0
        for r in range(d):
            x[r, i] = xi[r]
            dv += h[r] * xi[r]
            for c in range(d):
                var += h[r] * p[r, c, i] * h[c]
        dev[i] = dv
        s0[i] = var


@njit(cache=True, nogil=True)
def weighted_moments(w: np.ndarray, dev: np.ndarray, s: np.ndarray, rate: np.ndarray
                     ) -> tuple[float, float, float, float]:
    """Mean and variance (within-particle ``s`` plus between-particle spread) of the
    deviation, the mean rate and the ESS under the normalised weights w."""
    mean = 0.0
    mean_rate = 0.0
    sq = 0.0
    for i in range(w.size):
        mean += w[i] * dev[i]
        mean_rate += w[i] * rate[i]
        sq += w[i] * w[i]
    var = 0.0
    for i in range(w.size):
        e = dev[i] - mean
        var += w[i] * (s[i] + e * e)
    return mean, max(var, 0.0), mean_rate, 1.0 / sq


@njit(cache=True, nogil=True)
def normalised(logw: np.ndarray) -> np.ndarray:
    """The weights exp(logw) / sum, with logw renormalised in place."""
    top = logw.max()
    w = np.empty(logw.size)
    total = 0.0
    for i in range(logw.size):
        w[i] = math.exp(logw[i] - top)
        total += w[i]
    shift = top + math.log(total)
    for i in range(logw.size):
        w[i] /= total
        logw[i] -= shift
    return w


@njit(cache=True, nogil=True)
def update(x: np.ndarray, p: np.ndarray, logw: np.ndarray, h: np.ndarray, dev: np.ndarray,
           s0: np.ndarray, precision: np.ndarray, y: float, scale: float, dof: float) -> None:
    """The Kalman update of every particle with measurement y, its noise variance
    scale^2 / precision[i] (a Student-t is a Gaussian whose precision is Gamma(dof/2,
    dof/2) distributed: one draw per particle; dof 0: Gaussian, precision 1), and its
    weight times the predictive likelihood N(y; H x, H P H^T + R). Leaves the updated
    deviation and its variance in dev and s0."""
    d, n = x.shape
    r2 = scale * scale
    ph = np.empty(d)
    for i in range(n):
        ri = r2 / precision[i] if dof > 0.0 else r2
        s = s0[i] + ri
        e = y - dev[i]
        logw[i] += -0.5 * (math.log(s) + e * e / s)
        for r in range(d):
            acc = 0.0
            for c in range(d):
                acc += p[r, c, i] * h[c]
            ph[r] = acc
        inv = 1.0 / s
        for r in range(d):
            x[r, i] += ph[r] * inv * e
            for c in range(d):
                p[r, c, i] -= ph[r] * ph[c] * inv
        dev[i] += s0[i] * inv * e  # H K e: the deviation's own share of the gain
        s0[i] -= s0[i] * s0[i] * inv


@njit(cache=True, nogil=True)
def take(x: np.ndarray, p: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The particles idx of x (dim, N) and p (dim, dim, N), as new arrays."""
    d = x.shape[0]
    xo = np.empty_like(x)
    po = np.empty_like(p)
    for j in range(idx.size):
        k = idx[j]
        for r in range(d):
            xo[r, j] = x[r, k]
            for c in range(d):
                po[r, c, j] = p[r, c, k]
    return xo, po


@njit(cache=True, nogil=True)
def filter_step(x: np.ndarray, p: np.ndarray, logw: np.ndarray, a: np.ndarray, q: np.ndarray,
                h: np.ndarray, jump_bits: np.ndarray, precision: np.ndarray, u: np.ndarray,
                head: float, y: float, rec: np.ndarray):
    """One whole step: predict, update (if y is finite), resample on the ESS rule.

    Returns (x, p, mean, var, rate, prior_mean, ess, lost): the particles (new after
    resampling), the estimate's moments, the prior mean, the ESS, and whether y fell more
    than the threshold's spreads outside the predicted distribution. ``logw`` is updated
    in place; ``u`` holds N uniforms for the resampling scheme.
    """
    n = x.shape[1]
    dev = np.empty(n)
    s0 = np.empty(n)
    predict(x, p, a, q, h, jump_bits, head, rec, dev, s0)
    w = normalised(logw)
    prior_mean, prior_var, rate, ess = weighted_moments(w, dev, s0, x[1])
    if not np.isfinite(y):
        return x, p, prior_mean, prior_var, rate, prior_mean, ess, False
    scale = rec[R_SCALE]
    lost = abs(y - prior_mean) > rec[R_RECOVER] * (math.sqrt(prior_var) + scale)
    update(x, p, logw, h, dev, s0, precision, y, scale, rec[R_DOF])
    w = normalised(logw)
    mean, var, rate, ess = weighted_moments(w, dev, s0, x[1])
    if ess < rec[R_ESS] * n:
        x, p = take(x, p, resample_by_code(int(rec[R_SCHEME]), w, u))
        logw[:] = -math.log(n)
    return x, p, mean, var, rate, prior_mean, ess, lost
