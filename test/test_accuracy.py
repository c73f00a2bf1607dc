"""Tracking accuracy: the paper's protocol and every scenario."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from conftest import REPO, BagFactory
from gap_tracking.camera.replay import iter_bag_frames
from gap_tracking.camera.scenarios import get_scenario
from gap_tracking.config import Config, load_config
from gap_tracking.estimation.bp_training import TrainSettings
from gap_tracking.estimation.compensator import BpCompensator
from gap_tracking.evaluation import PAPER_TABLE3, error_stats
from gap_tracking.pipeline import FrameTracker, training_rows

FEATURES = ["pf_estimate"]  # the CLI's default
TRAIN = TrainSettings(mse_goal=1e-3, weight_decay=0.01)
VIBRATION_CELL = REPO / "config" / "robot_25hz_mode.yaml"
# Seeds never used to tune, train or choose anything (bags/scenarios.yaml lists the
# tuning and checking seeds): the suite's 6001-6002 and one more.
UNSEEN_SEEDS = [6001, 6002, 6003]


def _errors(bag: Path, config: Config, comp: BpCompensator | None, first: int = 1
            ) -> dict[str, dict[str, float]]:
    res = list(FrameTracker(config, comp).track(iter_bag_frames(bag, config.camera)))
    res = res[first - 1:]
    truth = [r.frame.truth_mm for r in res]
    return {"measured": error_stats([r.measurement.deviation_mm for r in res], truth),
            "pf": error_stats([r.estimate.pf_mm for r in res], truth),
            "pf_bp": error_stats([r.estimate.estimate_mm for r in res], truth)}


def _check_paper_protocol(stats: dict[str, dict[str, float]]) -> None:
    ours, paper = stats["pf_bp"], PAPER_TABLE3["pf_bp"]
    assert ours["min_mm"] >= paper["min_mm"]
    assert ours["max_mm"] <= paper["max_mm"]
    assert ours["mean_abs_mm"] <= paper["mean_mm"]
    assert ours["variance_mm2"] <= paper["variance_mm2"]
    assert stats["measured"]["rmse_mm"] > stats["pf"]["rmse_mm"] > ours["rmse_mm"]


@pytest.mark.slow
def test_paper_protocol_with_the_committed_weights(scenario_bag: BagFactory,
                                                   config: Config) -> None:
    """Weights trained on frames 1-500 of paper_ramp (seed 11); validated on 501-1000."""
    comp = BpCompensator.load(REPO / "config" / "bp_compensator.json")
    assert comp.record["frames"] == [1, 500]
    _check_paper_protocol(_errors(scenario_bag("paper_ramp"), config, comp, first=501))


@pytest.mark.slow
def test_paper_protocol_retrained_here(scenario_bag: BagFactory, config: Config) -> None:
    """Training from scratch on frames 1-500 reproduces the result (not just the file)."""
    bag = scenario_bag("paper_ramp")
    comp = training_rows([bag], config, FEATURES, 1, 500).train(TRAIN)
    _check_paper_protocol(_errors(bag, config, comp, first=501))


@pytest.mark.slow
@pytest.mark.parametrize("seed", UNSEEN_SEEDS)
def test_paper_protocol_on_unseen_seeds(scenario_bag: BagFactory, config: Config,
                                        seed: int) -> None:
    comp = BpCompensator.load(REPO / "config" / "bp_compensator.json")
    _check_paper_protocol(_errors(scenario_bag("paper_ramp", seed), config, comp, first=501))


@pytest.mark.slow
@pytest.mark.parametrize("name", ["sine", "step", "vibration", "dropout"])
def test_every_scenario_halves_the_measurement_error(scenario_bag: BagFactory, name: str
                                                     ) -> None:
    """Compensator trained on another seed of the scenario, evaluated on a seed never used
    in tuning."""
    config = load_config(VIBRATION_CELL if name == "vibration" else None)
    train_bag = scenario_bag(name, get_scenario(name).seed + 100)
    comp = training_rows([train_bag], config, FEATURES).train(TRAIN)
    stats = _errors(scenario_bag(name, UNSEEN_SEEDS[0]), config, comp)
    assert stats["pf_bp"]["rmse_mm"] <= 0.5 * stats["measured"]["rmse_mm"]
    # BP that never hurts, the bound of every case in bags/scenarios.yaml (dropout seed 51,
    # Rao-Blackwellised PF: 1.0015x)
    assert stats["pf_bp"]["rmse_mm"] <= 1.02 * stats["pf"]["rmse_mm"]
    assert np.isfinite(stats["pf_bp"]["rmse_mm"])


PAPER_MEASUREMENT = REPO / "config" / "paper_measurement.yaml"
PAPER_NOISE_TEST_SEEDS = [5001, 5002, 5003, 5004, 5005]


@pytest.mark.slow
@pytest.mark.parametrize("seed", PAPER_NOISE_TEST_SEEDS)
def test_the_chain_on_the_papers_measurement_beats_the_papers_pf_bp(
        scenario_bag: BagFactory, tmp_path: Path, seed: int) -> None:
    """The paper's comparison at the paper's input noise, as a user runs it: train on frames
    1-500 and run the chain on the paper's measurement (--measurement reference, the
    config/paper_measurement.yaml overlay, chosen on seeds 11, 21, 31 and 4001-4006); on
    frames 501-1000 of each of five seeds never used in tuning PF + BP beats the paper's
    PF + BP row on all four of its statistics, and /gap/measurement is the paper's
    measurement."""
    import json

    from conftest import run_cli
    bag = scenario_bag("paper_ramp", seed)
    weights, run = tmp_path / "w.json", tmp_path / "run"
    common = ["--measurement", "reference", "--config", str(PAPER_MEASUREMENT)]
    run_cli("train", bag, "--to", "500", "--out", weights, *common, check=True)
    run_cli("offline", bag, "--out", run, "--weights", weights, "--quiet", *common, check=True)
    result = json.loads(run_cli("evaluate", run, "--from", "501", "--to", "1000", "--json",
                                check=True).stdout)
    methods = result["methods"]
    assert methods["measured"] == methods["reference"]  # the filter was fed the paper's
    ours, paper = methods["pf_bp"], PAPER_TABLE3["pf_bp"]
    assert ours["min_mm"] >= paper["min_mm"] and ours["max_mm"] <= paper["max_mm"]
    assert ours["mean_abs_mm"] <= paper["mean_mm"]
    assert ours["variance_mm2"] <= paper["variance_mm2"]


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["sine", "step"])
def test_the_compensator_never_hurts_in_closed_loop(tmp_path: Path, scenario: str) -> None:
    """Closed loop through the node graph (lock-step: the head moves as the commands say),
    committed weights learnt open loop on the paper's ramp: PF + BP is at most 1.02 x the
    PF, whose errors it was not trained on here (the innovation gate)."""
    from conftest import fresh_domain, procs_on, run_cli
    from gap_tracking.evaluation import evaluate_run, load_run
    domain = fresh_domain()
    proc = run_cli("launch", "--scenario", scenario, "--lockstep", "--domain-id", str(domain),
                   "--record", tmp_path / "run")
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert not procs_on(domain)
    methods = evaluate_run(load_run(tmp_path / "run"))["methods"]
    assert methods["pf_bp"]["rmse_mm"] <= 1.02 * methods["pf"]["rmse_mm"]
    assert methods["pf_bp"]["rmse_mm"] < 0.6 * methods["measured"]["rmse_mm"]
