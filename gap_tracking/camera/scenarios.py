"""The scenario suite: seam paths, robot path error, occlusions.

A scenario gives, per frame k, the seam's lateral position (mm, in the
nominal path's frame) and the robot's own path error. The true deviation
(gap - beam, mm) is ``seam - (head + robot_error)``; in open loop the head
command is zero, in closed loop it is the servo's position. It may also
give what the joint looks like (``weld_at``): a gap width that changes
along the seam, one plate brighter than the other, tack welds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from gap_tracking.camera.noise import coloured_noise
from gap_tracking.camera.disturbances import Occlusion
from gap_tracking.camera.joint import Weld
from gap_tracking.errors import ScenarioError

# (frame index k, n_frames, frame rate Hz) -> seam mm. A seam in space is one in time
# (the weld's speed): a curve in Hz is the same curve whatever the camera's frame rate;
# the paper's ramp and the scripted events are written per frame.
SeamFn = Callable[[np.ndarray, int, float], np.ndarray]


def eq11_ramp(k: np.ndarray, n: int, rate_hz: float = 1000.0) -> np.ndarray:
    """Paper Eq. 11 over n frames: T = 0.556 / n * k - 0.278 mm."""
    return 0.556 / n * k - 0.278


@dataclass(frozen=True)
class Scenario:
    """A named, documented weld: seam path, robot path error, occlusion bursts, seed."""

    name: str
    n_frames: int
    description: str
    seam: SeamFn
    seed: int
    jitter_mm: float = 0.003           # coloured robot/servo path jitter (std)
    jitter_corner_hz: float = 15.0
    vibration_mm: float = 0.0          # sinusoidal robot vibration amplitude
    vibration_hz: float = 0.0
    occlusions: tuple[tuple[int, int, str], ...] = field(default=())  # (first frame, n, kind)
    gap_width: SeamFn | None = None    # the gap's width per frame, mm (None: the renderer's)
    mismatch: float = 0.0              # extra radiance of one plate (edge mismatch)
    tacks: tuple[tuple[int, float], ...] = field(default=())  # (frame at the keyhole, offset)
    travel_mm_s: float = 40.0          # welding speed: how fast a tack comes toward the beam

    def seam_mm(self, rate_hz: float) -> np.ndarray:
        """Seam lateral position per frame, (n_frames,) mm, for a camera at ``rate_hz``."""
        return self.seam(np.arange(self.n_frames, dtype=float), self.n_frames, rate_hz)

    def robot_error_mm(self, rate_hz: float, seed: int) -> np.ndarray:
        """Robot path error per frame, (n_frames,) mm: coloured jitter plus vibration."""
        rng = np.random.default_rng([seed, 0x70B07])
        t_s = np.arange(self.n_frames) / rate_hz
        err = coloured_noise(rng, self.n_frames, self.jitter_mm, self.jitter_corner_hz, rate_hz)
        if self.vibration_mm > 0.0:
            phase = rng.uniform(0.0, 2.0 * math.pi)
            err = err + self.vibration_mm * np.sin(2.0 * math.pi * self.vibration_hz * t_s + phase)
        return err

    def weld_at(self, k: int, rate_hz: float) -> Weld | None:
        """What the joint looks like at frame k (None: a plain gap of the renderer's
        width). A tack is in view while its centre is less than 1.5 mm ahead of the
        keyhole and not yet 0.8 mm behind it."""
        if self.gap_width is None and not self.mismatch and not self.tacks:
            return None
        width = None
        if self.gap_width is not None:
            width = float(self.gap_width(np.array([float(k)]), self.n_frames, rate_hz)[0])
        tack_u, offset = math.nan, 0.0
        travel = self.travel_mm_s / rate_hz
        for at, off in self.tacks:
            u = (at - k) * travel
            if -0.8 < u < 1.5:
                tack_u, offset = u, off
        return Weld(width, self.mismatch, tack_u, offset)

    def occlusion_at(self, k: int) -> Occlusion | None:
        """The occlusion hiding frame k, if any."""
        for first, count, kind in self.occlusions:
            if first <= k < first + count:
                return Occlusion(kind)
        return None


def _sine(amplitude_mm: float, freq_hz: float) -> SeamFn:
    return lambda k, n, rate_hz: amplitude_mm * np.sin(2.0 * math.pi * freq_hz * k / rate_hz)


def _step(height_mm: float, at_frame: int) -> SeamFn:
    return lambda k, n, rate_hz: np.where(k >= at_frame, height_mm, 0.0)


def _narrowing(k: np.ndarray, n: int, rate_hz: float = 1000.0) -> np.ndarray:
    """A gap of 0.15 mm closing to nothing over frames 500-1000, closed until 1300,
    opening to 0.10 mm by 1600."""
    return np.interp(k, [0, 500, 1000, 1300, 1600, n], [0.15, 0.15, 0.0, 0.0, 0.10, 0.10])


SCENARIOS: dict[str, Scenario] = {s.name: s for s in (
    Scenario("paper_ramp", 1000,
             "Paper Eq. 11: an oblique line across the gap, -0.278 -> +0.278 mm in 1000 frames. "
             "Reproduces Tables 2-3 (frames 1-500 train, 501-1000 validate).",
             eq11_ramp, seed=11),
    Scenario("sine", 3000,
             "Curved seam: 0.3 mm amplitude at 1.5 Hz for 3000 frames (3 s at 1 kHz; lag "
             "versus noise).",
             _sine(0.3, 1.5), seed=21),
    Scenario("step", 2000,
             "0.15 mm step at 0.8 s (a tack or a fixture misalignment): transient response.",
             _step(0.15, 800), seed=31),
    Scenario("vibration", 2000,
             "Eq. 11 ramp over 2000 frames plus 25 Hz, 0.02 mm robot vibration "
             "(coloured system noise).",
             eq11_ramp, seed=41, vibration_mm=0.02, vibration_hz=25.0),
    Scenario("dropout", 2000,
             "The sine seam with three 20-frame bursts in which the plume or a spatter "
             "shower hides the gap (missing measurements).",
             _sine(0.3, 1.5), seed=51,
             occlusions=((500, 20, "plume"), (1100, 20, "spatter"), (1600, 20, "plume"))),
    Scenario("tacks", 2000,
             "The sine seam across three tack welds (beads 0.45 mm wide, off the gap's centre "
             "by +0.10, -0.08, +0.12 mm) that bridge the gap as they pass the rows ahead.",
             _sine(0.3, 1.5), seed=61, tacks=((400, 0.10), (900, -0.08), (1400, 0.12))),
    Scenario("mismatch", 2000,
             "The sine seam between plates of unequal brightness (edge mismatch: the plate on "
             "one side radiates 0.15 more near the pool, 30 % of the ridge's peak).",
             _sine(0.3, 1.5), seed=71, mismatch=0.15),
    Scenario("narrowing", 2000,
             "The Eq. 11 ramp while the gap closes from 0.15 mm to nothing (frames 500-1000), "
             "stays closed to 1300 and opens to 0.10 mm by 1600: no gap, nothing to track.",
             eq11_ramp, seed=81, gap_width=_narrowing),
)}


def get_scenario(name: str) -> Scenario:
    """The scenario called ``name``; ScenarioError naming the choices otherwise."""
    try:
        return SCENARIOS[name]
    except KeyError:
        raise ScenarioError(f"unknown scenario {name!r} (choose from "
                            f"{', '.join(sorted(SCENARIOS))})") from None
