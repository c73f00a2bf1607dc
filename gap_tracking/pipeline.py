"""The offline pipeline: measurement -> PF -> BP frame by frame, as the nodes run it.

Same core objects as the nodes (``GapMeasurer``, ``GapEstimator``), so the
offline result and a lock-step replay through the graph cannot drift apart.
The run bag also carries the offsets the command law (``OffsetController``)
sets from the estimates with the head held where it was when the frames were
recorded (path position = estimate): what the tracker would have asked of
the robot.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Iterable, Iterator, Sequence

import numpy as np
from tqdm import tqdm

from gap_tracking import topics, wire
from gap_tracking.bagio import BagWriter
from gap_tracking.camera.frame import Frame
from gap_tracking.camera.replay import iter_bag_frames, open_image_bag
from gap_tracking.command.controller import OffsetController
from gap_tracking.config import Config
from gap_tracking.estimation.bp_training import TrainSettings, train_compensator
from gap_tracking.estimation.compensator import BpCompensator, FeatureTracker, slow_innovation_rms
from gap_tracking.estimation.estimator import Estimate, GapEstimator
from gap_tracking.measurement import MEASUREMENTS
from gap_tracking.measurement.frames import to_mono8
from gap_tracking.measurement.reference import measure_reference
from gap_tracking.measurement.robust import GapMeasurer, Measurement
from gap_tracking.seam_path import SeamPath
from gap_tracking.units import MM
from gap_tracking.warm_up import warm_estimator, warm_measurer


@dataclass(frozen=True)
class TrackedFrame:
    """A frame's measurement and estimates."""

    frame: Frame
    measurement: Measurement
    reference_mm: float
    estimate: Estimate


def reference_measurement(frame: np.ndarray, config: Config) -> Measurement:
    """The paper's measurement of one frame as a ``Measurement`` (integer pixels; no
    variance, no SNR), for running the chain on it."""
    cam = config.camera
    r = measure_reference(to_mono8(frame, cam.bit_depth), cam, config.reference)
    found = math.isfinite(r.deviation_mm)
    return Measurement(r.deviation_mm, math.nan, cam.col_to_deviation_mm(r.p1_col),
                       cam.col_to_deviation_mm(r.p2_col), math.nan,
                       "" if found else "no keyhole at the beam (reference method)",
                       r.p1_col, math.nan, r.p2_col)


class FrameTracker:
    """Measurement + estimation of one stream of frames (open loop: head at 0).

    ``measurement`` names what the filter is fed: ``robust`` (the production
    measurement, as the nodes run) or ``reference`` (the paper's method: its
    noise, to compare filters at the paper's input). ``reference`` True also
    computes the paper's measurement beside a robust one, for the record.
    """

    def __init__(self, config: Config, compensator: BpCompensator | None,
                 reference: bool = False, measurement: str = "robust") -> None:
        if measurement not in MEASUREMENTS:
            raise ValueError(f"measurement must be one of {MEASUREMENTS}, got {measurement!r}")
        self.config = config
        self.measurer = GapMeasurer(config.camera, config.measurement)
        self.estimator = GapEstimator(config.filter, config.camera.period_s, compensator,
                                      config.compensator)
        self.reference = reference
        self.measurement = measurement

    def track(self, frames: Iterable[Frame]) -> Iterator[TrackedFrame]:
        """Measure and filter each frame in turn."""
        for f in frames:
            if self.measurement == "reference":
                m = reference_measurement(f.image, self.config)
                ref = m.deviation_mm
            else:
                m = self.measurer.measure(f.image)
                ref = reference_measurement(f.image, self.config).deviation_mm \
                    if self.reference else math.nan
            # Through metres and back, exactly the value the estimator node receives.
            wire_m = m.deviation_mm * MM
            yield TrackedFrame(f, m, ref, self.estimator.update(f.stamp_ns, wire_m / MM))


def _frame_count(bag: str | Path) -> int:
    with open_image_bag(bag) as reader:
        return reader.count(topics.IMAGE)


