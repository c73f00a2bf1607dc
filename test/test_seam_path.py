"""Training and scoring a real weld without /gap/ground_truth: the truth from a known seam."""

from __future__ import annotations

import json
import math
import subprocess
from pathlib import Path

import numpy as np
import pytest

from conftest import CLI
from gap_tracking import topics
from gap_tracking.bagio import BagReader, BagWriter, read_truth_mm
from gap_tracking.camera.scenarios import get_scenario
from gap_tracking.camera.synth import write_scenario_bag
from gap_tracking.config import load_config
from gap_tracking.errors import ConfigError
from gap_tracking.seam_path import PAPER_SPEED_MM_S, SeamPath

# The paper's ramp (Eq. 11): -0.278 mm at the first frame, 0.556 mm over 1 s of welding.
RAMP_ANGLE_DEG = math.degrees(math.atan(0.556 / PAPER_SPEED_MM_S))
RAMP_LINE = f"{RAMP_ANGLE_DEG:.6f},-0.278"


def _without_truth(bag: Path, out: Path) -> Path:
    """The bag with its images only, as a real weld's recording is."""
    with BagReader(bag) as reader, BagWriter(out, {topics.IMAGE: topics.IMAGE_TYPE}) as w:
        for m in reader.messages([topics.IMAGE]):
            w.write(topics.IMAGE, m.log_time_ns, m.raw)
    return out


@pytest.fixture(scope="module")
def ramps(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    tmp = tmp_path_factory.mktemp("ramps")
    config = load_config()
    out = {}
    for name, seed in (("train", 2001), ("test", 2002)):
        write_scenario_bag(get_scenario("paper_ramp"), config, tmp / name, seed=seed,
                           progress=False)
        out[name] = tmp / name
    out["bare"] = _without_truth(out["train"], tmp / "bare")
    return out


@pytest.mark.slow
def test_a_seam_line_gives_the_ramps_truth_within_the_robots_jitter(
        ramps: dict[str, Path]) -> None:
    truth = read_truth_mm(ramps["train"])
    seam = SeamPath.parse_line(RAMP_LINE).deviation_mm(ramps["bare"])
    assert sorted(seam) == sorted(truth)
    diff = np.array([seam[s] - truth[s] for s in truth])
    assert np.sqrt(np.mean(diff ** 2)) < 0.006  # the robot path's 0.003 mm jitter


@pytest.mark.slow
def test_training_on_a_seam_line_matches_training_on_the_truth(
        ramps: dict[str, Path], tmp_path: Path) -> None:
    """The ramp's frames 1-500 without their truth topic, given the ramp's seam line:
    the weights' PF + BP on another ramp (frames 501-1000) within 5 % of those
    trained with the truth."""
    truth = subprocess.run(CLI + ["train", str(ramps["train"]), "--to", "500", "--out",
                                  str(tmp_path / "truth.json")], capture_output=True, text=True)
    assert truth.returncode == 0, truth.stderr
    refused = subprocess.run(CLI + ["train", str(ramps["bare"]), "--to", "500", "--out",
                                    str(tmp_path / "none.json")], capture_output=True, text=True)
    assert refused.returncode == 2 and "--seam-line" in refused.stderr
    seam = subprocess.run(CLI + ["train", str(ramps["bare"]), "--to", "500", "--seam-line",
                                 RAMP_LINE, "--out", str(tmp_path / "seam.json")],
                          capture_output=True, text=True)
    assert seam.returncode == 0, seam.stderr
    rmse = {}
    for name in ("truth", "seam"):
        run = tmp_path / f"run_{name}"
        subprocess.run(CLI + ["offline", str(ramps["test"]), "--out", str(run), "--quiet",
                              "--weights", str(tmp_path / f"{name}.json")], check=True,
                       capture_output=True)
        out = subprocess.run(CLI + ["evaluate", str(run), "--from", "501", "--json"],
                             check=True, capture_output=True, text=True).stdout
        rmse[name] = json.loads(out)["methods"]["pf_bp"]["rmse_mm"]
    assert rmse["seam"] == pytest.approx(rmse["truth"], rel=0.05)


@pytest.mark.slow
def test_evaluate_scores_a_run_against_a_seam_line(ramps: dict[str, Path],
                                                   tmp_path: Path) -> None:
    run = tmp_path / "run"
    subprocess.run(CLI + ["offline", str(ramps["bare"]), "--out", str(run), "--quiet"],
                   check=True, capture_output=True)
    plain = subprocess.run(CLI + ["evaluate", str(run), "--json"], check=True,
                           capture_output=True, text=True).stdout
    assert "methods" not in json.loads(plain)  # no truth: the overview only
    scored = subprocess.run(CLI + ["evaluate", str(run), "--json", "--seam-line", RAMP_LINE],
                            check=True, capture_output=True, text=True).stdout
    methods = json.loads(scored)["methods"]
    assert methods["measured"]["rmse_mm"] < 0.02
    assert methods["pf_bp"]["rmse_mm"] < 0.6 * methods["measured"]["rmse_mm"]


def test_a_seam_csv_is_read_and_bad_ones_are_refused(tmp_path: Path) -> None:
    good = tmp_path / "seam.csv"
    good.write_text("distance_mm,lateral_mm\n0,-0.1\n10,0.1\n20,0.1\n")
    seam = SeamPath.from_csv(good, speed_mm_s=10.0)
    assert seam.lateral_at(np.array([0.0, 0.5, 1.5, 3.0])).tolist()[:3] == \
        pytest.approx([-0.1, 0.0, 0.1])
    assert math.isnan(seam.lateral_at(np.array([3.0]))[0])  # beyond the path's end
    for text, word in (("0,1\n0,2\n", "rising"), ("a,b\nc,d\n", "rows"),
                       ("0,1,2\n1,2,3\n", "columns")):
        bad = tmp_path / "bad.csv"
        bad.write_text(text)
        with pytest.raises(ConfigError, match=word):
            SeamPath.from_csv(bad)
    with pytest.raises(ConfigError, match="ANGLE_DEG,OFFSET_MM"):
        SeamPath.parse_line("1.0")
