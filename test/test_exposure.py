"""Auto-exposure: a gain step of +-20 % does not change which frames are valid.

The measurement's keyhole and ridge levels are fractions of the keyhole core's level
(full scale where the keyhole saturates), so they follow the exposure. Rendered with
the sensor's gain x exposure time (``renderer.exposure_gain``) changed and everything
else the same draws; seed 6003, never used in tuning.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from conftest import run_cli
from gap_tracking.camera.replay import iter_bag_frames
from gap_tracking.camera.scenarios import get_scenario
from gap_tracking.camera.synth import write_scenario_bag
from gap_tracking.config import Config, load_config
from gap_tracking.measurement.robust import GapMeasurer

SEED = 6003


def _render(config: Config, gain: float, out: Path) -> Path:
    scene = dataclasses.replace(config, renderer=dataclasses.replace(config.renderer,
                                                                     exposure_gain=gain))
    write_scenario_bag(get_scenario("sine"), scene, out, seed=SEED, progress=False)
    return out


def _valid(bag: Path, config: Config) -> np.ndarray:
    measurer = GapMeasurer(config.camera, config.measurement)
    frames = iter_bag_frames(bag, config.camera)
    return np.array([measurer.measure(f.image).valid for f in frames])


@pytest.mark.slow
def test_a_gain_step_leaves_the_same_frames_valid(tmp_path: Path, config: Config) -> None:
    """The project's camera (its keyhole saturates): at 0.8x and 1.2x the gain, at most
    0.5 % of the frames change validity (measured: 1 of 3000)."""
    valid = {g: _valid(_render(config, g, tmp_path / f"g{g}"), config) for g in (0.8, 1.0, 1.2)}
    assert valid[1.0].mean() > 0.99
    for g in (0.8, 1.2):
        assert np.mean(valid[g] != valid[1.0]) <= 0.005, g


@pytest.mark.slow
def test_a_keyhole_that_does_not_saturate_follows_the_exposure(tmp_path: Path,
                                                               config: Config) -> None:
    """Exposed at 0.3x, the keyhole reaches about 0.83 of full scale. calibrate on that
    weld proposes a keyhole_level below the saturated 0.98, and with its block the
    frames stay >= 95 % valid through steps to 0.24x and 0.36x (levels of full scale:
    0 % valid at 0.24x, the keyhole below the level)."""
    bags = {g: _render(config, g, tmp_path / f"g{g}") for g in (0.24, 0.3, 0.36)}
    cam = tmp_path / "cam.yaml"
    run_cli("calibrate", bags[0.3], "--mm-per-px", str(config.camera.mm_per_px),
            "--out", cam, check=True)
    calibrated = load_config(cam)
    assert calibrated.measurement.keyhole_level < 0.98
    for g, bag in bags.items():
        assert _valid(bag, calibrated).mean() >= 0.95, g
