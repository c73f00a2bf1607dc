"""The paper's own measurement (section 3, Eq. 10), at integer pixels.

* P1: the gray-value profile along the P1 row; the gap is its peak, or the
  centre of the plateau when several pixels share the maximum.
* P2: the sharp point at the front of the keyhole: the foremost row (largest
  x, the weld advances to larger rows) of the saturated keyhole region
  connected to the beam pixel, and the centre of its pixels on that row.
* P_measured = (P1 + P2) / 2 and D = C_cal * (P_measured - L_center).

Kept as the reference the synthetic camera is calibrated against; the
production measurement is ``gap_tracking.measurement.robust``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gap_tracking.camera.mounting import Mounting
from gap_tracking.config import CameraGeometry, ReferenceMeasurementParams
from gap_tracking.measurement import kernels


@dataclass(frozen=True)
class ReferenceResult:
    """P1 and P2 columns (px), the fused deviation (mm); NaN where not found."""

    p1_col: float
    p2_col: float
    deviation_mm: float


def plateau_peak(profile: np.ndarray) -> float:
    """Column of the maximum of ``profile`` (W,), or the centre of its plateau."""
    top = np.flatnonzero(profile == profile.max())
    return float(top[0] + top[-1]) / 2.0 if top.size > 1 else float(top[0])


def keyhole_front_point(frame: np.ndarray, camera: CameraGeometry,
                        threshold_dn: int) -> float:
    """Column of the foremost row of the saturated region holding the beam pixel (NaN if
    none): the centre of that row's pixels of the region."""
    h, w = frame.shape
    buffers = _BUFFERS.get((h, w))
    if buffers is None:
        buffers = _BUFFERS[(h, w)] = (np.zeros((h, w), dtype=np.bool_),
                                      np.empty(h * w, dtype=np.int64))
    front, first, last = kernels.region_front(frame, threshold_dn, camera.beam_row_px,
                                              camera.beam_col_px, *buffers)
    if front < 0:
        return float("nan")
    return float(first + last) / 2.0


# Work buffers of the region fill, one pair per image size (a frame's worth each).
_BUFFERS: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}


def measure_reference(frame: np.ndarray, camera: CameraGeometry,
                      params: ReferenceMeasurementParams) -> ReferenceResult:
    """The paper's P1/P2 measurement of one (H, W) uint8 frame as the camera delivers it;
    the columns are the weld frame's."""
    if not camera.upright:
        mounting = Mounting(camera)
        frame, camera = mounting.to_weld(frame), mounting.weld_geometry
    p1 = plateau_peak(frame[camera.p1_row_px])
    p2 = keyhole_front_point(frame, camera, params.keyhole_threshold_dn)
    p = 0.5 * (p1 + p2)
    # Integer pixels, as the paper: the fused position is rounded down to a pixel.
    return ReferenceResult(p1, p2, camera.col_to_deviation_mm(float(np.floor(p))))
