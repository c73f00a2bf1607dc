"""Real-weld phenomena: tack welds, edge mismatch, a gap that closes and opens again.

The scenarios' default seeds (61, 71, 81) were used to choose the ridge-width
limits; these tests run seed 3001, never used in tuning.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from conftest import BagFactory
from gap_tracking.camera.replay import iter_bag_frames
from gap_tracking.camera.scenarios import get_scenario
from gap_tracking.camera.synth import synthesize, write_scenario_bag
from gap_tracking.config import Config
from gap_tracking.measurement.robust import EdgeStep, GapMeasurer
from gap_tracking.pipeline import FrameTracker

SEED = 3001


def _measure(bag, config: Config, measurer: GapMeasurer | None = None):
    measurer = measurer or GapMeasurer(config.camera, config.measurement)
    return [(measurer.measure(f.image), f.truth_mm) for f in iter_bag_frames(bag, config.camera)]


@pytest.mark.slow
def test_a_tack_on_the_p1_row_makes_the_frame_invalid_not_wrong(
        scenario_bag: BagFactory, config: Config) -> None:
    bag = scenario_bag("tacks", SEED)
    tacks = get_scenario("tacks")
    results = _measure(bag, config)
    wide = [k for k, (m, _) in enumerate(results) if "wide" in m.reason]
    assert len(wide) >= 3 * 10  # each of the three tacks, for some 10 ms at least
    assert all(math.isfinite(tacks.weld_at(k, 1000.0).tack_u_mm) for k in wide)
    errors = [abs(m.deviation_mm - truth) for m, truth in results if m.valid]
    assert max(errors) < 0.08
    # Without the width check the same frames give a gap where the bead is.
    unchecked = GapMeasurer(config.camera, dataclasses.replace(
        config.measurement, max_ridge_width_ratio=100.0))
    tack_frames = set(wide)
    wrong = [abs(unchecked.measure(f.image).deviation_mm - f.truth_mm)
             for k, f in enumerate(iter_bag_frames(bag, config.camera)) if k in tack_frames]
    assert np.nanmax(wrong) > 0.08


@pytest.mark.slow
def test_the_width_follows_the_gap_and_a_closed_gap_gives_no_measurement(
        scenario_bag: BagFactory, config: Config) -> None:
    """``narrowing``: 0.15 mm wide, closing to nothing over frames 500-1000, closed to
    1300, 0.10 mm from 1600."""
    results = _measure(scenario_bag("narrowing", SEED), config)
    width = np.array([m.width_mm if math.isfinite(m.p1_mm) else math.nan for m, _ in results])
    wide, narrow = np.nanmedian(width[100:500]), np.nanmedian(width[1700:])
    assert 0.12 < wide < 0.22 and 0.08 < narrow < 0.16
    assert wide - narrow > 0.03  # the 0.05 mm the gap narrowed, blur aside
    assert not any(m.valid for m, _ in results[1000:1300])  # closed: nothing to track
    assert all("no gap's ridge" in m.reason or "no ridge" in m.reason
               for m, _ in results[1000:1300])


@pytest.mark.slow
def test_the_filter_picks_the_gap_up_again_without_following_outliers(
        scenario_bag: BagFactory, config: Config) -> None:
    """After the 0.4 s without a gap the estimate is back within the measurement's own
    error, and no first outlier is followed."""
    res = list(FrameTracker(config, None).track(
        iter_bag_frames(scenario_bag("narrowing", SEED), config.camera)))
    after = res[1300:]
    errors = np.array([r.estimate.pf_mm - r.frame.truth_mm for r in after])
    back = np.flatnonzero(np.isfinite(errors))
    assert back[0] < 200 and back.size == len(after) - back[0]  # picked up once, and held
    assert np.nanmax(np.abs(errors)) < 0.03
    measured = np.array([r.measurement.deviation_mm - r.frame.truth_mm for r in after])
    assert np.sqrt(np.nanmean(errors ** 2)) < 0.6 * np.sqrt(np.nanmean(measured ** 2))


@pytest.mark.parametrize("gap_mm", [0.2, 0.3])
def test_a_wider_gap_is_measured_once_the_config_gives_its_width(
        config: Config, gap_mm: float) -> None:
    """A camera on a 0.2 or 0.3 mm gap: with ``measurement.ridge_width_mm`` set to it, the
    frames are valid and the width reads wider than the default 0.1 mm gap's."""
    scene = dataclasses.replace(config, renderer=dataclasses.replace(
        config.renderer, gap_width_mm=gap_mm))
    frames = [f for f, _ in zip(synthesize(get_scenario("paper_ramp"), scene, SEED), range(300))]
    default = GapMeasurer(config.camera, config.measurement)
    told = GapMeasurer(config.camera, dataclasses.replace(config.measurement,
                                                          ridge_width_mm=gap_mm))
    results = [told.measure(f.image) for f in frames]
    valid = [(m, f) for m, f in zip(results, frames) if m.valid]
    assert len(valid) > 0.95 * len(frames)
    errors = np.array([m.deviation_mm - f.truth_mm for m, f in valid])
    assert np.sqrt(np.mean(errors ** 2)) < 0.02
    assert np.median([m.width_mm for m, _ in valid]) > gap_mm
    if gap_mm == 0.3:  # wider than 3 x the default's 0.1 mm: the reason says what to set
        reasons = [default.measure(f.image).reason for f in frames[:20]]
        assert all("wider than ridge_width_mm 0.1" in r for r in reasons)


