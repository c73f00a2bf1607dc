"""The P1 search window follows the seam: a gap far from the beam is measured where the
window can follow it, and invalid (never wrong) where it cannot."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from gap_tracking.camera.renderer import IrCameraRenderer
from gap_tracking.config import Config
from gap_tracking.measurement.robust import ON_THE_EDGE, GapMeasurer

SEED = 2002  # an unseen seed


def _errors(config: Config, truth_mm: np.ndarray, track: bool, seed: int = SEED
            ) -> tuple[np.ndarray, list[str]]:
    renderer = IrCameraRenderer(config.camera, config.renderer, seed)
    measurer = GapMeasurer(config.camera, dataclasses.replace(config.measurement,
                                                              track_window=track))
    found = [measurer.measure(renderer.render(float(t))) for t in truth_mm]
    return np.array([m.deviation_mm for m in found]) - truth_mm, [m.reason for m in found]


@pytest.fixture(scope="module")
def wandering_seam() -> np.ndarray:
    """A seam that wanders to 0.6 mm either side of the beam, twice the search range."""
    return np.concatenate([np.linspace(0.0, 0.6, 400), np.full(200, 0.6),
                           np.linspace(0.6, -0.6, 600), np.full(200, -0.6)])


@pytest.mark.slow
def test_the_window_follows_a_seam_beyond_the_search_range(
        config: Config, wandering_seam: np.ndarray) -> None:
    err, _ = _errors(config, wandering_seam, track=True)
    far = np.abs(wandering_seam) > config.measurement.search_mm
    valid = np.isfinite(err)
    assert far.mean() > 0.5
    assert valid.mean() >= 0.9 and valid[far].mean() >= 0.9
    assert np.percentile(np.abs(err[valid]), 99) <= 0.04


@pytest.mark.slow
def test_a_window_fixed_on_the_beam_gives_no_wrong_gap_beyond_it(
        config: Config, wandering_seam: np.ndarray) -> None:
    err, reasons = _errors(config, wandering_seam, track=False)
    far = np.abs(wandering_seam) > config.measurement.search_mm + 0.05
    valid = np.isfinite(err)
    assert not valid[far].any()  # beyond the window: invalid ...
    assert ON_THE_EDGE in reasons  # ... as the response rises at the edge, among others
    assert np.percentile(np.abs(err[valid]), 99) <= 0.04  # ... never wrong
    assert np.abs(err[valid]).max() <= 0.05


def test_a_seam_first_seen_beyond_the_window_is_invalid_never_wrong(config: Config) -> None:
    truth = np.full(300, 0.45)
    err, _ = _errors(config, truth, track=True)
    valid = np.isfinite(err)
    assert np.all(np.abs(err[valid]) <= 0.05)


def test_reset_centres_the_window_on_the_beam_again(config: Config) -> None:
    renderer = IrCameraRenderer(config.camera, config.renderer, SEED)
    measurer = GapMeasurer(config.camera, config.measurement)
    beam = measurer.window_centre_px
    for t in np.linspace(0.0, 0.25, 50):
        measurer.measure(renderer.render(float(t)))
    assert measurer.window_centre_px > beam + 0.2 / config.camera.mm_per_px
    measurer.reset()
    assert measurer.window_centre_px == beam
