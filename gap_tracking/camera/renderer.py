"""The synthetic near-infrared camera: keyhole, molten pool and gap ridge.

Physics, not noise on the answer (paper Figs. 3, 6, 7):

* The molten pool is a teardrop around the keyhole: short and bright ahead
  of it, long and dim behind it. The camera is fixed to the head, so the pool
  sits at the beam pixel in every frame and is computed once.
* Air in the gap conducts poorly, so heat accumulates along the gap: a ridge
  about the gap's width runs along the gap ahead of the keyhole, brighter
  the nearer the beam is to the gap.
* The keyhole (saturated, about the beam size) fluctuates in size with the
  recoil pressure, and its front sharpens into a point that leans toward the
  gap; the point wanders laterally from frame to frame (coloured).
* Disturbances: spatter droplets and streaks, vapour plume haze with flicker,
  shot and read noise, fixed-pattern gain and offset noise, 8-bit saturation.
* The joint itself (``Weld``, per frame, from the scenario): a gap width that
  changes along the seam (a narrower gap holds less heat, and the point
  leans less: at zero width there is neither ridge nor lean); one plate
  brighter than the other (edge mismatch: a step across the joint, heated
  by the pool like the ridge); tack welds, which bridge the gap over their
  length with a wider bead not quite centred on it, passing the rows ahead
  of the keyhole as the weld advances.

All draws come from generators seeded by the caller; the fixed pattern comes
from ``camera_seed`` (it belongs to the camera, not to the weld).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import cv2
import numpy as np

from gap_tracking.camera.kernels import compose, expose
from gap_tracking.camera.mounting import Mounting
from gap_tracking.camera.noise import Ar1
from gap_tracking.config import CameraGeometry, RendererParams
from gap_tracking.fastrandom import NORMAL_LUT32, random_u16

FULL_SCALE_DN = 255.0
KEYHOLE_RADIANCE = 3.0       # far above full scale: the keyhole always saturates
EDGE_PX = 0.8                # width of the keyhole's blurred edge (optics), pixels
RIDGE_WANDER_CORR_FRAMES = 1.0  # edge waviness: the weld advances 0.04 mm a frame
SPATTER_RANGE_MM = 0.9       # mean flight distance of a droplet from the keyhole
POOL_BLUR_MM = 0.05           # heat diffusion + optics blur of the pool outline
SPATTER_MAX_STREAK_PX = 14.0  # motion-blur length of the fastest droplets in one exposure
# A closed-loop frame renders again only where the deviation changes a pixel:
RIDGE_REACH_SIGMA = 15.0  # the ridge's float32 profile is exactly 0 beyond ~14.4 sigma
KEYHOLE_REACH_EDGES = 16  # beyond 16 blurred edges the keyhole adds < 1e-6 of full scale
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


@dataclass(frozen=True)
class Occlusion:
    """A burst in which the vapour plume or a spatter shower hides the gap."""

    kind: str  # "plume" or "spatter"


class IrCameraRenderer:
    """Render (H, W) uint8 frames for a given beam-to-gap deviation, as the camera delivers
    them: drawn in the weld frame and turned to the camera's mounting.

    Args:
        camera: geometry, mounting and calibration (the one config).
        params: physics-shaped renderer parameters.
        seed: seed of the weld's random process (keyhole, spatter, plume, shot noise).
    """

    def __init__(self, camera: CameraGeometry, params: RendererParams, seed: int) -> None:
        self.mounting = Mounting(camera)
        camera = self.camera = self.mounting.weld_geometry
        self.params = params
        h, w = camera.height_px, camera.width_px
        mm = camera.mm_per_px
        self._u_mm = ((np.arange(h) - camera.beam_row_px) * mm).astype(np.float32)
        self._v_mm = ((np.arange(w) - camera.beam_col_px) * mm).astype(np.float32)
        self._pool = self._static_pool()

        fixed = np.random.default_rng(params.camera_seed)
        self._gain = (FULL_SCALE_DN * params.exposure_gain
                      * (1.0 + params.prnu * fixed.standard_normal((h, w)))).astype(np.float32)
        self._offset = (params.dark_dn + params.dsnu_dn * fixed.standard_normal((h, w))
                        ).astype(np.float32)

        process, sensor = np.random.default_rng(seed).spawn(2)
        self._rng = process
        self._sensor_rng = sensor
        tau = params.process_corr_frames
        self._radius = Ar1(process, tau)
        self._tip_wander = Ar1(process, tau)
        self._tip_length = Ar1(process, tau)
        self._plume_flicker = Ar1(process, tau)
        self._plume_drift = Ar1(process, 10.0 * tau)
        self._ridge_flicker = Ar1(process, tau)
        self._ridge_wander = Ar1(process, RIDGE_WANDER_CORR_FRAMES)

        # The keyhole patch: +-patch_px around the beam.
        reach_mm = 2.5 * params.keyhole_radius_mm + 1.5 * params.tip_length_mm
        self._patch_px = int(math.ceil(reach_mm / mm)) + 3
        # Ridge rows: from the keyhole forward to the frame edge.
        self._ridge_row0 = max(camera.beam_row_px - 2, 0)
        # Rows the deviation can change: the ridge's and the keyhole patch's.
        self._dynamic_row0 = min(self._ridge_row0, max(camera.beam_row_px - self._patch_px, 0))

    # ------------------------------------------------------------------ static
    def _static_pool(self) -> np.ndarray:
        """Teardrop pool radiance, (H, W) float32: bright and short ahead, long and dim behind."""
        p = self.params
        u = self._u_mm[:, None]
        v = self._v_mm[None, :]
        ahead = u >= 0
        along = np.where(ahead, np.exp(-u / p.pool_front_mm), np.exp(u / p.pool_back_mm))
        # Half width: an elliptic outline, widest a little behind the keyhole,
        # closing to a point ahead (~2.5 front lengths) and along the tail.
        widest_mm = -0.6 * p.pool_half_width_mm
        reach = np.where(u >= widest_mm, 2.5 * p.pool_front_mm - widest_mm, 3.0 * p.pool_back_mm)
        shrink = 1.0 - ((u - widest_mm) / reach) ** 2
        half_width = p.pool_half_width_mm * np.sqrt(np.clip(shrink, 0.0, None))
        across = np.exp(-(v / np.maximum(half_width, 1e-3)) ** 2)
        pool = (p.pool_peak * along * across).astype(np.float32)
        # Heat diffusion and optics soften the outline (no kink at the keyhole row).
        sigma_px = POOL_BLUR_MM / self.camera.mm_per_px
        return cv2.GaussianBlur(pool, (0, 0), sigma_px, borderType=cv2.BORDER_REPLICATE)

    # ----------------------------------------------------------------- dynamic
    def render(self, deviation_mm: float, occlusion: Occlusion | None = None,
               weld: Weld | None = None) -> np.ndarray:
        """Render one frame, (H, W) uint8 as delivered, for the true deviation (gap - beam,
        mm)."""
        return self.finish(self.draw(occlusion, weld), deviation_mm)

    def draw(self, occlusion: Occlusion | None = None, weld: Weld | None = None) -> FrameDraws:
        """Every random draw of the next frame, and what follows from them alone.

        Nothing here depends on the deviation: a closed loop draws (and
        ``background``-exposes) frames ahead and finishes each one when the
        head position at its exposure is known. The draws come in the order
        ``render`` always made them, so a seed gives the same frames either way.
        """
        p = self.params
        ridge_flicker = self._ridge_flicker.step()
        ridge_wander = self._ridge_wander.step()
        plume = self._plume(occlusion)
        radius = p.keyhole_radius_mm * max(0.3, 1.0 + p.keyhole_fluct * self._radius.step())
        length = p.tip_length_mm * max(0.2, 1.0 + 0.3 * self._tip_length.step())
        tip_wander = self._tip_wander.step()
        droplets = self._spatter(occlusion)
        noise = random_u16(self._sensor_rng, (self.camera.height_px, self.camera.width_px))
        return FrameDraws(ridge_flicker, ridge_wander, plume, radius, length, tip_wander,
                          droplets, noise, weld=weld)

    def finish(self, d: FrameDraws, deviation_mm: float) -> np.ndarray:
        """The frame of draws ``d`` for the true deviation (mm), (H, W) uint8 as delivered."""
        whole = (0, self.camera.height_px, 0, self.camera.width_px)
        return self.mounting.from_weld(self._expose(self._radiance(d, deviation_mm, whole),
                                                    whole, d))

    def background(self, d: FrameDraws) -> np.ndarray:
        """The frame of draws ``d`` without the ridge and the keyhole, in the weld frame
        (uint8): every pixel the deviation cannot change is final; ``finish_background``
        does the rest."""
        amp, gu, gv = d.plume
        whole = (0, self.camera.height_px, 0, self.camera.width_px)
        radiance = compose(self._pool, self.camera.height_px, gu, gv, np.float32(amp), gu, gv)
        self._add_spatter(radiance, whole, d.droplets)
        return self._expose(radiance, whole, d)

    def prepare(self, occlusion: Occlusion | None = None, weld: Weld | None = None
                ) -> tuple[FrameDraws, np.ndarray]:
        """The next frame's draws (keeping only what ``finish_background`` needs) and its
        background: the work a closed loop does ahead of time."""
        d = self.draw(occlusion, weld)
        base = self.background(d)
        r = self._dynamic_row0
        # A copy, not a view: the rows above are freed.
        return replace(d, noise=d.noise[r:].copy(), noise_row0=r), base

    def finish_background(self, d: FrameDraws, background: np.ndarray, deviation_mm: float
                          ) -> np.ndarray:
        """``finish(d, deviation_mm)`` from its ``background``: only the rectangle the ridge
        and the keyhole reach in this frame is rendered again. Bit-identical to ``finish``:
        outside it the ridge adds exact zeros (its profile underflows beyond
        RIDGE_REACH_SIGMA) and the keyhole's edge is below every pool radiance."""
        rect = self._dynamic_rect(d, deviation_mm)
        r0, r1, c0, c1 = rect
        out = background.copy()
        out[r0:r1, c0:c1] = self._expose(self._radiance(d, deviation_mm, rect), rect, d)
        return self.mounting.from_weld(out)

    def _dynamic_rect(self, d: FrameDraws, deviation_mm: float) -> tuple[int, int, int, int]:
        """(row0, row1, col0, col1) holding every pixel the deviation changes in frame ``d``."""
        cam, p = self.camera, self.params
        mm = cam.mm_per_px
        centre_px = cam.beam_col_px + (deviation_mm + p.ridge_wander_mm * d.ridge_wander) / mm
        half_px = RIDGE_REACH_SIGMA * self._width_mm(d) / 2.3548 / mm + 1.0
        kr0, kr1, kc0, kc1 = self._keyhole_box(d, deviation_mm)
        c0 = max(min(int(math.floor(centre_px - half_px)), kc0), 0)
        c1 = min(max(int(math.ceil(centre_px + half_px)) + 1, kc1), cam.width_px)
        if d.weld is not None and not d.weld.plain:  # a step and a wide bead: every column
            c0, c1 = 0, cam.width_px
        return min(self._ridge_row0, kr0), cam.height_px, c0, max(c1, c0 + 1)

    def _keyhole_box(self, d: FrameDraws, deviation_mm: float) -> tuple[int, int, int, int]:
        """(row0, row1, col0, col1) of the keyhole patch that its cone can brighten: the
        cone's bounding box grown by KEYHOLE_REACH_EDGES blurred edges, inside the patch."""
        cam, p = self.camera, self.params
        mm = cam.mm_per_px
        apex_u = d.keyhole_radius_mm + d.tip_length_mm
        apex_v = self._lean(d) * deviation_mm + p.tip_wander_mm * d.tip_wander
        reach = d.keyhole_radius_mm + KEYHOLE_REACH_EDGES * EDGE_PX * mm
        n = self._patch_px
        r0 = max(cam.beam_row_px + int(math.floor(-reach / mm)), cam.beam_row_px - n, 0)
        r1 = min(cam.beam_row_px + int(math.ceil((apex_u + reach) / mm)) + 1,
                 cam.beam_row_px + n + 1, cam.height_px)
        c0 = max(cam.beam_col_px + int(math.floor((min(apex_v, 0.0) - reach) / mm)),
                 cam.beam_col_px - n, 0)
        c1 = min(cam.beam_col_px + int(math.ceil((max(apex_v, 0.0) + reach) / mm)) + 1,
                 cam.beam_col_px + n + 1, cam.width_px)
        return r0, max(r1, r0), c0, max(c1, c0)

    def _radiance(self, d: FrameDraws, deviation_mm: float, rect: tuple[int, int, int, int]
                  ) -> np.ndarray:
        """Radiance of the rectangle (row0, row1, col0, col1), float32."""
        r0, r1, c0, c1 = rect
        along, across = self._ridge(deviation_mm, d.ridge_flicker, d.ridge_wander, d)
        weld = d.weld
        tack = None
        if weld is not None and weld.tack_in_view:  # the tack bridges the gap: no ridge there
            tack = self._tack_rows(weld)
            along = along * (1.0 - tack)
        amp, gu, gv = d.plume
        radiance = compose(self._pool[r0:r1, c0:c1], self._ridge_row0 - r0, along,
                           across[c0:c1], np.float32(amp), gu[r0:r1], gv[c0:c1])
        if weld is not None and not weld.plain:
            self._add_joint(radiance, rect, deviation_mm, d, tack)
        self._add_keyhole(radiance, rect, deviation_mm, d)
        self._add_spatter(radiance, rect, d.droplets)
        return radiance

    def gap_width_mm(self, weld: Weld | None) -> float:
        """The gap's true width (mm) in a frame of ``weld`` (0 where it is closed)."""
        if weld is None or weld.gap_width_mm is None:
            return self.params.gap_width_mm
        return max(weld.gap_width_mm, 0.0)

    def _width_mm(self, d: FrameDraws) -> float:
        """The gap's width in frame ``d`` (at least 5 um: the ridge's profile stays finite)."""
        w = d.weld
        if w is None or w.gap_width_mm is None:
            return self.params.gap_width_mm
        return max(w.gap_width_mm, 0.005)

    def _narrowing(self, d: FrameDraws) -> float:
        """How much of the ridge's heat and the point's lean a narrower gap keeps (1: the
        nominal width or wider; 0: no gap)."""
        w = d.weld
        if w is None or w.gap_width_mm is None:
            return 1.0
        return min(max(w.gap_width_mm, 0.0) / self.params.gap_width_mm, 1.0)

    def _lean(self, d: FrameDraws) -> float:
        """How far the keyhole's point leans toward the gap in frame ``d``."""
        return self.params.tip_lean * self._narrowing(d)

    def _plate_along(self) -> np.ndarray:
        """How the pool heats the joint along the rows from the keyhole on (1 at the
        keyhole), float32: the ridge's profile without the beam's own heat."""
        p = self.params
        u = self._u_mm[self._ridge_row0:]
        start = 0.5 * p.keyhole_radius_mm
        along = np.exp(-np.maximum(u - start, 0.0) / p.ridge_decay_mm)
        return along * (1.0 / (1.0 + np.exp(-(u - start) / 0.03)))

    def _tack_rows(self, weld: Weld) -> np.ndarray:
        """How much of each row from the keyhole on the tack covers (0-1), float32."""
        u = self._u_mm[self._ridge_row0:]
        a, b = weld.tack_u_mm - 0.5 * TACK_LENGTH_MM, weld.tack_u_mm + 0.5 * TACK_LENGTH_MM
        inside = 1.0 / (1.0 + np.exp(-np.clip((u - a) / JOINT_EDGE_MM, -30, 30)))
        inside *= 1.0 / (1.0 + np.exp(-np.clip((b - u) / JOINT_EDGE_MM, -30, 30)))
        return inside.astype(np.float32)

    def _add_joint(self, radiance: np.ndarray, rect: tuple[int, int, int, int],
                   deviation_mm: float, d: FrameDraws, tack: np.ndarray | None) -> None:
        """The plates' mismatch step and a tack's bead, on the rows from the keyhole on."""
        p, weld = self.params, d.weld
        r0, r1, c0, c1 = rect
        first = max(r0, self._ridge_row0)
        if first >= r1 or weld is None:
            return
        rows = slice(first - self._ridge_row0, r1 - self._ridge_row0)
        along = p.ridge_peak * self._plate_along()[rows]
        v = self._v_mm[c0:c1]
        centre = deviation_mm + p.ridge_wander_mm * d.ridge_wander
        out = radiance[first - r0:r1 - r0]
        if weld.mismatch:
            step = 1.0 / (1.0 + np.exp(-np.clip((v - centre) / JOINT_EDGE_MM, -30, 30)))
            out += (weld.mismatch * along)[:, None] * step[None, :].astype(np.float32)
        if tack is not None:
            sigma = TACK_BEAD_FWHM_MM / 2.3548
            bead = np.exp(-0.5 * ((v - centre - weld.tack_offset_mm) / sigma) ** 2)
            out += (TACK_PEAK * along * tack[rows])[:, None] * bead[None, :].astype(np.float32)

    def _ridge(self, deviation_mm: float, flicker: float, wander: float, d: FrameDraws
               ) -> tuple[np.ndarray, np.ndarray]:
        """The ridge's profiles along (rows from the keyhole on) and across, float32."""
        p = self.params
        sigma = self._width_mm(d) / 2.3548
        heat = p.ridge_peak * math.exp(-0.5 * (deviation_mm / p.ridge_heat_range_mm) ** 2)
        heat *= max(0.0, 1.0 + 0.08 * flicker)
        if d.weld is not None and d.weld.gap_width_mm is not None:
            heat *= self._narrowing(d)  # a narrower gap holds less heat
        r0 = self._ridge_row0
        u = self._u_mm[r0:]
        start = 0.5 * p.keyhole_radius_mm
        along = heat * np.exp(-np.maximum(u - start, 0.0) / p.ridge_decay_mm)
        along *= 1.0 / (1.0 + np.exp(-(u - start) / 0.03))
        # Melt flow and the waviness of the joint edges move the ridge's centre.
        centre_mm = deviation_mm + p.ridge_wander_mm * wander
        across = np.exp(-0.5 * ((self._v_mm - centre_mm) / sigma) ** 2)
        return along, across

    def _plume(self, occlusion: Occlusion | None) -> tuple[float, np.ndarray, np.ndarray]:
        """The plume's amplitude and its profiles along and across (amplitude 0: none)."""
        p = self.params
        amp = p.plume_peak * max(0.0, 1.0 + p.plume_flicker * self._plume_flicker.step())
        centre_v = 0.25 * self._plume_drift.value
        self._plume_drift.step()
        sigma = p.plume_sigma_mm
        centre_u = 0.2
        if occlusion is not None and occlusion.kind == "plume":
            amp, sigma = 1.3, 3.0 * sigma
            centre_u = (self.camera.p1_row_px - self.camera.beam_row_px) * self.camera.mm_per_px
        if amp <= 0.0:
            return 0.0, self._u_mm, self._v_mm
        gu = np.exp(-0.5 * ((self._u_mm - centre_u) / sigma) ** 2)
        gv = np.exp(-0.5 * ((self._v_mm - centre_v) / sigma) ** 2)
        return amp, gu, gv

    def _add_keyhole(self, radiance: np.ndarray, rect: tuple[int, int, int, int],
                     deviation_mm: float, d: FrameDraws) -> None:
        """Saturated keyhole with a sharp front point leaning toward the gap."""
        p, cam = self.params, self.camera
        radius, length = d.keyhole_radius_mm, d.tip_length_mm
        apex_u = radius + length
        apex_v = self._lean(d) * deviation_mm + p.tip_wander_mm * d.tip_wander
        r0, r1, c0, c1 = self._keyhole_box(d, deviation_mm)
        if r0 >= r1 or c0 >= c1:
            return
        u = self._u_mm[r0:r1, None]
        v = self._v_mm[None, c0:c1]
        # Cone from the keyhole centre to the apex, its radius shrinking linearly:
        # the hull of the keyhole disc and its front point.
        length_ca = math.hypot(apex_u, apex_v)
        du, dv = apex_u / length_ca, apex_v / length_ca
        t = np.clip((u * du + v * dv) / length_ca, 0.0, 1.0)
        dist = np.hypot(u - t * apex_u, v - t * apex_v)
        rho = radius * (1.0 - t)
        edge = EDGE_PX * cam.mm_per_px
        inside = 1.0 / (1.0 + np.exp(np.clip((dist - rho) / edge, -30.0, 30.0)))
        patch = radiance[r0 - rect[0]:r1 - rect[0], c0 - rect[2]:c1 - rect[2]]
        np.maximum(patch, KEYHOLE_RADIANCE * inside, out=patch)

    def _spatter(self, occlusion: Occlusion | None) -> list[tuple[int, int, np.ndarray]]:
        """Spatter droplets and streaks: (first row, first column, float32 radiance patch)."""
        p, cam = self.params, self.camera
        rng = self._rng
        rate = p.spatter_rate
        if occlusion is not None and occlusion.kind == "spatter":
            rate *= 40.0
        count = int(rng.poisson(rate))
        if count == 0:
            return []
        mm = cam.mm_per_px
        h, w = cam.height_px, cam.width_px
        dist_px = rng.exponential(SPATTER_RANGE_MM / mm, count) + p.keyhole_radius_mm / mm
        angle = rng.uniform(0.0, 2.0 * math.pi, count)
        streak_px = rng.uniform(0.0, SPATTER_MAX_STREAK_PX, count)
        peak = p.spatter_peak * rng.lognormal(0.0, 0.5, count)
        if occlusion is not None and occlusion.kind == "spatter":  # a shower toward the front
            angle = rng.normal(0.0, 0.35, count)
            dist_px = rng.uniform(0.3, 1.2, count) * (cam.p1_row_px - cam.beam_row_px)
        out = []
        for d, a, s, pk in zip(dist_px, angle, streak_px, peak):
            row0 = cam.beam_row_px + d * math.cos(a)
            col0 = cam.beam_col_px + d * math.sin(a)
            row1 = row0 + s * math.cos(a)
            col1 = col0 + s * math.sin(a)
            rlo = int(max(min(row0, row1) - 3, 0))
            rhi = int(min(max(row0, row1) + 4, h))
            clo = int(max(min(col0, col1) - 3, 0))
            chi = int(min(max(col0, col1) + 4, w))
            if rlo >= rhi or clo >= chi:
                continue
            rr = np.arange(rlo, rhi, dtype=np.float32)[:, None]
            cc = np.arange(clo, chi, dtype=np.float32)[None, :]
            seg2 = max((row1 - row0) ** 2 + (col1 - col0) ** 2, 1e-6)
            t = np.clip(((rr - row0) * (row1 - row0) + (cc - col0) * (col1 - col0)) / seg2, 0, 1)
            d2 = (rr - row0 - t * (row1 - row0)) ** 2 + (cc - col0 - t * (col1 - col0)) ** 2
            # A streak spreads the droplet's light over its length (constant energy).
            out.append((rlo, clo, (pk / (1.0 + 0.15 * s)) * np.exp(-d2 / 1.2)))
        return out

    @staticmethod
    def _add_spatter(radiance: np.ndarray, rect: tuple[int, int, int, int],
                     droplets: list[tuple[int, int, np.ndarray]]) -> None:
        """Add the droplets' patches, as far as they fall inside the rectangle."""
        r0, r1, c0, c1 = rect
        for rlo, clo, patch in droplets:
            top, left = max(r0 - rlo, 0), max(c0 - clo, 0)
            bottom = min(r1 - rlo, patch.shape[0])
            right = min(c1 - clo, patch.shape[1])
            if top >= bottom or left >= right:
                continue
            radiance[rlo + top - r0:rlo + bottom - r0, clo + left - c0:clo + right - c0] += \
                patch[top:bottom, left:right]

    def _expose(self, radiance: np.ndarray, rect: tuple[int, int, int, int], d: FrameDraws
                ) -> np.ndarray:
        """Sensor on the rectangle: fixed-pattern gain/offset, shot + read noise, 8 bits."""
        p = self.params
        r0, r1, c0, c1 = rect
        n0 = d.noise_row0
        return expose(radiance, self._gain[r0:r1, c0:c1], self._offset[r0:r1, c0:c1],
                      NORMAL_LUT32, d.noise[r0 - n0:r1 - n0, c0:c1],
                      np.float32(p.read_noise_dn ** 2), np.float32(p.shot_dn_per_dn),
                      np.float32(4.0 * FULL_SCALE_DN), np.float32(FULL_SCALE_DN))


@dataclass(frozen=True)
class FrameDraws:
    """The random draws of one frame (``IrCameraRenderer.draw``)."""

    ridge_flicker: float
    ridge_wander: float
    plume: tuple[float, np.ndarray, np.ndarray]   # amplitude, profile along, across
    keyhole_radius_mm: float
    tip_length_mm: float
    tip_wander: float
    droplets: list[tuple[int, int, np.ndarray]]   # first row, first column, patch
    noise: np.ndarray                             # (H - noise_row0, W) uint16 noise indices
    noise_row0: int = 0                           # the first row ``noise`` holds
    weld: Weld | None = None                      # the joint in this frame (None: plain)
