"""What hides the gap now and then: spatter droplets and streaks, the vapour plume's
haze with its flicker, and the bursts (``Occlusion``) in which either covers the view.

Each function draws from, or is given, the renderer's process values: the draws come in
the order the renderer makes them, so a seed gives the same frames.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gap_tracking.config import CameraGeometry, RendererParams

SPATTER_RANGE_MM = 0.9       # mean flight distance of a droplet from the keyhole
SPATTER_MAX_STREAK_PX = 14.0  # motion-blur length of the fastest droplets in one exposure


@dataclass(frozen=True)
class Occlusion:
    """A burst in which the vapour plume or a spatter shower hides the gap."""

    kind: str  # "plume" or "spatter"


def plume_profiles(p: RendererParams, cam: CameraGeometry, u_mm: np.ndarray,
                   v_mm: np.ndarray, flicker: float, drift: float,
                   occlusion: Occlusion | None) -> tuple[float, np.ndarray, np.ndarray]:
    """The plume's amplitude and its profiles along (rows at ``u_mm``) and across (columns
    at ``v_mm``), for the flicker and drift process values of this frame (amplitude 0:
    none)."""
    amp = p.plume_peak * max(0.0, 1.0 + p.plume_flicker * flicker)
    centre_v = 0.25 * drift
    sigma = p.plume_sigma_mm
    centre_u = 0.2
    if occlusion is not None and occlusion.kind == "plume":
        amp, sigma = 1.3, 3.0 * sigma
        centre_u = (cam.p1_row_px - cam.beam_row_px) * cam.mm_per_px
    if amp <= 0.0:
        return 0.0, u_mm, v_mm
    gu = np.exp(-0.5 * ((u_mm - centre_u) / sigma) ** 2)
    gv = np.exp(-0.5 * ((v_mm - centre_v) / sigma) ** 2)
    return amp, gu, gv


def draw_spatter(rng: np.random.Generator, p: RendererParams, cam: CameraGeometry,
                 occlusion: Occlusion | None) -> list[tuple[int, int, np.ndarray]]:
    """Spatter droplets and streaks: (first row, first column, float32 radiance patch)."""
    rate = p.spatter_rate
    if occlusion is not None and occlusion.kind == "spatter":
        rate *= 40.0
    count = int(rng.poisson(rate))
    if count == 0:
        return []
    mm = cam.mm_per_px
    dist_px = rng.exponential(SPATTER_RANGE_MM / mm, count) + p.keyhole_radius_mm / mm
    angle = rng.uniform(0.0, 2.0 * math.pi, count)
    streak_px = rng.uniform(0.0, SPATTER_MAX_STREAK_PX, count)
    peak = p.spatter_peak * rng.lognormal(0.0, 0.5, count)
    if occlusion is not None and occlusion.kind == "spatter":  # a shower toward the front
        angle = rng.normal(0.0, 0.35, count)
        dist_px = rng.uniform(0.3, 1.2, count) * (cam.p1_row_px - cam.beam_row_px)
    out = []
    for d, a, s, pk in zip(dist_px, angle, streak_px, peak):
        droplet = _droplet(cam, d, a, s, pk)
        if droplet is not None:
            out.append(droplet)
    return out


def _droplet(cam: CameraGeometry, dist_px: float, angle: float, streak_px: float,
             peak: float) -> tuple[int, int, np.ndarray] | None:
    """One droplet's streak, ``dist_px`` from the beam at ``angle``; None off the frame."""
    row0 = cam.beam_row_px + dist_px * math.cos(angle)
    col0 = cam.beam_col_px + dist_px * math.sin(angle)
    row1 = row0 + streak_px * math.cos(angle)
    col1 = col0 + streak_px * math.sin(angle)
    rlo = int(max(min(row0, row1) - 3, 0))
    rhi = int(min(max(row0, row1) + 4, cam.height_px))
    clo = int(max(min(col0, col1) - 3, 0))
    chi = int(min(max(col0, col1) + 4, cam.width_px))
    if rlo >= rhi or clo >= chi:
        return None
    rr = np.arange(rlo, rhi, dtype=np.float32)[:, None]
    cc = np.arange(clo, chi, dtype=np.float32)[None, :]
    seg2 = max((row1 - row0) ** 2 + (col1 - col0) ** 2, 1e-6)
    t = np.clip(((rr - row0) * (row1 - row0) + (cc - col0) * (col1 - col0)) / seg2, 0, 1)
    d2 = (rr - row0 - t * (row1 - row0)) ** 2 + (cc - col0 - t * (col1 - col0)) ** 2
    # A streak spreads the droplet's light over its length (constant energy).
    return rlo, clo, (peak / (1.0 + 0.15 * streak_px)) * np.exp(-d2 / 1.2)


def add_spatter(radiance: np.ndarray, rect: tuple[int, int, int, int],
                droplets: list[tuple[int, int, np.ndarray]]) -> None:
    """Add the droplets' patches, as far as they fall inside the rectangle (row0, row1,
    col0, col1) whose radiance ``radiance`` is."""
    r0, r1, c0, c1 = rect
    for rlo, clo, patch in droplets:
        top, left = max(r0 - rlo, 0), max(c0 - clo, 0)
        bottom = min(r1 - rlo, patch.shape[0])
        right = min(c1 - clo, patch.shape[1])
        if top >= bottom or left >= right:
            continue
        radiance[rlo + top - r0:rlo + bottom - r0, clo + left - c0:clo + right - c0] += \
            patch[top:bottom, left:right]
