"""Every code path once before the first frame: the compiled kernels load (or compile)
on first use, tens of ms each, which no frame of a run should pay. The nodes call these
while they start; ``offline`` before its clock starts."""

from __future__ import annotations

import math

import numpy as np

from gap_tracking import wire
from gap_tracking.camera.renderer import IrCameraRenderer
from gap_tracking.config import CameraGeometry, CompensatorParams, FilterParams, RendererParams
from gap_tracking.estimation.compensator import BpCompensator
from gap_tracking.estimation.estimator import GapEstimator
from gap_tracking.measurement.frames import image_to_array
from gap_tracking.measurement.robust import GapMeasurer


def warm_measurer(measurer: GapMeasurer, camera: CameraGeometry) -> None:
    """Run every code path of the measurement once before the first frame.

    The compiled kernels load (or compile) on first use, tens of ms each, and
    once more for each kind of array they meet: a frame read in place from a
    message is a read-only array, another kind than a rendered one. So frames
    of the synthetic camera (valid gaps, both sides) and a dark one go through
    the node's own path, as messages, in each gray encoding the camera's bit
    depth allows (mono16 scaled to it).
    """
    renderer = IrCameraRenderer(camera, RendererParams(), seed=0)
    frames = [renderer.render(d) for d in (0.0, 0.1, -0.1, 0.3)]
    frames.append(np.zeros((camera.height_px, camera.width_px), np.uint8))
    bits = camera.bit_depth or 16
    for frame in frames:
        encodings = [("mono16", frame.astype(np.uint16) << (bits - 8))]
        if camera.bit_depth <= 8:
            encodings.append(("mono8", frame))
        for encoding, pixels in encodings:
            raw = wire.image(0, camera.frame_id, encoding, pixels)
            measurer.measure(image_to_array(wire.read_image(raw), camera))
    measurer.reset()  # the warm-up frames are no weld's


def warm_estimator(params: FilterParams, period_s: float, compensator: BpCompensator | None,
                   comp_params: CompensatorParams | None) -> None:
    """A throwaway estimator through tracking, a jump, frames without a measurement, a
    track loss and its recovery."""
    warm = GapEstimator(params, period_s, compensator, comp_params)
    for k in range(200):
        y = math.nan if 40 <= k < 60 else (0.05 * math.sin(k / 20) if k < 120 else 0.4)
        warm.update(1 + k * 1_000_000, y, 0.001 * k)
