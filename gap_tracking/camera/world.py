"""The simulated weld a closed loop films: where the gap is, and the frame the camera sees.

A scenario gives the seam's lateral position and the robot's path error at
every frame; the camera rides on the head, so the true deviation (gap -
beam, mm) at frame k's exposure is

    truth(k) = seam(k) - head(exposure of k) - robot_error(k)

and the frame is rendered for it. ``WeldWorld`` holds that formula and the
renderer for both closed loops: the one stepped in one process
(``gap_tracking.closed_loop``) and the one the ``weld_sim`` node runs against
the graph. The graph's renders each frame's background ahead of time
(``render_ahead``: everything the deviation cannot change), so once the head's
position at an exposure is known only the rows the ridge and the keyhole
reach are left; the pixels are the same either way, from the same seed.
"""

from __future__ import annotations

import time

import numpy as np

from gap_tracking.camera.renderer import FrameDraws, IrCameraRenderer
from gap_tracking.camera.scenarios import Scenario
from gap_tracking.config import CameraGeometry, RendererParams

WARM_UP_FRAMES = 20  # frames rendered and thrown away so the pixel kernels are compiled


class WeldWorld:
    """A scenario's seam and robot error, and the camera's renderer, from one seed."""

    def __init__(self, scenario: Scenario, camera: CameraGeometry, params: RendererParams,
                 seed: int | None = None) -> None:
        self.scenario = scenario
        self.seed = scenario.seed if seed is None or seed < 0 else seed
        self.camera = camera
        self.params = params
        rate = camera.frame_rate_hz
        self.seam = scenario.seam_mm(rate)
        self.robot = scenario.robot_error_mm(rate, self.seed)
        self.renderer = IrCameraRenderer(camera, params, self.seed)
        self._ahead: list[tuple[FrameDraws, np.ndarray] | None] | None = None

    @property
    def n_frames(self) -> int:
        """Frames in the scenario."""
        return self.scenario.n_frames

    def truth_mm(self, k: int, head_mm: float) -> float:
        """The true deviation (gap - beam, mm) at frame k, the head at ``head_mm``."""
        return float(self.seam[k] - head_mm - self.robot[k])

    def render_ahead(self) -> float:
        """Compile the pixel kernels, then render every frame's background (what the
        deviation cannot change); the seconds it took. After it ``frame`` finishes each
        frame from its background."""
        warm = IrCameraRenderer(self.camera, self.params, self.seed)
        for _ in range(WARM_UP_FRAMES):
            draws, base = warm.prepare()
            warm.finish_background(draws, base, 0.0)
        t0 = time.monotonic()
        rate, scenario = self.camera.frame_rate_hz, self.scenario
        self._ahead = [self.renderer.prepare(scenario.occlusion_at(k), scenario.weld_at(k, rate))
                       for k in range(scenario.n_frames)]
        return time.monotonic() - t0

    def frame(self, k: int, truth_mm: float) -> np.ndarray:
        """Frame k as delivered ((H, W) uint8) for the true deviation ``truth_mm``. Frames
        come in order, each once (the renderer's draws follow the frames)."""
        if self._ahead is None:
            rate = self.camera.frame_rate_hz
            return self.renderer.render(truth_mm, self.scenario.occlusion_at(k),
                                        self.scenario.weld_at(k, rate))
        ahead = self._ahead[k]
        assert ahead is not None, f"frame {k} was rendered or dropped already"
        self._ahead[k] = None  # freed as it is used
        return self.renderer.finish_background(ahead[0], ahead[1], truth_mm)

    def skip(self, k: int) -> None:
        """Frame k is never delivered (the camera's buffer dropped it): free its background."""
        if self._ahead is not None:
            self._ahead[k] = None
