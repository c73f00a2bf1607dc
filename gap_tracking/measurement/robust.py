"""The production gap measurement: sub-pixel P1 and P2, distractor rejection, validity.

It reads only the pixels it needs: a band of ``2 * band_half_rows + 1`` rows
around the P1 row within +-``search_mm`` of the beam, and a square patch
around the keyhole.

* **P1 (heated ridge).** Per column, the median over the band rows (a
  spatter streak crossing one or two rows is ignored); the profile is
  correlated with a zero-mean kernel matched to the ridge width up to 0.1 mm
  (a narrow Gaussian minus a 4x wider one), which cancels the pool's and the plume's
  slow gradients; the peak is refined to sub-pixel by a parabola through its three
  samples. Its strength over the response's robust noise (MAD) is the SNR; below
  ``min_ridge_snr`` there is no ridge.
* **The search window follows the seam.** The band spans +-``search_mm`` of
  where the ridge was found last (``track_window``; of the beam at first and
  after ``track_lost_frames`` frames without a ridge), kept inside the frame,
  as a commercial tracker moves its region of interest. A peak on the window's
  edge is no peak: the response still rises there, the ridge lies beyond (the
  window moves toward it, the frame gives no P1). A gap outside the window is
  invalid, never wrong.
* **Levels follow the exposure.** The keyhole and ridge levels are fractions
  of the keyhole core's level (the median of the 5 x 5 pixels at the beam
  pixel): full scale where the keyhole saturates, as it does on most cameras;
  where it does not, a gain or exposure step scales the level with the frame,
  and the same frames stay valid. Never below a quarter of full scale.
* **P2 (keyhole front point).** Pixels at or above ``keyhole_level`` of that
  level in the patch; the 8-connected region holding the beam pixel is the
  keyhole (none, or smaller than ``keyhole_min_px``: no keyhole); the centroid
  of its pixels on its ``tip_rows`` foremost rows is the front point.
* **Fusion.** Inverse-variance weights from ``p1_std_mm`` and ``p2_std_mm``;
  if the two disagree by more than ``gate_mm`` the frame is invalid (a distractor
  fooled one of them). With one feature missing, the other is used alone if
  ``allow_p1_only`` / ``allow_p2_only`` (its variance reported). A second ridge-like
  peak nearly as strong as the first (``ambiguity_ratio``) makes P1 ambiguous:
  spatter on the P1 row.
* **The plates' step** (``edge_step_frames`` > 0; 0 turns it off). Where one plate
  is brighter than the other, the step in gray level under the ridge pulls the peak
  towards the brighter plate. The step's height is estimated over the last frames
  from the response's odd part around the peak (``EdgeStep``), and the peak is found
  again with the step's response taken out. The measurer then remembers frames:
  ``reset`` it for a new weld.
* **Width.** Gaussians of FWHM 0.2-8x ``ridge_width_mm``, each with a quadratic
  baseline (the pool's glow curves across the row), are fitted by least squares to
  the band profile within +-0.4 mm (or 2.5x ``ridge_width_mm``, if wider) of the P1
  peak; the best one's FWHM is the ridge's width, the gap's width as the camera sees
  it. A peak wider than ``max_ridge_width_ratio`` x ``ridge_width_mm`` (the gap width
  the config expects) is no gap: a tack weld bridging the gap on the P1 row, a bead,
  or a closed gap's glow; one narrower than ``min_ridge_width_ratio`` x it is a spatter
  streak. Either makes P1 missing, and the frame invalid unless P2 may stand alone.

Invalid frames give NaN and a reason, never a wrong number.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gap_tracking.camera.mounting import Mounting
from gap_tracking.config import CameraGeometry, MeasurementParams
from gap_tracking.errors import FrameError
from gap_tracking.measurement import kernels
from gap_tracking.measurement.frames import full_scale

KEYHOLE_CORE_PX = 2  # the keyhole core: the (2k + 1)^2 pixels at the beam pixel
MIN_EXPOSURE_LEVEL = 0.25  # of full scale: the least the keyhole core's level is taken as

ON_THE_EDGE = "P1 peak on the search window's edge (the gap lies beyond it)"
# A peak this close (response samples) to the window's edge is on it: a ridge just
# beyond the edge peaks a sample or two inside, pulled by its half outside.
EDGE_MARGIN_PX = 2
NOISE_FLOOR = 0.5 / 255.0  # the smallest noise assumed: half an 8-bit gray level
# The P1 kernel is matched to the expected ridge width up to this FWHM: a wider ridge's
# centre is found as well by its sharpest part, while a wider kernel's surround reaches
# into the pool's curvature (a 0.2 mm gap on our camera: RMSE 0.0127 mm with the 0.1 mm
# kernel, 0.0189 with a 0.2 mm one).
P1_KERNEL_MAX_FWHM_MM = 0.10
# The width fit: the widths it tells apart (x the expected width), and the half-width
# of the samples it fits (mm: at least WIDTH_WINDOW_MM, else WIDTH_WINDOW x the width).
WIDTH_RANGE = (0.2, 8.0)
WIDTH_STEPS = 12
WIDTH_WINDOW_MM = 0.4
WIDTH_WINDOW = 2.5
# The plates' brightness step is fitted to the response's odd part this far from the
# ridge's centre (mm): beyond the ridge's own reach, within the band's.
STEP_FIT_MM = (0.10, 0.40)
# Frames of evidence before a step is believed in full (the estimate is shrunk to 0
# by n / (n + STEP_PRIOR_FRAMES) after n frames with a ridge).
STEP_PRIOR_FRAMES = 30.0
# The glow's part is told from the step once the ridge has been seen on both sides
# of the beam (this many frames at least STEP_SIDE_MM away on either side), or where
# it needs no telling: while the ridge's recent mean position is within STEP_CENTRED_MM
# of the beam (a closed loop keeps it there). 4 and 2 pixels of our 0.0088 mm camera.
STEP_SIDE_FRAMES = 20
STEP_SIDE_MM = 0.0352
STEP_CENTRED_MM = 0.0176
# The glow slope's regulariser (mm^2, a pixel of our camera squared): a seam that stays
# put leaves the slope 0 rather than undefined.
STEP_SLOPE_PRIOR_MM2 = 0.0088 ** 2
# The glow's part of the odd response (h1 * d) belongs to the camera and the process,
# not to the joint: it is averaged over this many times longer than the step.
STEP_SLOPE_MEMORY = 10.0


@dataclass(frozen=True)
class Measurement:
    """One frame's measurement; deviations in mm, NaN where not found."""

    deviation_mm: float
    variance_mm2: float
    p1_mm: float
    p2_mm: float
    p1_snr: float
    reason: str  # "" when valid
    # Where it was found, in pixels (NaN: not found): the ridge's column on the P1 row
    # (also when too weak to count: p1_mm NaN), the keyhole's front point and its area.
    p1_col_px: float = math.nan
    front_row_px: float = math.nan
    front_col_px: float = math.nan
    keyhole_area_px: int = 0
    # The gap's width: the FWHM (mm) of the Gaussian that fits the ridge best. NaN where
    # the P1 peak is no gap's ridge (p1_mm NaN).
    width_mm: float = math.nan

    @property
    def valid(self) -> bool:
        """True when the frame gave a deviation."""
        return not self.reason


