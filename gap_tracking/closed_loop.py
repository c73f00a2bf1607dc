"""The closed loop without ROS: render from seam - head, measure, estimate, command, servo.

The same cores the graph runs in closed-loop mode, stepped frame by frame in
one process: quick to test control laws, deterministic from the seeds. The
graph version (``gap-tracking launch --mode closed-loop``) adds the real
transport and timing between processes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator

import numpy as np

from gap_tracking.camera.renderer import IrCameraRenderer
from gap_tracking.camera.scenarios import Scenario
from gap_tracking.camera.synth import frame_stamp_ns
from gap_tracking.command.controller import OffsetController
from gap_tracking.config import Config
from gap_tracking.estimation.compensator import BpCompensator
from gap_tracking.estimation.estimator import GapEstimator
from gap_tracking.measurement.robust import GapMeasurer
from gap_tracking.servo.model import ServoAxis


@dataclass(frozen=True)
class LoopFrame:
    """One closed-loop frame (mm, mm/s)."""

    index: int
    stamp_ns: int
    seam_mm: float
    head_mm: float
    truth_mm: float        # seam - (head + robot error): where the gap really is
    measured_mm: float
    estimate_mm: float
    velocity_mm_s: float
    offset_mm: float


def run_closed_loop(scenario: Scenario, config: Config, compensator: BpCompensator | None,
                    seed: int | None = None) -> Iterator[LoopFrame]:
    """Run ``scenario`` in closed loop; yields every frame."""
    seed = scenario.seed if seed is None else seed
    cam = config.camera
    rate = cam.frame_rate_hz
    renderer = IrCameraRenderer(cam, config.renderer, seed)
    measurer = GapMeasurer(cam, config.measurement)
    estimator = GapEstimator(config.filter, cam.period_s, compensator)
    controller = OffsetController(config.command)
    servo = ServoAxis(config.servo)
    seam = scenario.seam_mm(rate)
    robot = scenario.robot_error_mm(rate, seed)
    use_offset = config.servo.input == "offset"
    for k in range(scenario.n_frames):
        t_s = k / rate
        head = servo.step(t_s)
        truth = float(seam[k] - head - robot[k])
        image = renderer.render(truth, scenario.occlusion_at(k))
        m = measurer.measure(image)
        stamp = frame_stamp_ns(k, rate)
        e = estimator.update(stamp, m.deviation_mm, head)
        cmd = controller.update(e.estimate_mm, t_s, head)
        if use_offset:
            servo.command_offset(t_s, cmd.offset_mm)
        else:
            servo.command_velocity(t_s, cmd.velocity_mm_s)
        yield LoopFrame(k, stamp, float(seam[k]), head, truth, m.deviation_mm, e.estimate_mm,
                        cmd.velocity_mm_s, cmd.offset_mm)


def beam_on_gap(frames: list[LoopFrame], rate_hz: float, settle_s: float = 0.1,
                half_gap_mm: float = 0.05) -> tuple[float, float]:
    """(fraction of frames after ``settle_s`` with |truth| <= half_gap_mm, max |truth|)."""
    dev = np.array([f.truth_mm for f in frames[int(settle_s * rate_hz):]])
    return float(np.mean(np.abs(dev) <= half_gap_mm)), float(np.max(np.abs(dev)))
