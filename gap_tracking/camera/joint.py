"""The joint beyond the gap's own ridge: what the scenario says of it in one frame
(``Weld``) and the radiance it adds (``Joint``).

A gap width that changes along the seam is the renderer's (a narrower gap holds less
heat); here are one plate brighter than the other (edge mismatch: a step across the
joint, heated by the pool like the ridge) and tack welds, which bridge the gap over their
length with a wider bead not quite centred on it, passing the rows ahead of the keyhole
as the weld advances.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gap_tracking.config import RendererParams

TACK_LENGTH_MM = 1.2      # a tack weld's length along the seam
TACK_BEAD_FWHM_MM = 0.45  # its bead's width across the joint
TACK_PEAK = 1.0           # the bead's radiance, in units of ridge_peak (heated like the ridge)
JOINT_EDGE_MM = 0.03      # how sharp the ends of a tack and the plates' mismatch step are


@dataclass(frozen=True)
class Weld:
    """What the joint looks like in one frame (from the scenario; no draws).

    gap_width_mm: the gap's width here (None: the renderer's ``gap_width_mm``);
    mismatch: extra radiance of the plate on the +column side, near the pool (edge
    mismatch: one plate brighter or higher); tack_u_mm: the centre of a tack weld, mm
    ahead of the beam along the seam (NaN: none in view); tack_offset_mm: its bead's
    centre from the gap's, across.
    """

    gap_width_mm: float | None = None
    mismatch: float = 0.0
    tack_u_mm: float = math.nan
    tack_offset_mm: float = 0.0

    @property
    def tack_in_view(self) -> bool:
        """A tack is in the rows ahead of the keyhole."""
        return math.isfinite(self.tack_u_mm)

    @property
    def plain(self) -> bool:
        """Nothing beyond the gap's width: no mismatch, no tack in view."""
        return self.mismatch == 0.0 and not self.tack_in_view


def true_width_mm(weld: Weld | None, nominal_mm: float) -> float:
    """The gap's true width (mm) in a frame of ``weld`` (0 where it is closed; None or no
    width given: ``nominal_mm``)."""
    if weld is None or weld.gap_width_mm is None:
        return nominal_mm
    return max(weld.gap_width_mm, 0.0)


def drawn_width_mm(weld: Weld | None, nominal_mm: float) -> float:
    """The width the ridge is drawn with (at least 5 um: its profile stays finite)."""
    if weld is None or weld.gap_width_mm is None:
        return nominal_mm
    return max(weld.gap_width_mm, 0.005)


def narrowing(weld: Weld | None, nominal_mm: float) -> float:
    """How much of the ridge's heat and the point's lean a narrower gap keeps (1: the
    nominal width or wider; 0: no gap)."""
    if weld is None or weld.gap_width_mm is None:
        return 1.0
    return min(max(weld.gap_width_mm, 0.0) / nominal_mm, 1.0)


class Joint:
    """The radiance a mismatch and a tack add, on the rows from the keyhole on.

    ``u_rows_mm``: each of those rows' distance ahead of the beam (mm, float32);
    ``v_mm``: each column's across the seam; ``row0``: the first of those rows.
    """

    def __init__(self, u_rows_mm: np.ndarray, v_mm: np.ndarray, row0: int,
                 params: RendererParams) -> None:
        self.u_mm, self.v_mm, self.row0, self.params = u_rows_mm, v_mm, row0, params
        # How the pool heats the joint along those rows (1 at the keyhole), float32: the
        # ridge's profile without the beam's own heat; the same in every frame.
        start = 0.5 * params.keyhole_radius_mm
        along = np.exp(-np.maximum(u_rows_mm - start, 0.0) / params.ridge_decay_mm)
        self.plate_along = along * (1.0 / (1.0 + np.exp(-(u_rows_mm - start) / 0.03)))

    def tack_rows(self, weld: Weld) -> np.ndarray:
        """How much of each row from the keyhole on the tack covers (0-1), float32."""
        u = self.u_mm
        a, b = weld.tack_u_mm - 0.5 * TACK_LENGTH_MM, weld.tack_u_mm + 0.5 * TACK_LENGTH_MM
        inside = 1.0 / (1.0 + np.exp(-np.clip((u - a) / JOINT_EDGE_MM, -30, 30)))
        inside *= 1.0 / (1.0 + np.exp(-np.clip((b - u) / JOINT_EDGE_MM, -30, 30)))
        return inside.astype(np.float32)

    def add(self, radiance: np.ndarray, rect: tuple[int, int, int, int], centre_mm: float,
            weld: Weld | None, tack: np.ndarray | None) -> None:
        """Add the plates' mismatch step and a tack's bead (``tack``: ``tack_rows``) to the
        radiance of ``rect`` (row0, row1, col0, col1), the joint's centre at ``centre_mm``
        across."""
        r0, r1, c0, c1 = rect
        first = max(r0, self.row0)
        if first >= r1 or weld is None:
            return
        rows = slice(first - self.row0, r1 - self.row0)
        along = self.params.ridge_peak * self.plate_along[rows]
        v = self.v_mm[c0:c1]
        out = radiance[first - r0:r1 - r0]
        if weld.mismatch:
            step = 1.0 / (1.0 + np.exp(-np.clip((v - centre_mm) / JOINT_EDGE_MM, -30, 30)))
            out += (weld.mismatch * along)[:, None] * step[None, :].astype(np.float32)
        if tack is not None:
            sigma = TACK_BEAD_FWHM_MM / 2.3548
            bead = np.exp(-0.5 * ((v - centre_mm - weld.tack_offset_mm) / sigma) ** 2)
            out += (TACK_PEAK * along * tack[rows])[:, None] * bead[None, :].astype(np.float32)