def _ridge_kernel(sigma_px: float, wide_factor: float = 4.0) -> np.ndarray:
    half = int(math.ceil(3 * wide_factor * sigma_px))
    x = np.arange(-half, half + 1, dtype=np.float32)
    narrow = np.exp(-0.5 * (x / sigma_px) ** 2)
    wide = np.exp(-0.5 * (x / (wide_factor * sigma_px)) ** 2)
    kernel = narrow / narrow.sum() - wide / wide.sum()
    return kernel / np.abs(kernel).sum()


class EdgeStep:
    """The brightness step between the plates across the gap (edge mismatch: one plate
    hotter, higher or more reflective), from the frames seen so far.

    A step under the ridge leans the matched filter's response and shifts its peak
    towards the brighter plate; a symmetric ridge leaves the response's odd part zero.
    Each frame's odd part gives a step height h (gray levels), as noisy as the frame
    (about 10 levels on our camera), and most of it is the pool's glow across the row,
    which changes with where the ridge is: h = h0 + h1 * d at the ridge's position d
    (mm from the beam). Running means fit both by least squares, h1 over ten
    times longer than h0: h0, the part that stays wherever the ridge goes, is the
    plates' step, over the last ``frames`` frames (fewer at first). Until the ridge
    has been seen on both sides of the beam h1 is not known, and h0 is taken as 0
    unless the ridge has stayed near the beam (where h1 * d is small anyway). ``frames`` 0
    keeps it at 0 (no correction).
    """

    def __init__(self, frames: int) -> None:
        self.frames = frames
        self.reset()

    def reset(self) -> None:
        """Forget every frame (a new weld)."""
        self.n = 0
        self.sides = [0, 0]  # frames with the ridge this far left / right of the beam
        # Means over the long memory (the glow's slope) and over ``frames`` (the step);
        # plain floats: this runs once a frame, and a small array costs more than it does.
        self._d = self._dd = self._h = self._dh = 0.0
        self._d_recent = self._h_recent = 0.0
        self.height = 0.0
        """The plates' step h0 (gray levels, + : the +column plate brighter; 0 until the
        step can be told from the glow)."""

    def update(self, d_mm: float, h: float) -> None:
        """One frame's ridge position (mm from the beam) and odd part (gray levels)."""
        if not self.frames or not (math.isfinite(d_mm) and math.isfinite(h)):
            return
        self.n += 1
        if abs(d_mm) > STEP_SIDE_MM:
            self.sides[d_mm > 0] += 1
        rate = max(1.0 / self.n, 1.0 / (STEP_SLOPE_MEMORY * self.frames))
        self._d += rate * (d_mm - self._d)
        self._dd += rate * (d_mm * d_mm - self._dd)
        self._h += rate * (h - self._h)
        self._dh += rate * (d_mm * h - self._dh)
        rate = max(1.0 / self.n, 1.0 / self.frames)
        self._d_recent += rate * (d_mm - self._d_recent)
        self._h_recent += rate * (h - self._h_recent)
        d, h1 = self._d_recent, self.glow_slope
        if min(self.sides) < STEP_SIDE_FRAMES and abs(d) > STEP_CENTRED_MM:
            self.height = 0.0  # h1 unknown, and it matters here: a ridge seen on one side
        else:
            self.height = (self._h_recent - h1 * d) * self.n / (self.n + STEP_PRIOR_FRAMES)

    @property
    def glow_slope(self) -> float:
        """h1, the glow's part of the odd response per mm of the ridge's position."""
        return (self._dh - self._d * self._h) / (self._dd - self._d * self._d
                                                 + STEP_SLOPE_PRIOR_MM2)