def run_offline(bag: str | Path, out: str | Path, config: Config,
                compensator: BpCompensator | None, progress: bool = True,
                reference: bool = True, measurement: str = "robust",
                results_only: bool = False) -> dict[str, float]:
    """Run the pipeline over ``bag`` and record its topics to the MCAP bag ``out``;
    ``measurement`` (``FrameTracker``) is what /gap/measurement carries and the filter
    is fed. ``results_only``: what the tracker publishes (measurement, width, estimates,
    command) and the bag's truth, without the paper's reference measurement beside
    every frame nor the Kalman baseline (together they cost more than the chain)."""
    if results_only:
        reference = False
        config = replace(config, filter=replace(config.filter, run_kf=False))
    total = _frame_count(bag)
    types, width_truth = _run_topics(bag, config.filter.run_kf, reference)
    tracker = FrameTracker(config, compensator, reference=reference, measurement=measurement)
    command = OffsetController(config.command)
    frames = iter_bag_frames(bag, config.camera)
    n = invalid = 0
    first_ns = None
    warming = time.perf_counter()  # the kernels loaded before the clock, as a node does
    warm_measurer(GapMeasurer(config.camera, config.measurement), config.camera)
    warm_estimator(config.filter, config.camera.period_s, compensator, config.compensator)
    started = time.perf_counter()
    with BagWriter(out, types) as writer:
        for t in tqdm(tracker.track(frames), total=total, unit="frame", desc="offline",
                      disable=not progress, file=sys.stderr):
            first_ns = t.frame.stamp_ns if first_ns is None else first_ns
            _write_frame(writer, t, command, config, reference)
            n += 1
            invalid += not t.measurement.valid
        if width_truth:  # the gap's true width, as the image bag has it
            with open_image_bag(bag) as reader:
                for m in reader.messages([topics.GROUND_TRUTH_WIDTH]):
                    writer.write(topics.GROUND_TRUTH_WIDTH, m.log_time_ns, m.raw)
    elapsed = time.perf_counter() - started
    found = tracker.estimator.vibration
    return {"frames": n, "invalid_measurements": invalid, "seconds": elapsed,
            "warm_up_seconds": started - warming,
            "frames_per_s": n / elapsed if elapsed > 0 else math.inf,
            "vibration_hz": found.hz if found else math.nan,
            "vibration_amplitude_mm": found.amplitude_mm if found else math.nan,
            "vibration_found_s": (tracker.estimator.vibration_found_ns - first_ns) * 1e-9
            if found and first_ns is not None else math.nan}


def _run_topics(bag: str | Path, run_kf: bool, reference: bool
                ) -> tuple[dict[str, str], bool]:
    """The run bag's topics and types, and whether the image bag has the gap's true width
    (copied over)."""
    types = {t: topics.TYPES[t] for t in (topics.MEASUREMENT, topics.GAP_WIDTH,
                                          topics.ESTIMATE_PF, topics.ESTIMATE,
                                          topics.GROUND_TRUTH, topics.CMD_OFFSET)}
    with open_image_bag(bag) as reader:
        width_truth = reader.topics.get(topics.GROUND_TRUTH_WIDTH) == topics.POINT_TYPE
    if width_truth:
        types[topics.GROUND_TRUTH_WIDTH] = topics.POINT_TYPE
    if run_kf:
        types[topics.ESTIMATE_KF] = topics.POSE_COV_TYPE
    if reference:
        types[topics.MEASUREMENT_REFERENCE] = topics.POINT_TYPE
    return types, width_truth


