"""Open-loop rendering of a scenario: frames with their stamps and true deviation."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Iterator

import numpy as np
from tqdm import tqdm

from gap_tracking import topics, wire
from gap_tracking.bagio import BagWriter
from gap_tracking.camera.frame import Frame
from gap_tracking.camera.renderer import IrCameraRenderer
from gap_tracking.camera.scenarios import Scenario
from gap_tracking.config import Config
from gap_tracking.units import MM

# Synthetic bags start at a fixed epoch so that a scenario and a seed always
# give the same bytes (2023-11-14T22:13:20Z).
EPOCH_NS = 1_700_000_000_000_000_000


def frame_stamp_ns(k: int, rate_hz: float) -> int:
    """Header stamp of frame k at the nominal rate."""
    return EPOCH_NS + int(round(k * 1e9 / rate_hz))


def true_deviation_mm(scenario: Scenario, config: Config, seed: int) -> np.ndarray:
    """True deviation per frame in open loop, (n_frames,) mm: seam - robot error."""
    rate = config.camera.frame_rate_hz
    return scenario.seam_mm(rate) - scenario.robot_error_mm(rate, seed)


def synthesize(scenario: Scenario, config: Config, seed: int | None = None
               ) -> Iterator[Frame]:
    """Render ``scenario`` frame by frame (open loop: the head follows the nominal path)."""
    seed = scenario.seed if seed is None else seed
    renderer = IrCameraRenderer(config.camera, config.renderer, seed)
    truth = true_deviation_mm(scenario, config, seed)
    rate = config.camera.frame_rate_hz
    for k in range(scenario.n_frames):
        weld = scenario.weld_at(k, rate)
        image = renderer.render(float(truth[k]), scenario.occlusion_at(k), weld)
        yield Frame(k, frame_stamp_ns(k, rate), image, float(truth[k]) * MM,
                    renderer.gap_width_mm(weld) * MM)


def widen(image: np.ndarray, bit_depth: int, rng: np.random.Generator) -> np.ndarray:
    """An 8-bit frame as a ``bit_depth``-bit camera (9-16) gives it in mono16: each level
    scaled to the wider range, the new low bits uniform (the finer quantisation of the
    same light), in the low ``bit_depth`` bits of a uint16."""
    shift = bit_depth - 8
    low = rng.integers(0, 1 << shift, image.shape, dtype=np.uint16) if shift else 0
    return (image.astype(np.uint16) << shift) | low


# A colour sensor behind an NIR filter: how much of the NIR signal its green and blue
# pixels pass beside the red (the rest of the light is filtered out).
NIR_IN_GREEN = 0.45
NIR_IN_BLUE = 0.20


def as_bgr8(image: np.ndarray) -> np.ndarray:
    """An (H, W) uint8 NIR frame as a colour sensor behind an NIR filter gives it in bgr8,
    (H, W, 3): the NIR in the red channel, dimmer in green and blue."""
    nir = image.astype(np.float32)
    return np.stack([np.rint(NIR_IN_BLUE * nir), np.rint(NIR_IN_GREEN * nir), nir],
                    axis=2).astype(np.uint8)


def write_scenario_bag(scenario: Scenario, config: Config, out: str | Path,
                       seed: int | None = None, progress: bool = True,
                       bit_depth: int = 8, colour: bool = False) -> int:
    """Render ``scenario`` into a rosbag2 MCAP bag (images, ground truth, the gap's true
    width); returns frames.
    ``bit_depth`` 8 writes mono8; 9-16 writes mono16 frames of that many bits (``widen``);
    ``colour`` writes bgr8 (``as_bgr8``). The frames are turned to the camera's mounting
    (``config.camera``)."""
    if not 8 <= bit_depth <= 16:
        raise ValueError(f"bit_depth must be 8-16, got {bit_depth}")
    if colour and bit_depth != 8:
        raise ValueError(f"a bgr8 camera has 8 bits, got bit_depth {bit_depth}")
    frame_id, seam = config.camera.frame_id, config.frames.seam  # the images', the truth's
    types = {topics.IMAGE: topics.IMAGE_TYPE, topics.GROUND_TRUTH: topics.POINT_TYPE,
             topics.GROUND_TRUTH_WIDTH: topics.POINT_TYPE}
    frames = synthesize(scenario, config, seed)
    rng = np.random.default_rng(scenario.seed if seed is None else seed)
    with BagWriter(out, types) as bag:
        for f in tqdm(frames, total=scenario.n_frames, desc=f"render {scenario.name}",
                      unit="frame", disable=not progress, file=sys.stderr):
            image = f.image if bit_depth == 8 else widen(f.image, bit_depth, rng)
            encoding = "mono8" if bit_depth == 8 else "mono16"
            if colour:
                image, encoding = as_bgr8(f.image), "bgr8"
            bag.write(topics.IMAGE, f.stamp_ns, wire.image(f.stamp_ns, frame_id, encoding, image))
            bag.write(topics.GROUND_TRUTH, f.stamp_ns,
                      wire.point_stamped(f.stamp_ns, seam, f.truth_m))
            bag.write(topics.GROUND_TRUTH_WIDTH, f.stamp_ns,
                      wire.point_stamped(f.stamp_ns, seam, f.truth_width_m))
    return scenario.n_frames