class GapMeasurer:
    """Measure the deviation in (H, W) mono8 / mono16 frames of one camera, as it delivers
    them; the pixels it reports are the weld frame's (``camera.mounting``)."""

    def __init__(self, camera: CameraGeometry, params: MeasurementParams) -> None:
        self.mounting = Mounting(camera)
        self.delivered = camera
        camera = self.camera = self.mounting.weld_geometry
        self.params = params
        mm = camera.mm_per_px
        sigma_px = min(params.ridge_width_mm, P1_KERNEL_MAX_FWHM_MM) / 2.3548 / mm
        self._kernel = _ridge_kernel(sigma_px).astype(np.float64)
        # The band holds the search range and the kernel's reach beyond it on either side,
        # so that the matched filter's response covers +-search_mm, whatever the width.
        # (and EDGE_MARGIN_PX more: a peak within +-search_mm is never on the edge).
        half = int(round(params.search_mm / mm)) + EDGE_MARGIN_PX + len(self._kernel) // 2
        self._span = min(2 * half + 1, camera.width_px)  # the band's columns
        self._window_half = half
        self._track_col: float | None = None  # where the ridge was last found (weld px)
        self._lost = 0  # frames since then
        self._c0, self._c1 = self._window(float(camera.beam_col_px))  # the band's columns
        self._r0 = max(camera.p1_row_px - params.band_half_rows, 0)
        self._r1 = min(camera.p1_row_px + params.band_half_rows + 1, camera.height_px)
        self._kernel_norm = float(np.sqrt(np.sum(self._kernel ** 2)))
        # Response of the kernel to a ridge of unit height: contrast -> response.
        x = np.arange(len(self._kernel)) - len(self._kernel) // 2
        self._kernel_gain = float(self._kernel @ np.exp(-0.5 * (x / sigma_px) ** 2))
        self._exclusion_px = int(math.ceil(3 * sigma_px))
        # The matched filter's response (``kernels.ridge_peak`` fills it), its length and
        # the profile index of its first sample.
        self._half = len(self._kernel) // 2
        self._resp_n = (self._c1 - self._c0) - len(self._kernel) + 1
        self._resp = np.empty(self._c1 - self._c0)
        # A unit step's response (brighter on the +column side) at the integer offsets
        # x from it, and its odd part at the offsets the step's height is fitted over.
        x = np.arange(-self._half - 1, self._half + 2)
        self._step_table = np.array([self._kernel[max(self._half - k, 0):].sum()
                                     if k >= -self._half else 0.0 for k in x])
        self._step_x0 = float(x[0])
        self._step_offsets = np.arange(STEP_FIT_MM[0] / mm, STEP_FIT_MM[1] / mm)
        self._step_template = (np.interp(self._step_offsets, x, self._step_table)
                               - np.interp(-self._step_offsets, x, self._step_table))
        self.edge_step = EdgeStep(params.edge_step_frames)
        # Gaussians of FWHM 0.2-8 x the expected width, fitted over the window.
        expected = params.ridge_width_mm
        self._width_sigmas = np.geomspace(WIDTH_RANGE[0] * expected, WIDTH_RANGE[1] * expected,
                                          WIDTH_STEPS) / 2.3548 / mm
        h = int(math.ceil(max(WIDTH_WINDOW_MM, WIDTH_WINDOW * expected) / mm))
        x = np.arange(-h, h + 1, dtype=np.float64)
        self._width_templates = np.exp(-0.5 * (x[None, :] / self._width_sigmas[:, None]) ** 2)
        n = int(round(params.keyhole_patch_mm / mm))
        self._kr0 = max(camera.beam_row_px - n, 0)
        self._kr1 = min(camera.beam_row_px + n + 1, camera.height_px)
        self._kc0 = max(camera.beam_col_px - n, 0)
        self._kc1 = min(camera.beam_col_px + n + 1, camera.width_px)

    def reset(self) -> None:
        """Forget what earlier frames taught (the plates' step, where the seam was): a new
        weld."""
        self.edge_step.reset()
        self._track_col, self._lost = None, 0
        self._c0, self._c1 = self._window(float(self.camera.beam_col_px))

    def _window(self, centre_col: float) -> tuple[int, int]:
        """The band's columns [c0, c1) centred on ``centre_col``, kept inside the frame."""
        c0 = int(round(centre_col)) - self._window_half
        c0 = min(max(c0, 0), self.camera.width_px - self._span)
        return c0, c0 + self._span

    @property
    def window_centre_px(self) -> float:
        """The weld-frame column the next frame's P1 search is centred on."""
        return 0.5 * (self._c0 + self._c1 - 1)

    def _follow(self, p1_col: float, ridge: bool) -> None:
        """Centre the next search on the ridge found (``ridge``) at ``p1_col``; back on
        the beam after ``track_lost_frames`` frames without one."""
        p = self.params
        if ridge and p.track_window:
            self._track_col, self._lost = p1_col, 0
        else:
            self._lost += 1
            if self._lost >= p.track_lost_frames:
                self._track_col = None
        centre = self.camera.beam_col_px if self._track_col is None else self._track_col
        self._c0, self._c1 = self._window(centre)

    def measure(self, frame: np.ndarray) -> Measurement:
        """Measure one frame, (H, W) uint8 or uint16 as the camera delivers it."""
        cam = self.delivered
        if frame.ndim != 2 or frame.shape != (cam.height_px, cam.width_px):
            raise FrameError(f"frame is {'x'.join(map(str, frame.shape))}, the config expects "
                             f"{cam.height_px}x{cam.width_px}")
        frame = self.mounting.to_weld(frame)
        cam = self.camera
        full = full_scale(frame.dtype, cam.bit_depth)
        level = self._exposure_level(frame, full)
        p1_col, snr, width, why_no_p1 = self._p1(frame, full, level)
        # A ridge on the window's edge moves the window (the seam lies that way), though
        # it is no measurement.
        self._follow(p1_col, why_no_p1 in ("", ON_THE_EDGE))
        p2_col, front_row, area, why_no_p2 = self._p2(frame, level)
        p = self.params
        p1 = cam.col_to_deviation_mm(p1_col) if not why_no_p1 else math.nan
        p2 = cam.col_to_deviation_mm(p2_col) if not why_no_p2 else math.nan
        v1, v2 = p.p1_std_mm ** 2, p.p2_std_mm ** 2
        found = (p1_col, front_row, p2_col, area, math.nan if why_no_p1 else width)
        if math.isfinite(p1) and math.isfinite(p2):
            if abs(p1 - p2) > p.gate_mm:
                return Measurement(math.nan, math.nan, p1, p2, snr, "P1 and P2 disagree", *found)
            w1 = v2 / (v1 + v2)
            return Measurement(w1 * p1 + (1 - w1) * p2, v1 * v2 / (v1 + v2), p1, p2, snr, "",
                               *found)
        if math.isfinite(p1) and p.allow_p1_only and not why_no_p2.startswith("no keyhole"):
            return Measurement(p1, v1, p1, p2, snr, "", *found)
        if math.isfinite(p2) and p.allow_p2_only:
            return Measurement(p2, v2, p1, p2, snr, "", *found)
        reason = why_no_p2 or why_no_p1
        if not math.isfinite(p1) and why_no_p2:
            reason = f"{why_no_p2}; {why_no_p1}"
        return Measurement(math.nan, math.nan, p1, p2, snr, reason, *found)

    def _exposure_level(self, frame: np.ndarray, full: float) -> float:
        """The level the keyhole and ridge levels are fractions of: the keyhole core's
        (the median of the ``KEYHOLE_CORE_PX`` block at the beam pixel), full scale
        where it saturates; a gain or exposure step scales it as it scales the frame.
        Never below ``MIN_EXPOSURE_LEVEL`` x full scale (a dark beam pixel is no
        keyhole, the levels stay where a keyhole would be)."""
        core = kernels.block_median(frame, self.camera.beam_row_px, self.camera.beam_col_px,
                                    KEYHOLE_CORE_PX)
        return max(core, MIN_EXPOSURE_LEVEL * full)

    def _why_no_ridge(self, snr: float, width_mm: float) -> str:
        """Why the P1 peak is not the gap's ridge ("" when it is)."""
        p = self.params
        if snr < p.min_ridge_snr:
            return "no ridge on the P1 row"
        if width_mm > p.max_ridge_width_ratio * p.ridge_width_mm:
            return (f"P1 peak {width_mm:.2f} mm wide: no gap's ridge (a tack weld or a bead "
                    f"on the P1 row, a closed gap; or a gap wider than ridge_width_mm "
                    f"{p.ridge_width_mm:g} says)")
        if width_mm < p.min_ridge_width_ratio * p.ridge_width_mm:
            return f"P1 peak {width_mm:.3f} mm wide: no gap's ridge (a spatter streak)"
        return ""

    def _p1(self, frame: np.ndarray, full: float, level: float
            ) -> tuple[float, float, float, str]:
        """Sub-pixel column of the ridge on the P1 band, its SNR (0 when ambiguous), its
        width (mm; NaN when too weak to be fitted) and why it is no gap's ridge ("" when
        it is)."""
        profile = kernels.band_median(frame[self._r0:self._r1, self._c0:self._c1])
        col, peak, second, noise = kernels.ridge_peak(profile, self._kernel, self._exclusion_px,
                                                      self._resp)
        noise = max(noise, NOISE_FLOOR * full) * self._kernel_norm
        snr = peak / noise
        if peak < self.params.min_ridge_contrast * level * self._kernel_gain:
            snr = 0.0  # too faint to be the heated gap, whatever the noise
        if second > self.params.ambiguity_ratio * peak:
            snr = 0.0  # a second peak almost as strong elsewhere: spatter on the row
        width = math.nan
        if math.isfinite(col) and snr >= self.params.min_ridge_snr:  # else no width needed
            sigma_px = kernels.ridge_width(profile, int(round(col)), self._width_templates,
                                           self._width_sigmas)
            width = 2.3548 * sigma_px * self.camera.mm_per_px
        why = self._why_no_ridge(snr, width)
        if not why and not (self._half + EDGE_MARGIN_PX <= col
                            <= self._half + self._resp_n - 1 - EDGE_MARGIN_PX):
            # The response still rising at the window's edge: the ridge lies beyond it.
            why = ON_THE_EDGE
        if self.edge_step.frames and math.isfinite(col):
            if not why:
                h = kernels.step_height(self._resp, self._resp_n, self._half, col,
                                        self._step_offsets, self._step_template)
                self.edge_step.update((self._c0 + col - self.camera.beam_col_px)
                                      * self.camera.mm_per_px, h)
            step = self.edge_step.height
            if step:
                col = kernels.peak_without_step(self._resp, self._resp_n, self._half, col,
                                                step, self._step_table, self._step_x0)
        return self._c0 + col, snr, width, why

    def _p2(self, frame: np.ndarray, level: float) -> tuple[float, float, int, str]:
        """Sub-pixel column and row of the keyhole's front point and the keyhole's area
        (px), or a reason why there is none."""
        p, cam = self.params, self.camera
        patch = frame[self._kr0:self._kr1, self._kc0:self._kc1]
        area, bottom, col = kernels.keyhole_front(
            patch, p.keyhole_level * level, cam.beam_row_px - self._kr0,
            cam.beam_col_px - self._kc0, p.tip_rows)
        row = float(self._kr0 + bottom - 1) if area else math.nan
        at = self._kc0 + col
        if area == 0:
            return math.nan, math.nan, 0, "no keyhole at the beam pixel"
        if area < p.keyhole_min_px:
            return math.nan, row, area, "no keyhole (saturated region too small)"
        if bottom >= patch.shape[0]:
            return math.nan, row, area, "keyhole region runs out of the patch (plume or spatter)"
        return at, row, area, ""
