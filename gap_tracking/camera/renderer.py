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
* Disturbances (``disturbances``): spatter droplets and streaks, vapour
  plume haze with flicker; and the sensor's: shot and read noise,
  fixed-pattern gain and offset noise, 8-bit saturation.
* The joint itself (``joint.Weld``, per frame, from the scenario): a gap
  width that changes along the seam (a narrower gap holds less heat, and
  the point leans less: at zero width there is neither ridge nor lean); one
  plate brighter than the other (edge mismatch); tack welds (``joint``).

All draws come from generators seeded by the caller; the fixed pattern comes
from ``camera_seed`` (it belongs to the camera, not to the weld).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import cv2
import numpy as np

from gap_tracking.camera.disturbances import (Occlusion, add_spatter, draw_spatter,
                                              plume_profiles)
from gap_tracking.camera.joint import Joint, Weld, drawn_width_mm, narrowing, true_width_mm
from gap_tracking.camera.kernels import compose, expose
from gap_tracking.camera.mounting import Mounting
from gap_tracking.camera.noise import Ar1
from gap_tracking.config import CameraGeometry, RendererParams
from gap_tracking.fastrandom import NORMAL_LUT32, random_u16

FULL_SCALE_DN = 255.0
KEYHOLE_RADIANCE = 3.0       # far above full scale: the keyhole always saturates
EDGE_PX = 0.8                # width of the keyhole's blurred edge (optics), pixels
RIDGE_WANDER_CORR_FRAMES = 1.0  # edge waviness: the weld advances 0.04 mm a frame
POOL_BLUR_MM = 0.05           # heat diffusion + optics blur of the pool outline
# A closed-loop frame renders again only where the deviation changes a pixel:
RIDGE_REACH_SIGMA = 15.0  # the ridge's float32 profile is exactly 0 beyond ~14.4 sigma
KEYHOLE_REACH_EDGES = 16  # beyond 16 blurred edges the keyhole adds < 1e-6 of full scale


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
        self._pool = static_pool(camera, params, self._u_mm, self._v_mm)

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
        self._joint = Joint(self._u_mm[self._ridge_row0:], self._v_mm, self._ridge_row0, params)

    # ------------------------------------------------------------------ static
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
        droplets = draw_spatter(self._rng, self.params, self.camera, occlusion)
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
        add_spatter(radiance, whole, d.droplets)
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
        half_px = RIDGE_REACH_SIGMA * drawn_width_mm(d.weld, p.gap_width_mm) / 2.3548 / mm + 1.0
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

    def _plume(self, occlusion: Occlusion | None) -> tuple[float, np.ndarray, np.ndarray]:
        """The plume's amplitude and its profiles along and across (amplitude 0: none)."""
        flicker = self._plume_flicker.step()
        drift = self._plume_drift.value
        self._plume_drift.step()
        return plume_profiles(self.params, self.camera, self._u_mm, self._v_mm, flicker, drift,
                              occlusion)

    def _radiance(self, d: FrameDraws, deviation_mm: float, rect: tuple[int, int, int, int]
                  ) -> np.ndarray:
        """Radiance of the rectangle (row0, row1, col0, col1), float32."""
        r0, r1, c0, c1 = rect
        along, across = self._ridge(deviation_mm, d.ridge_flicker, d.ridge_wander, d)
        weld = d.weld
        tack = None
        if weld is not None and weld.tack_in_view:  # the tack bridges the gap: no ridge there
            tack = self._joint.tack_rows(weld)
            along = along * (1.0 - tack)
        amp, gu, gv = d.plume
        radiance = compose(self._pool[r0:r1, c0:c1], self._ridge_row0 - r0, along,
                           across[c0:c1], np.float32(amp), gu[r0:r1], gv[c0:c1])
        if weld is not None and not weld.plain:
            centre_mm = deviation_mm + self.params.ridge_wander_mm * d.ridge_wander
            self._joint.add(radiance, rect, centre_mm, weld, tack)
        self._add_keyhole(radiance, rect, deviation_mm, d)
        add_spatter(radiance, rect, d.droplets)
        return radiance

    def gap_width_mm(self, weld: Weld | None) -> float:
        """The gap's true width (mm) in a frame of ``weld`` (0 where it is closed)."""
        return true_width_mm(weld, self.params.gap_width_mm)

    def _lean(self, d: FrameDraws) -> float:
        """How far the keyhole's point leans toward the gap in frame ``d``."""
        return self.params.tip_lean * narrowing(d.weld, self.params.gap_width_mm)

    def _ridge(self, deviation_mm: float, flicker: float, wander: float, d: FrameDraws
               ) -> tuple[np.ndarray, np.ndarray]:
        """The ridge's profiles along (rows from the keyhole on) and across, float32."""
        p = self.params
        sigma = drawn_width_mm(d.weld, p.gap_width_mm) / 2.3548
        heat = p.ridge_peak * math.exp(-0.5 * (deviation_mm / p.ridge_heat_range_mm) ** 2)
        heat *= max(0.0, 1.0 + 0.08 * flicker)
        heat *= narrowing(d.weld, p.gap_width_mm)  # a narrower gap holds less heat
        r0 = self._ridge_row0
        u = self._u_mm[r0:]
        start = 0.5 * p.keyhole_radius_mm
        along = heat * np.exp(-np.maximum(u - start, 0.0) / p.ridge_decay_mm)
        along *= 1.0 / (1.0 + np.exp(-(u - start) / 0.03))
        # Melt flow and the waviness of the joint edges move the ridge's centre.
        centre_mm = deviation_mm + p.ridge_wander_mm * wander
        across = np.exp(-0.5 * ((self._v_mm - centre_mm) / sigma) ** 2)
        return along, across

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


def static_pool(camera: CameraGeometry, p: RendererParams, u_mm: np.ndarray,
                v_mm: np.ndarray) -> np.ndarray:
    """Teardrop pool radiance, (H, W) float32, for rows at ``u_mm`` ahead of the beam and
    columns at ``v_mm`` across: bright and short ahead, long and dim behind."""
    u = u_mm[:, None]
    v = v_mm[None, :]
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
    sigma_px = POOL_BLUR_MM / camera.mm_per_px
    return cv2.GaussianBlur(pool, (0, 0), sigma_px, borderType=cv2.BORDER_REPLICATE)
