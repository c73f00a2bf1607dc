"""BP compensator: training, numpy inference = torch, weights file round trip and errors."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from gap_tracking.errors import WeightsError
from gap_tracking.estimation.compensator import (BpCompensator, FeatureTracker, FilterView,
                                                 train_compensator)


def _data(n: int = 600, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = rng.normal(0, 1, (n, 2))
    y = 0.01 * np.tanh(x[:, 0]) - 0.004 * x[:, 1] + rng.normal(0, 0.001, n)
    return x, y


def test_training_reduces_the_error_and_records_it() -> None:
    x, y = _data()
    comp = train_compensator(x, y, ["pf_estimate", "innovation"], seed=1, max_iter=1500,
                             record={"training_bags": ["a"]})
    assert comp.hidden == 5  # 2p + 1
    r = comp.record
    assert r["pf_bp_rmse_train_mm"] < 0.3 * r["pf_rmse_train_mm"]
    assert r["pf_bp_rmse_validation_mm"] < 0.3 * r["pf_rmse_validation_mm"]
    assert r["training_bags"] == ["a"]


def test_training_is_reproducible_from_its_seed() -> None:
    x, y = _data()
    a = train_compensator(x, y, ["innovation", "pf_rate"], seed=3, max_iter=200)
    b = train_compensator(x, y, ["innovation", "pf_rate"], seed=3, max_iter=200)
    assert np.array_equal(a.w1, b.w1) and a.b2 == b.b2


def test_numpy_inference_equals_torch() -> None:
    x, y = _data()
    comp = train_compensator(x, y, ["innovation", "pf_rate"], seed=2, max_iter=300, odd=False)
    net = torch.nn.Sequential(torch.nn.Linear(2, 5), torch.nn.Sigmoid(), torch.nn.Linear(5, 1))
    with torch.no_grad():
        net[0].weight.copy_(torch.tensor(comp.w1))
        net[0].bias.copy_(torch.tensor(comp.b1))
        net[2].weight.copy_(torch.tensor(comp.w2[None, :]))
        net[2].bias.copy_(torch.tensor([comp.b2]))
        z = torch.tensor((x - comp.x_mean) / comp.x_std, dtype=torch.float32)
        expected = net(z).numpy()[:, 0] * comp.y_std_mm
    assert np.allclose(comp.correction_batch(x), expected, atol=1e-6)


def test_odd_network_is_mirror_symmetric() -> None:
    x, y = _data()
    comp = train_compensator(x, y, ["pf_estimate", "innovation"], seed=4, max_iter=300)
    assert np.allclose(comp.correction_batch(x), -comp.correction_batch(-x))
    # The compiled per-frame path gives the same numbers as the batch path.
    batch = np.clip(comp.correction_batch(x[:50]), -comp.bound_mm, comp.bound_mm)
    assert np.allclose([comp.correction(row) for row in x[:50]], batch, rtol=1e-9, atol=1e-12)


def test_correction_is_clipped_to_its_bound() -> None:
    x, y = _data()
    comp = train_compensator(x, 100 * y, ["pf_estimate", "innovation"], max_iter=300,
                             bound_mm=0.01)
    assert max(abs(comp.correction(row)) for row in x * 10) <= 0.01


def test_weights_round_trip(tmp_path: Path) -> None:
    x, y = _data()
    comp = train_compensator(x, y, ["pf_estimate", "innovation_mean8"], max_iter=100)
    path = tmp_path / "w.json"
    comp.save(path)
    back = BpCompensator.load(path)
    assert back.features == comp.features and back.odd and back.bound_mm == comp.bound_mm
    assert np.array_equal(back.correction_batch(x), comp.correction_batch(x))
    assert back.record["rows_train"] == comp.record["rows_train"]


@pytest.mark.parametrize("content, word", [
    (None, "no such"),
    ("{not json", "not valid JSON"),
    ('{"format": "other"}', "not a"),
    ('{"format": "gap_tracking.bp_compensator/1", "features": ["innovation"]}', "incomplete"),
    ('{"format": "gap_tracking.bp_compensator/1", "features": ["bogus"]}', "bogus"),
])
def test_bad_weights_files(tmp_path: Path, content: str | None, word: str) -> None:
    path = tmp_path / "w.json"
    if content is not None:
        path.write_text(content)
    with pytest.raises(WeightsError, match=word):
        BpCompensator.load(path)


def test_wrong_shapes_are_refused(tmp_path: Path) -> None:
    x, y = _data()
    path = tmp_path / "w.json"
    train_compensator(x, y, ["innovation", "pf_rate"], max_iter=50).save(path)
    doc = json.loads(path.read_text())
    doc["weights"]["w1"] = doc["weights"]["w1"][:2]
    path.write_text(json.dumps(doc))
    with pytest.raises(WeightsError, match="shapes"):
        BpCompensator.load(path)


def test_feature_history_uses_only_the_past() -> None:
    ft = FeatureTracker(["innovation", "innovation_mean8", "innovation_lag1"])
    rows = [ft(FilterView(0.0, 0.01, 0.0, 0.0, y)) for y in (0.8, 0.0, float("nan"), 0.4)]
    assert rows[0][0] == pytest.approx(0.8) and rows[0][1] == pytest.approx(0.1)
    assert rows[2][0] == 0.0  # NaN measurement: no innovation, history unchanged
    assert rows[3][2] == pytest.approx(0.0)  # the previous valid innovation
    with pytest.raises(WeightsError, match="bogus"):
        FeatureTracker(["bogus"])