def test_the_edge_step_is_what_stays_wherever_the_ridge_goes() -> None:
    """The odd part of each frame's response is the plates' step plus the pool's glow,
    which grows with the ridge's distance from the beam: the step is what is left."""
    rng = np.random.default_rng(5)
    glow = -1.1 / 0.0088  # gray levels per mm: -1.1 per pixel of our camera
    step = EdgeStep(300)
    assert step.height == 0.0
    for k in range(3000):
        d = 0.26 * math.sin(2 * math.pi * 1.5 * k / 1000)
        step.update(d, 9.0 + glow * d + rng.normal(0.0, 10.0))
    assert abs(step.height - 9.0) < 1.5
    step.reset()
    assert step.height == 0.0 and step.n == 0
    # A ramp seen on one side of the beam only: the glow's slope is not known yet, and
    # no step is claimed; a ridge held at the beam (a closed loop) needs no slope.
    for k in range(600):
        d = -0.14 + 0.00013 * k
        step.update(d, glow * d + rng.normal(0.0, 10.0))
    assert step.height == 0.0
    held = EdgeStep(300)
    for _ in range(600):
        held.update(rng.normal(0.0, 0.006), 7.0 + rng.normal(0.0, 10.0))
    assert abs(held.height - 7.0) < 2.0
    off = EdgeStep(0)
    off.update(0.0, 50.0)
    assert off.height == 0.0


@pytest.mark.slow
def test_a_brighter_plate_no_longer_pulls_the_measurement(
        scenario_bag: BagFactory, config: Config) -> None:
    """``mismatch``: the plate on the +column side is brighter. Left alone
    (``edge_step_frames`` 0) the step pulls the measured centre by about +0.003 mm; by
    default it is taken out, and the scene without a step is measured as before."""
    off = dataclasses.replace(config.measurement, edge_step_frames=0)
    bag = scenario_bag("mismatch", SEED)

    def bias(params) -> float:
        results = _measure(bag, config, GapMeasurer(config.camera, params))
        return float(np.mean([m.deviation_mm - t for m, t in results[500:] if m.valid]))

    assert bias(off) > 0.002
    assert abs(bias(config.measurement)) < 0.001
    plain = _measure(scenario_bag("sine", SEED), config, GapMeasurer(config.camera, off))
    corrected = _measure(scenario_bag("sine", SEED), config)
    rmse = [np.sqrt(np.nanmean([(m.deviation_mm - t) ** 2 for m, t in r if m.valid]))
            for r in (plain, corrected)]
    assert rmse[1] < 1.01 * rmse[0]


@pytest.mark.slow
@pytest.mark.parametrize("gap_mm", [0.05, 0.10, 0.20])
def test_the_gap_width_is_measured_against_the_true_width(
        config: Config, gap_mm: float, tmp_path: Path) -> None:
    """``sine`` rendered with a gap of 0.05 / 0.10 / 0.20 mm (an unseen seed), the config
    told the width: the bag carries the true width, ``evaluate`` reports the width's
    error, and /gap/width's median is within 0.02 mm of the truth."""
    from gap_tracking.evaluation import evaluate_run, load_run
    from gap_tracking.pipeline import run_offline
    scene = dataclasses.replace(
        config, renderer=dataclasses.replace(config.renderer, gap_width_mm=gap_mm),
        measurement=dataclasses.replace(config.measurement, ridge_width_mm=gap_mm))
    bag, run = tmp_path / "bag", tmp_path / "run"
    write_scenario_bag(get_scenario("sine"), scene, bag, seed=2003, progress=False)
    run_offline(bag, run, scene, None, progress=False, reference=False)
    width = evaluate_run(load_run(run))["gap_width"]
    assert width["truth_median_mm"] == pytest.approx(gap_mm)
    assert abs(width["error_median_mm"]) <= 0.02
    assert width["median_mm"] == pytest.approx(gap_mm + width["error_median_mm"], abs=2e-3)
    assert width["shown_fraction"] > 0.95
