"""Compiled (numba) inner loops of the particle filter: one pass per stage over N particles.

Pure functions of arrays and scalars; ``particle_filter`` owns the state,
the generator and the algorithm's control flow.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from gap_tracking.estimation.model import (R_ACCEL, R_DOF, R_DT, R_ESS, R_JUMP_LEVEL,
                                           R_JUMP_MM, R_OSC_C, R_OSC_Q, R_OSC_S, R_POS,
                                           R_RECOVER, R_SCALE, R_SCHEME, R_VIBRATION)
from gap_tracking.estimation.resampling import resample_by_code

# No fastmath on any kernel: with any of its flags, the code a process compiles and
# the same kernel loaded from numba's cache by another process differ in the last bit
# (1e-19 m on 85 of the paper ramp's 1000 estimates), so a lock-step run would equal an
# offline one only if both had found the cache in the same state. It bought nothing
# measurable at the default 100 Rao-Blackwellised particles (docs/estimation.md).


@njit(cache=True, nogil=True)
def propagate(x: np.ndarray, bits: np.ndarray, lut: np.ndarray, head: float, y: float,
              rec: np.ndarray) -> None:
    """Eq. 14 in place on particles x (dim, N), with the model's numbers of this step
    from the parameter record ``rec`` (``model.R_*``).

    ``bits`` (rows, N) uint16 random: row 0 the acceleration noise, row 1 the
    jump decision (a jump when bits < the jump level), row 2 the jump size, row 3
    the position noise, rows 4-5 the vibration mode's noise; ``lut`` maps
    ``bits >> 4`` to N(0, 1) samples.

    A jumping particle is re-drawn around the measurement y (spread: the
    measurement scale), when there is one ("sensor resetting"): a step in the
    seam is then caught by the few particles that jumped onto it in the very
    frame it shows, not by a blind N(x, jump_mm) draw that rarely lands there.
    Without a measurement the jump is blind.
    """
    dt, accel_std, pos_std = rec[R_DT], rec[R_ACCEL], rec[R_POS]
    jump_level, jump_std, y_std = rec[R_JUMP_LEVEL], rec[R_JUMP_MM], rec[R_SCALE]
    osc_c, osc_s, osc_q = rec[R_OSC_C], rec[R_OSC_S], rec[R_OSC_Q]
    n = x.shape[1]
    half = 0.5 * dt * dt
    vib = rec[R_VIBRATION] > 0.0
    for i in range(n):
        a = accel_std * lut[bits[0, i] >> 4]
        x1 = x[0, i]
        x[2, i] = x1
        x[0, i] = x1 + dt * x[1, i] + half * a - head + pos_std * lut[bits[3, i] >> 4]
        x[1, i] += dt * a
        if bits[1, i] < jump_level:
            if np.isfinite(y):
                x[0, i] = y + y_std * lut[bits[2, i] >> 4]
            else:
                x[0, i] += jump_std * lut[bits[2, i] >> 4]
        if vib:
            o1 = osc_c * x[3, i] - osc_s * x[4, i] + osc_q * lut[bits[4, i] >> 4]
            x[4, i] = osc_s * x[3, i] + osc_c * x[4, i] + osc_q * lut[bits[5, i] >> 4]
            x[3, i] = o1


@njit(cache=True, nogil=True)
def deviation(x: np.ndarray, rec: np.ndarray) -> np.ndarray:
    """H X per particle: x1 (+ o1 with the vibration mode), (N,)."""
    if rec[R_VIBRATION] > 0.0:
        return x[0] + x[3]
    return x[0]


@njit(cache=True, nogil=True)
def normalised_moments(w: np.ndarray, total: float, dev: np.ndarray, rate: np.ndarray
                       ) -> tuple[float, float, float, float, np.ndarray]:
    """Divide the unnormalised weights w (in place) by their sum ``total``; return the
    weighted mean and variance of dev, the mean of rate, the ESS and w."""
    mean = 0.0
    mean_rate = 0.0
    sq = 0.0
    for i in range(w.size):
        w[i] /= total
        mean += w[i] * dev[i]
        mean_rate += w[i] * rate[i]
        sq += w[i] * w[i]
    var = 0.0
    for i in range(w.size):
        d = dev[i] - mean
        var += w[i] * d * d
    return mean, var, mean_rate, 1.0 / sq, w


@njit(cache=True, nogil=True)
def moments(logw: np.ndarray, dev: np.ndarray, rate: np.ndarray
            ) -> tuple[float, float, float, float, np.ndarray]:
    """Weighted mean and variance of dev, mean of rate, ESS, and the normalised weights."""
    n = logw.size
    top = logw.max()
    w = np.empty(n)
    total = 0.0
    for i in range(n):
        w[i] = math.exp(logw[i] - top)
        total += w[i]
    return normalised_moments(w, total, dev, rate)


@njit(cache=True, nogil=True)
def uniform_moments(dev: np.ndarray, rate: np.ndarray) -> tuple[float, float, float, float]:
    """``moments`` when every weight is 1/N (right after resampling): no exponentials."""
    n = dev.size
    mean = dev.mean()
    var = 0.0
    for i in range(n):
        d = dev[i] - mean
        var += d * d
    return mean, var / n, rate.mean(), float(n)


@njit(cache=True, nogil=True)
def weigh(logw: np.ndarray, dev: np.ndarray, rate: np.ndarray, y: float, scale: float,
          dof: float) -> tuple[float, float, float, float, np.ndarray]:
    """Add log p(y | dev) (Student-t with dof > 0, else Gaussian), renormalise the
    log-weights and return ``moments`` of the updated weights, in one pass pair."""
    n = logw.size
    inv = 1.0 / scale
    top = -np.inf
    for i in range(n):
        z = (y - dev[i]) * inv
        if dof > 0.0:
            logw[i] += -0.5 * (dof + 1.0) * math.log1p(z * z / dof)
        else:
            logw[i] += -0.5 * z * z
        if logw[i] > top:
            top = logw[i]
    w = np.empty(n)
    total = 0.0
    for i in range(n):
        w[i] = math.exp(logw[i] - top)
        total += w[i]
    shift = top + math.log(total)
    for i in range(n):
        logw[i] -= shift
    return normalised_moments(w, total, dev, rate)


@njit(cache=True, nogil=True)
def weigh_from_uniform(dev: np.ndarray, rate: np.ndarray, y: float, scale: float,
                       dof: float) -> tuple[float, float, float, float, np.ndarray]:
    """``weigh`` when every prior weight is 1/N (the paper's resample-every-frame case).

    The weights are then the one-step likelihoods normalised by their sum;
    for a Student-t with an odd integer dof the power (1 + z^2/dof)^-(dof+1)/2
    takes only multiplications (and a square root for even dof), no exp/log.
    Returns ``moments``; the caller re-derives log-weights only if it keeps them.
    """
    n = dev.size
    inv = 1.0 / scale
    half_power = dof + 1.0  # twice the exponent
    integral = dof > 0.0 and half_power == np.floor(half_power) and half_power <= 64.0
    whole = int(half_power) // 2
    # Normalise by the most likely particle, so nothing underflows.
    z2min = np.inf
    for i in range(n):
        z = (y - dev[i]) * inv
        z2min = min(z2min, z * z)
    rmin = 1.0 + z2min / dof if dof > 0.0 else 1.0
    w = np.empty(n)
    total = 0.0
    for i in range(n):
        z = (y - dev[i]) * inv
        if integral:
            r = (1.0 + z * z / dof) / rmin
            p = 1.0
            for _ in range(whole):
                p *= r
            if int(half_power) % 2 == 1:
                p *= math.sqrt(r)
            w[i] = 1.0 / p
        elif dof > 0.0:
            w[i] = math.exp(-0.5 * (dof + 1.0) * math.log((1.0 + z * z / dof) / rmin))
        else:
            w[i] = math.exp(-0.5 * (z * z - z2min))
        total += w[i]
    return normalised_moments(w, total, dev, rate)


@njit(cache=True, nogil=True)
def take_columns(x: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """x[:, idx] as a new (dim, N) array."""
    out = np.empty_like(x)
    for j in range(idx.size):
        k = idx[j]
        for r in range(x.shape[0]):
            out[r, j] = x[r, k]
    return out


@njit(cache=True, nogil=True)
def filter_step(x: np.ndarray, logw: np.ndarray, uniform: bool, bits: np.ndarray,
                lut: np.ndarray, u: np.ndarray, head: float, y: float, rec: np.ndarray):
    """One whole PF step: propagate, weigh (if y is finite), resample on the ESS rule;
    every number of the model and the filter from the parameter record ``rec``
    (``model.R_*``: the step's dt and model terms, the ESS threshold, the resampling
    scheme's code, the lost-measurement threshold).

    Returns (x, uniform, mean, var, rate, prior_mean, ess, lost): the particle
    array (new after resampling), whether the weights are now all 1/N, the
    estimate's moments, the prior mean, the ESS, and whether y fell more than
    the threshold's spreads outside the predicted cloud. ``logw`` is updated
    in place; ``u`` holds N uniforms for the resampling scheme.
    """
    propagate(x, bits, lut, head, y, rec)
    scale, dof = rec[R_SCALE], rec[R_DOF]
    dev = deviation(x, rec)
    if uniform:
        prior_mean, prior_var, rate, ess = uniform_moments(dev, x[1])
    else:
        prior_mean, prior_var, rate, ess, _ = moments(logw, dev, x[1])
    if not np.isfinite(y):
        return x, uniform, prior_mean, max(prior_var, 0.0), rate, prior_mean, ess, False
    lost = abs(y - prior_mean) > rec[R_RECOVER] * (math.sqrt(max(prior_var, 0.0)) + scale)
    if uniform:
        mean, var, rate, ess, w = weigh_from_uniform(dev, x[1], y, scale, dof)
    else:
        mean, var, rate, ess, w = weigh(logw, dev, x[1], y, scale, dof)
    n = dev.size
    if ess < rec[R_ESS] * n:
        x = take_columns(x, resample_by_code(int(rec[R_SCHEME]), w, u))
        logw[:] = -math.log(n)
        uniform = True
    else:
        if uniform:
            for i in range(n):
                logw[i] = math.log(w[i]) if w[i] > 0.0 else -np.inf
        uniform = False
    return x, uniform, mean, max(var, 0.0), rate, prior_mean, ess, lost
