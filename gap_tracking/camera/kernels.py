"""Compiled (numba) pixel loop of the synthetic camera's sensor (``renderer``)."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def expose(radiance: np.ndarray, gain: np.ndarray, offset: np.ndarray, lut: np.ndarray,
           noise_index: np.ndarray, read_var_dn2: np.float32, shot_dn_per_dn: np.float32,
           clip_dn: np.float32, full_scale_dn: np.float32) -> np.ndarray:
    """Sensor model over (H, W) float32 radiance -> (H, W) uint8, in one pass.

    Per pixel, in float32 and in the order of the numpy formulation it
    replaces: signal = clip(radiance * gain, 0, clip_dn); sigma = sqrt(read_var
    + shot * signal); signal += offset + sigma * lut[noise_index]; clip to
    [0, full_scale]; round. Bit-identical to it (no fast-math).
    """
    h, w = radiance.shape
    out = np.empty((h, w), np.uint8)
    zero = np.float32(0.0)
    half = np.float32(0.5)
    for r in range(h):
        for c in range(w):
            s = radiance[r, c] * gain[r, c]
            s = min(max(s, zero), clip_dn)
            sigma = np.sqrt(read_var_dn2 + shot_dn_per_dn * s)
            s = s + offset[r, c]
            s = s + sigma * lut[noise_index[r, c]]
            s = min(max(s, zero), full_scale_dn)
            out[r, c] = np.uint8(s + half)
    return out


@njit(cache=True, nogil=True)
def compose(pool: np.ndarray, ridge_row0: int, ridge_along: np.ndarray,
            ridge_across: np.ndarray, plume_amp: np.float32, plume_u: np.ndarray,
            plume_v: np.ndarray) -> np.ndarray:
    """Pool + ridge + plume radiance, (H, W) float32, in one pass.

    The ridge is the rank-one ``outer(ridge_along, ridge_across)`` on rows
    from ``ridge_row0``, the plume ``plume_amp * outer(plume_u, plume_v)``
    (skipped when ``plume_amp`` is 0); the same float32 operations, in the
    same order, as adding the two outer products to a copy of the pool.
    """
    h, w = pool.shape
    out = np.empty((h, w), np.float32)
    with_plume = plume_amp > 0
    for r in range(h):
        for c in range(w):
            x = pool[r, c]
            if r >= ridge_row0:
                x = x + ridge_along[r - ridge_row0] * ridge_across[c]
            if with_plume:
                x = x + plume_amp * (plume_u[r] * plume_v[c])
            out[r, c] = x
    return out