def _write_frame(writer: BagWriter, t: TrackedFrame, command: OffsetController, config: Config,
                 reference: bool) -> None:
    """One frame's results into the run bag, as the nodes publish them (SI): measurement,
    width, estimates, the command of the path position, the truth."""
    s, e = t.frame.stamp_ns, t.estimate
    frame_id = config.frames.seam  # deviation, estimate and truth: y across the seam
    point, pose = wire.point_stamped, wire.pose_with_covariance_stamped
    writer.write(topics.MEASUREMENT, s, point(s, frame_id, t.measurement.deviation_mm * MM))
    writer.write(topics.GAP_WIDTH, s, point(s, frame_id, t.measurement.width_mm * MM))
    writer.write(topics.ESTIMATE_PF, s, pose(s, frame_id, e.pf_mm * MM, e.pf_var_mm2 * MM * MM))
    writer.write(topics.ESTIMATE, s,
                 pose(s, frame_id, e.estimate_mm * MM, e.estimate_var_mm2 * MM * MM))
    if config.filter.run_kf:
        writer.write(topics.ESTIMATE_KF, s,
                     pose(s, frame_id, e.kf_mm * MM, e.kf_var_mm2 * MM * MM))
    if reference:
        writer.write(topics.MEASUREMENT_REFERENCE, s, point(s, frame_id, t.reference_mm * MM))
    # As offset_command reads /gap/path_position off the wire (m), so the commands equal a
    # lock-step run's bit for bit.
    cmd = command.update_path(e.path_mm * MM / MM, s)
    writer.write(topics.CMD_OFFSET, s, point(s, config.command.command_frame_id,
                                             cmd.offset_mm * MM))
    if math.isfinite(t.frame.truth_m):
        writer.write(topics.GROUND_TRUTH, s, point(s, frame_id, t.frame.truth_m))


GATE_WINDOW_FRAMES = 32  # the innovation gate's window (SlowInnovation)


@dataclass(frozen=True)
class TrainingSet:
    """What the compensator learns from: the features' names, their rows (M, p), the
    targets truth - PF (M,) mm, and every frame's innovation (mm, NaN: no measurement)
    of each bag with the frames the rows come from (1-based, inclusive; None: all)."""

    features: list[str]
    x: np.ndarray
    y_mm: np.ndarray
    innovations: list[list[float]]
    first: int | None = None
    last: int | None = None

    def train(self, settings: TrainSettings = TrainSettings(),
              record: dict[str, Any] | None = None,
              gate_window: int = GATE_WINDOW_FRAMES) -> BpCompensator:
        """``train_compensator`` on the rows, the weights carrying the innovation gate's
        reference: the slow innovation RMS over the same frames."""
        comp = train_compensator(self.x, self.y_mm, self.features, settings, record)
        comp.innovation_reference_mm = slow_innovation_rms(self.innovations, gate_window,
                                                           self.first, self.last)
        comp.gate_window_frames = gate_window
        return comp


def training_rows(bags: Sequence[str | Path], config: Config, features: Sequence[str],
                  first: int | None = None, last: int | None = None,
                  measurement: str = "robust", seam: SeamPath | None = None) -> TrainingSet:
    """The training set of bags with ground truth (or, ``seam`` given, of bags whose
    truth is that seam path: ``SeamPath.deviation_mm``), the filter fed ``measurement``
    (``FrameTracker``).

    ``first``/``last`` (1-based, inclusive) select frames of every bag; the PF
    still runs from each bag's first frame, exactly as at run time.
    """
    xs, ys, innovations = [], [], []
    for bag in bags:
        tracker = FrameTracker(config, None, measurement=measurement)
        feats = FeatureTracker(features)
        innovations.append([])
        truth = seam.deviation_mm(bag) if seam is not None else None
        for t in tracker.track(iter_bag_frames(bag, config.camera)):
            x = feats(t.estimate.view)
            innovations[-1].append(t.estimate.view.measured_mm - t.estimate.view.pf_prior_mm)
            k = t.frame.index + 1
            true_mm = t.frame.truth_mm if truth is None \
                else truth.get(t.frame.stamp_ns, math.nan)
            if (first is None or k >= first) and (last is None or k <= last) \
                    and math.isfinite(true_mm):
                xs.append(x)
                ys.append(true_mm - t.estimate.pf_mm)
    return TrainingSet(list(features), np.array(xs).reshape(len(xs), len(features)),
                       np.array(ys), innovations, first, last)
