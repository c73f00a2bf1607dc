"""The closed loop without ROS: render from seam - head, measure, estimate, command, servo.

The same cores the graph runs in closed-loop mode, stepped frame by frame in
one process on one clock (frame k is exposed at k / frame rate): quick to
test control laws, deterministic from the seeds. ``LoopTiming`` adds what a
cell adds between the cores:

* ``latency_frames``: a frame's command leaves this many frame periods after
  its exposure (camera read-out, transport, processing);
* ``feedback_rate_hz`` / ``feedback_delay_s``: the robot reports its
  position at its own rate, and each report arrives late.

The estimator and the command law see the head only through that feedback
(``HeadHistory.at(frame stamp)``), as the nodes do; the camera sees the
true head position at the exposure, as a camera riding on the head does
(``camera.world.WeldWorld``: the same world the graph's camera node renders).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Iterator

import numpy as np

from gap_tracking.camera.scenarios import Scenario
from gap_tracking.camera.synth import frame_stamp_ns
from gap_tracking.camera.world import WeldWorld
from gap_tracking.command.controller import OffsetController
from gap_tracking.config import Config
from gap_tracking.estimation.compensator import BpCompensator
from gap_tracking.estimation.estimator import GapEstimator
from gap_tracking.evaluation import closed_loop_figures
from gap_tracking.measurement.robust import GapMeasurer
from gap_tracking.servo.feedback import HeadHistory
from gap_tracking.servo.model import ServoAxis


@dataclass(frozen=True)
class LoopTiming:
    """Delays between the cores: frames of latency, the robot feedback's rate and delay."""

    latency_frames: int = 0
    feedback_rate_hz: float = 1000.0
    feedback_delay_s: float = 0.0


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
                    seed: int | None = None, timing: LoopTiming = LoopTiming()
                    ) -> Iterator[LoopFrame]:
    """Run ``scenario`` in closed loop; yields every frame once its command has left."""
    cam = config.camera
    rate = cam.frame_rate_hz
    world = WeldWorld(scenario, cam, config.renderer, seed)
    measurer = GapMeasurer(cam, config.measurement)
    estimator = GapEstimator(config.filter, cam.period_s, compensator, config.compensator)
    controller = OffsetController(config.command)
    servo = ServoAxis(config.servo)
    history = HeadHistory()
    use_offset = config.servo.input == "offset"
    feedback_ns = int(round(1e9 / timing.feedback_rate_hz))
    delay_ns = int(round(timing.feedback_delay_s * 1e9))
    next_sample_ns = frame_stamp_ns(0, rate)
    in_flight: deque[tuple[int, int, float]] = deque()   # (arrival, stamp, head)
    pipeline: deque[tuple[int, int, float, float]] = deque()  # (k, stamp, truth, measured)
    heads: dict[int, float] = {}
    n = scenario.n_frames
    for k in range(n + timing.latency_frames):
        now_ns = frame_stamp_ns(k, rate)
        now_s = now_ns * 1e-9
        head = servo.step(now_s)
        while next_sample_ns <= now_ns:  # the robot reports (at frame resolution)
            in_flight.append((next_sample_ns + delay_ns, next_sample_ns, head))
            next_sample_ns += feedback_ns
        while in_flight and in_flight[0][0] <= now_ns:
            _, s, x = in_flight.popleft()
            history.add(s, x)
        if k < n:
            truth = world.truth_mm(k, head)
            heads[k] = head
            m = measurer.measure(world.frame(k, truth))
            pipeline.append((k, now_ns, truth, m.deviation_mm))
        if len(pipeline) <= timing.latency_frames and k < n:
            continue
        j, stamp, truth_j, measured = pipeline.popleft()
        seen = history.at(stamp).position_mm
        seen = 0.0 if seen is None else seen
        e = estimator.update(stamp, measured, seen)
        # As the graph's closed loop: steer by the estimator's path-frame position.
        cmd = controller.update_path(e.path_mm, stamp, (now_ns - stamp) * 1e-9)
        if use_offset:
            servo.command_offset(now_s, cmd.offset_mm)
        else:
            servo.command_velocity(now_s, cmd.velocity_mm_s)
        yield LoopFrame(j, stamp, float(world.seam[j]), heads.pop(j), truth_j, measured,
                        e.estimate_mm, cmd.velocity_mm_s, cmd.offset_mm)


def beam_on_gap(frames: list[LoopFrame], rate_hz: float) -> tuple[float, float]:
    """(fraction of frames with the beam on the gap, max |true deviation| mm), from the
    evaluation's settle time on (``evaluation.closed_loop_figures``)."""
    figures = closed_loop_figures(np.array([f.truth_mm for f in frames]),
                                  np.arange(len(frames)) / rate_hz)
    return figures["beam_on_gap_fraction"], figures["max_abs_deviation_mm"]
