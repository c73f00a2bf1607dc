"""Compiled (numba) pixel loops of the production measurement (``robust``)."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def band_median(band: np.ndarray) -> np.ndarray:
    """Per-column median of a (rows, W) band (rows <= 15), (W,) float64."""
    rows, width = band.shape
    out = np.empty(width)
    buf = np.empty(rows)
    for c in range(width):
        for r in range(rows):  # insertion sort of one column
            v = float(band[r, c])
            k = r
            while k > 0 and buf[k - 1] > v:
                buf[k] = buf[k - 1]
                k -= 1
            buf[k] = v
        if rows % 2 == 1:
            out[c] = buf[rows // 2]
        else:
            out[c] = 0.5 * (buf[rows // 2 - 1] + buf[rows // 2])
    return out


@njit(cache=True, nogil=True)
def ridge_peak(profile: np.ndarray, kernel: np.ndarray, exclusion: int, resp: np.ndarray
               ) -> tuple[float, float, float, float]:
    """Matched-filter the profile into ``resp`` (its first ``profile.size - kernel.size +
    1`` samples; sample i is centred on profile index i + kernel.size // 2); return
    (sub-pixel index in the profile, peak response, strongest response outside
    +-exclusion of the peak, robust noise of the profile)."""
    k = kernel.size
    half = k // 2
    m = profile.size - k + 1
    if m < 3:
        return np.nan, 0.0, 0.0, 1.0
    best = 0
    for i in range(m):  # correlation ("valid" part only)
        acc = 0.0
        for j in range(k):
            acc += kernel[j] * profile[i + j]
        resp[i] = acc
        if acc > resp[best]:
            best = i
    peak = resp[best]
    second = -np.inf
    for i in range(m):
        if abs(i - best) > exclusion and resp[i] > second:
            second = resp[i]
    diff = np.empty(profile.size - 1)
    for i in range(diff.size):
        diff[i] = profile[i + 1] - profile[i]
    med = np.median(diff)
    noise = 1.4826 * np.median(np.abs(diff - med)) / np.sqrt(2.0)
    offset = _vertex(resp[best - 1], peak, resp[best + 1]) if 0 < best < m - 1 else 0.0
    return best + half + offset, peak, second, noise


@njit(cache=True, nogil=True)
def _vertex(a: float, b: float, c: float) -> float:
    """Where the parabola through (-1, a), (0, b), (1, c) peaks (0 unless it opens
    downwards)."""
    denom = a - 2.0 * b + c
    return 0.5 * (a - c) / denom if denom < 0.0 else 0.0


@njit(cache=True, nogil=True)
def _sample(values: np.ndarray, n: int, x: float) -> float:
    """``values[:n]`` linearly interpolated at the fractional index x (NaN outside)."""
    i = int(np.floor(x))
    if i < 0 or i + 1 >= n:
        return np.nan
    f = x - i
    return (1.0 - f) * values[i] + f * values[i + 1]


@njit(cache=True, nogil=True)
def step_height(resp: np.ndarray, m: int, half: int, centre: float, offsets: np.ndarray,
                template: np.ndarray) -> float:
    """The height (gray levels) of a brightness step across profile index ``centre`` that
    best explains the odd part of the response ``resp[:m]`` (``ridge_peak``'s) around it:
    the least-squares fit of resp(centre + r) - resp(centre - r) over the ``offsets`` r
    to ``template`` (the same of a unit step). A symmetric ridge has no odd part, so
    the fit sees the step alone. NaN when fewer than 6 offsets lie inside."""
    num = den = 0.0
    n = 0
    for j in range(offsets.size):
        a = _sample(resp, m, centre + offsets[j] - half)
        b = _sample(resp, m, centre - offsets[j] - half)
        if np.isnan(a) or np.isnan(b):
            continue
        num += (a - b) * template[j]
        den += template[j] * template[j]
        n += 1
    return num / den if n >= 6 else np.nan


@njit(cache=True, nogil=True)
def peak_without_step(resp: np.ndarray, m: int, half: int, centre: float, height: float,
                      table: np.ndarray, table_x0: float) -> float:
    """The sub-pixel profile index of the response's peak once the response of a step of
    ``height`` across ``centre`` is taken out of ``resp[:m]``; ``table`` samples a unit
    step's response at the integer offsets table_x0, table_x0 + 1, ... from the step (0
    before, ``table[-1]`` beyond). The peak is looked for within 3 samples of ``centre``."""
    i0 = int(round(centre)) - half
    lo, hi = max(i0 - 3, 0), min(i0 + 4, m)
    if hi - lo < 3:
        return centre
    x0 = half - centre - table_x0  # sample i lies i + x0 table steps from the step
    best, best_v = lo, -np.inf
    for i in range(lo, hi):
        v = resp[i] - height * _sample_clamped(table, i + x0)
        if v > best_v:
            best, best_v = i, v
    if not 0 < best < m - 1:
        return best + half
    a = resp[best - 1] - height * _sample_clamped(table, best - 1 + x0)
    c = resp[best + 1] - height * _sample_clamped(table, best + 1 + x0)
    return best + half + _vertex(a, best_v, c)


@njit(cache=True, nogil=True)
def _sample_clamped(values: np.ndarray, x: float) -> float:
    """``values`` linearly interpolated at the fractional index x, its end values beyond
    its ends."""
    if x <= 0.0:
        return values[0]
    if x >= values.size - 1:
        return values[-1]
    i = int(x)
    f = x - i
    return (1.0 - f) * values[i] + f * values[i + 1]


@njit(cache=True, nogil=True)
def keyhole_front(patch: np.ndarray, level: float, row0: int, col0: int, tip_rows: int
                  ) -> tuple[int, int, float]:
    """Flood-fill (8-connected) the region >= level holding (row0, col0) in ``patch``.

    Returns (area in pixels, foremost row + 1, mean column of the region's
    pixels on its ``tip_rows`` foremost rows); area 0 when the seed is below level.
    """
    h, w = patch.shape
    if patch[row0, col0] < level:
        return 0, 0, np.nan
    seen = np.zeros((h, w), dtype=np.bool_)
    stack_r = np.empty(h * w, dtype=np.int64)
    stack_c = np.empty(h * w, dtype=np.int64)
    rows_hit = np.zeros(h, dtype=np.int64)
    col_sum = np.zeros(h)
    top = 0
    stack_r[0], stack_c[0] = row0, col0
    seen[row0, col0] = True
    area = 0
    bottom = row0
    while top >= 0:
        r, c = stack_r[top], stack_c[top]
        top -= 1
        area += 1
        rows_hit[r] += 1
        col_sum[r] += c
        if r > bottom:
            bottom = r
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                rr, cc = r + dr, c + dc
                if 0 <= rr < h and 0 <= cc < w and not seen[rr, cc] and patch[rr, cc] >= level:
                    seen[rr, cc] = True
                    top += 1
                    stack_r[top], stack_c[top] = rr, cc
    count = 0
    total = 0.0
    for r in range(max(bottom - tip_rows + 1, 0), bottom + 1):
        count += rows_hit[r]
        total += col_sum[r]
    return area, bottom + 1, total / count


@njit(cache=True, nogil=True)
def ridge_width(profile: np.ndarray, centre: int, templates: np.ndarray, sigmas: np.ndarray
                ) -> float:
    """The ridge's std (px) at sample ``centre`` of the profile: of the Gaussians of std
    ``sigmas`` (px, ascending; ``templates[s]`` is Gaussian s sampled at -h..h, h =
    ``templates.shape[1] // 2``) centred there, each fitted by least squares with a
    quadratic baseline (the pool's glow curves across the row) over the window
    (clipped to the profile), the std that fits best, refined by a parabola through the
    residuals in log std. NaN when the window holds fewer than 7 samples or no fit has a
    positive height."""
    h = templates.shape[1] // 2
    lo = max(centre - h, 0)
    hi = min(centre + h + 1, profile.size)
    n = hi - lo
    if n < 7 or sigmas.size < 3:
        return np.nan
    # Normal equations of y = a + b x + c x^2 + d g(x): the sums without g once, those
    # with g per std.
    m = np.zeros((4, 4))
    rhs = np.zeros(4)
    syy = 0.0
    for i in range(lo, hi):
        x = float(i - centre)
        y = float(profile[i])
        p = 1.0
        for j in range(3):
            rhs[j] += p * y
            q = 1.0
            for k in range(3):
                m[j, k] += p * q
                q *= x
            p *= x
        syy += y * y
    res = np.full(sigmas.size, np.inf)
    for s in range(sigmas.size):
        for j in range(4):
            m[j, 3] = 0.0
        rhs[3] = 0.0
        sgg = 0.0
        for i in range(lo, hi):
            x = float(i - centre)
            g = templates[s, i - centre + h]
            m[0, 3] += g
            m[1, 3] += x * g
            m[2, 3] += x * x * g
            sgg += g * g
            rhs[3] += g * profile[i]
        m[3, 0], m[3, 1], m[3, 2], m[3, 3] = m[0, 3], m[1, 3], m[2, 3], sgg
        if abs(np.linalg.det(m)) < 1e-12:
            continue
        coef = np.linalg.solve(m, rhs)
        if coef[3] <= 0.0:
            continue
        res[s] = syy - (coef[0] * rhs[0] + coef[1] * rhs[1] + coef[2] * rhs[2]
                        + coef[3] * rhs[3])  # the fit's residual sum of squares
    best = int(np.argmin(res))
    if not np.isfinite(res[best]):
        return np.nan
    log_s = np.log(sigmas[best])
    if 0 < best < sigmas.size - 1 and np.isfinite(res[best - 1]) and np.isfinite(res[best + 1]):
        a, b, c = res[best - 1], res[best], res[best + 1]
        denom = a - 2.0 * b + c
        if denom > 0.0:
            step = 0.5 * (np.log(sigmas[best + 1]) - np.log(sigmas[best - 1]))
            log_s += 0.5 * (a - c) / denom * step
    return np.exp(log_s)


@njit(cache=True, nogil=True)
def region_front(frame: np.ndarray, level: int, row0: int, col0: int, seen: np.ndarray,
                 queue: np.ndarray) -> tuple[int, int, int]:
    """The 8-connected region of pixels >= ``level`` holding (row0, col0) in ``frame``,
    by a breadth-first fill (its cost is the region's, not the frame's): its foremost
    (largest) row and the first and last column of its pixels on that row; (-1, -1, -1)
    when the seed is below level. The same region as ``cv2.connectedComponents``'
    label of the seed. ``seen`` (H, W) bool all False and ``queue`` (H * W,) int64 are
    work buffers; ``seen`` is left all False again."""
    h, w = frame.shape
    if frame[row0, col0] < level:
        return -1, -1, -1
    queue[0] = row0 * w + col0
    seen[row0, col0] = True
    head, tail = 0, 1
    front, first, last = row0, col0, col0
    while head < tail:
        r, c = divmod(queue[head], w)
        head += 1
        if r > front:
            front, first, last = r, c, c
        elif r == front:
            first, last = min(first, c), max(last, c)
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                rr, cc = r + dr, c + dc
                if 0 <= rr < h and 0 <= cc < w and not seen[rr, cc] and frame[rr, cc] >= level:
                    seen[rr, cc] = True
                    queue[tail] = rr * w + cc
                    tail += 1
    for k in range(tail):
        r, c = divmod(queue[k], w)
        seen[r, c] = False
    return front, first, last


@njit(cache=True, nogil=True)
def block_median(frame: np.ndarray, row: int, col: int, k: int) -> float:
    """Median of the (2k + 1)^2 pixels around (row, col), cut to the frame (the mean of
    the two middle values for an even count): ``np.median`` of the block, a
    microsecond instead of tens."""
    h, w = frame.shape
    r0, r1 = max(row - k, 0), min(row + k + 1, h)
    c0, c1 = max(col - k, 0), min(col + k + 1, w)
    n = (r1 - r0) * (c1 - c0)
    buf = np.empty(n)
    m = 0
    for r in range(r0, r1):
        for c in range(c0, c1):
            v = float(frame[r, c])
            j = m
            while j > 0 and buf[j - 1] > v:  # insertion sort: 25 values
                buf[j] = buf[j - 1]
                j -= 1
            buf[j] = v
            m += 1
    if n % 2:
        return buf[n // 2]
    return 0.5 * (buf[n // 2 - 1] + buf[n // 2])
