"""Offline pipeline, evaluate and train through the CLI, on real bags."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from conftest import BagFactory, real_camera_config, real_recording, run_cli
from gap_tracking import topics
from gap_tracking.bagio import BagReader
from gap_tracking.evaluation import STAT_KEYS


@pytest.fixture(scope="module")
def ramp_run(scenario_bag: BagFactory, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("runs") / "ramp_run"
    run_cli("offline", scenario_bag("paper_ramp"), "--out", out, "--quiet", check=True)
    return out


@pytest.mark.slow
def test_offline_writes_every_topic_per_frame(ramp_run: Path) -> None:
    with BagReader(ramp_run) as bag:
        for topic in (topics.MEASUREMENT, topics.ESTIMATE, topics.ESTIMATE_PF,
                      topics.ESTIMATE_KF, topics.GROUND_TRUTH, topics.MEASUREMENT_REFERENCE,
                      topics.GAP_WIDTH):
            assert bag.count(topic) == 1000, topic
        assert bag.topics[topics.ESTIMATE] == topics.POSE_COV_TYPE
        assert bag.topics[topics.MEASUREMENT] == topics.POINT_TYPE


def test_run_bag_is_si_and_stamped_per_frame(ramp_run: Path) -> None:
    """The independent mcap reader sees metres, covariance[7] and the frame stamps."""
    ys, stamps, cov = [], [], []
    with next(ramp_run.glob("*.mcap")).open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for _s, channel, _m, msg in reader.iter_decoded_messages(topics=[topics.ESTIMATE]):
            ys.append(msg.pose.pose.position.y)
            cov.append(msg.pose.covariance[7])
            stamps.append(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
    assert len(ys) == 1000
    assert max(abs(y) for y in ys) < 0.5e-3  # metres, not millimetres
    assert all(0 < c < 1e-6 for c in cov[100:])
    assert np.all(np.diff(stamps) == 1_000_000)


def test_evaluate_json_is_exactly_the_documented_object(ramp_run: Path) -> None:
    proc = run_cli("evaluate", ramp_run, "--from", "501", "--to", "1000", "--json", check=True)
    doc = json.loads(proc.stdout)
    assert set(doc) == {"frames", "segment", "methods", "gap_width"}
    assert doc["frames"] == 500 and doc["segment"] == [501, 1000]
    width = doc["gap_width"]  # the renderer's 0.10 mm gap, its true width in the bag
    assert set(width) == {"median_mm", "p5_mm", "p95_mm", "shown_fraction",
                          "truth_median_mm", "error_median_mm", "error_p95_abs_mm"}
    assert 0.09 < width["p5_mm"] < width["median_mm"] < width["p95_mm"] < 0.14
    assert width["truth_median_mm"] == 0.1 and abs(width["error_median_mm"]) < 0.02
    assert width["shown_fraction"] > 0.95
    assert {"measured", "pf", "pf_bp", "kf"} <= set(doc["methods"])
    for stats in doc["methods"].values():
        assert set(stats) == set(STAT_KEYS) | {"valid_fraction"}
        assert all(isinstance(v, float) for v in stats.values())


@pytest.mark.slow
def test_evaluate_table_and_plot(ramp_run: Path, tmp_path: Path) -> None:
    png = tmp_path / "fig.png"
    proc = run_cli("evaluate", ramp_run, "--from", "501", "--to", "1000", "--plot", png,
                   check=True)
    assert "paper pf_bp" in proc.stdout and "pf_bp" in proc.stdout
    data = png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000


@pytest.mark.slow
def test_evaluate_against_a_separate_truth_bag(ramp_run: Path, scenario_bag: BagFactory) -> None:
    proc = run_cli("evaluate", ramp_run, "--truth", scenario_bag("paper_ramp"), "--json",
                   check=True)
    assert json.loads(proc.stdout)["segment"] == [1, 1000]


@pytest.mark.slow
def test_evaluate_bad_segment_and_foreign_bag(ramp_run: Path, scenario_bag: BagFactory) -> None:
    proc = run_cli("evaluate", ramp_run, "--from", "900", "--to", "2000")
    assert proc.returncode == 2 and "segment" in proc.stderr
    proc = run_cli("evaluate", scenario_bag("paper_ramp"))
    assert proc.returncode == 2 and "none of the estimate topics" in proc.stderr


@pytest.mark.slow
def test_offline_with_pf_only_and_bad_weights(scenario_bag: BagFactory, tmp_path: Path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text("{broken")
    proc = run_cli("offline", scenario_bag("paper_ramp"), "--out", tmp_path / "r", "--weights",
                   bad, "--quiet")
    assert proc.returncode == 2 and "not valid JSON" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    cfg = tmp_path / "fallback.yaml"
    cfg.write_text("/gap_estimator:\n  ros__parameters:\n    compensator:\n"
                   f"      weights: {bad}\n      fallback_to_pf: true\n")
    proc = run_cli("offline", scenario_bag("paper_ramp"), "--out", tmp_path / "r2", "--config",
                   cfg, "--quiet", check=True)
    assert "warning" in proc.stderr and "PF without BP" in proc.stderr
    doc = json.loads(run_cli("evaluate", tmp_path / "r2", "--json", check=True).stdout)
    assert doc["methods"]["pf"] == doc["methods"]["pf_bp"]


@pytest.mark.slow
def test_train_cli_writes_a_loadable_record(scenario_bag: BagFactory, tmp_path: Path) -> None:
    out = tmp_path / "w.json"
    proc = run_cli("train", scenario_bag("paper_ramp"), "--to", "500", "--out", out,
                   "--max-iter", "300", check=True)
    assert "trained 1-3-1" in proc.stdout and "innovation gate reference" in proc.stdout
    doc = json.loads(out.read_text())
    assert doc["features"] == ["pf_estimate"]
    assert doc["gate"]["window_frames"] == 32 and doc["gate"]["innovation_slow_rms_mm"] > 0
    assert doc["record"]["frames"] == [1, 500]
    assert str(scenario_bag("paper_ramp")) in doc["record"]["training_bags"][0]
    assert doc["record"]["pf_bp_rmse_train_mm"] < doc["record"]["pf_rmse_train_mm"]


def test_committed_weights_record_how_they_were_trained() -> None:
    doc = json.loads((Path(__file__).resolve().parent.parent / "config" /
                      "bp_compensator.json").read_text())
    record = doc["record"]
    assert record["frames"] == [1, 500]
    assert "paper_ramp" in record["training_bags"][0]
    assert "command" in record and record["rows_train"] > 100


@pytest.mark.slow
def test_offline_and_evaluate_summarise_a_recording_without_ground_truth(tmp_path) -> None:
    """A real weld has no ground truth: offline runs, evaluate tells what it can, exit 0."""
    bag = real_recording(tmp_path / "real", frames=60)
    overlay = real_camera_config(tmp_path / "camera512.yaml")
    run_cli("offline", bag, "--out", tmp_path / "run", "--config", overlay, "--quiet",
            check=True)
    ev = run_cli("evaluate", tmp_path / "run")
    assert ev.returncode == 0, ev.stderr
    assert "no ground truth: 60 frames, valid measurement 0.0%, valid estimate 0.0%" in ev.stdout
