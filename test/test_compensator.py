"""BP compensator: training, numpy inference = torch, weights file round trip and errors."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from gap_tracking.errors import WeightsError
from gap_tracking.estimation.bp_training import TrainSettings, train_compensator
from gap_tracking.estimation.compensator import BpCompensator, FeatureTracker, FilterView


def _data(n: int = 600, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = rng.normal(0, 1, (n, 2))
    y = 0.01 * np.tanh(x[:, 0]) - 0.004 * x[:, 1] + rng.normal(0, 0.001, n)
    return x, y


@pytest.mark.slow
def test_training_reduces_the_error_and_records_it() -> None:
    x, y = _data()
    comp = train_compensator(x, y, ["pf_estimate", "innovation"],
                             TrainSettings(seed=1, max_iter=1500), {"training_bags": ["a"]})
    assert comp.hidden == 5  # 2p + 1
    r = comp.record
    assert r["pf_bp_rmse_train_mm"] < 0.3 * r["pf_rmse_train_mm"]
    assert r["pf_bp_rmse_validation_mm"] < 0.3 * r["pf_rmse_validation_mm"]
    assert r["training_bags"] == ["a"]


def test_training_is_reproducible_from_its_seed() -> None:
    x, y = _data()
    a = train_compensator(x, y, ["innovation", "pf_rate"], TrainSettings(seed=3, max_iter=200))
    b = train_compensator(x, y, ["innovation", "pf_rate"], TrainSettings(seed=3, max_iter=200))
    assert np.array_equal(a.w1, b.w1) and a.b2 == b.b2


def test_numpy_inference_equals_torch() -> None:
    x, y = _data()
    comp = train_compensator(x, y, ["innovation", "pf_rate"],
                             TrainSettings(seed=2, max_iter=300, odd=False))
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
    comp = train_compensator(x, y, ["pf_estimate", "innovation"],
                             TrainSettings(seed=4, max_iter=300))
    assert np.allclose(comp.correction_batch(x), -comp.correction_batch(-x))
    # The compiled per-frame path gives the same numbers as the batch path.
    batch = np.clip(comp.correction_batch(x[:50]), -comp.bound_mm, comp.bound_mm)
    assert np.allclose([comp.correction(row) for row in x[:50]], batch, rtol=1e-9, atol=1e-12)


def test_correction_is_clipped_to_its_bound() -> None:
    x, y = _data()
    comp = train_compensator(x, 100 * y, ["pf_estimate", "innovation"],
                             TrainSettings(max_iter=300, bound_mm=0.01))
    assert max(abs(comp.correction(row)) for row in x * 10) <= 0.01


def test_weights_round_trip(tmp_path: Path) -> None:
    x, y = _data()
    comp = train_compensator(x, y, ["pf_estimate", "innovation_mean8"],
                             TrainSettings(max_iter=100))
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
    train_compensator(x, y, ["innovation", "pf_rate"], TrainSettings(max_iter=50)).save(path)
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


def _gate(ref: float = 0.002):
    from gap_tracking.estimation.compensator import InnovationGate
    return InnovationGate(ref, 32, 300.0, 1.3, 1.6, 4.0)


@pytest.mark.slow
def test_an_odd_network_learnt_on_one_side_of_the_beam_holds_on_the_other() -> None:
    """A bias proportional to the deviation (the keyhole's point leaning toward the gap),
    with a constant part (a rounding) and slow noise, learnt where the gap lies on one
    side only (the ramp's frames 1-500): on the other side the correction keeps the
    slope it was taught (normalised about 0, the mirrored inputs are no saturated units:
    about the training mean it kept 0.055 of 0.08)."""
    rng = np.random.default_rng(7)
    x = np.linspace(-0.30, -0.01, 500)[:, None] + rng.normal(0, 0.005, (500, 1))
    slow = np.zeros(500)
    for k in range(1, 500):
        slow[k] = 0.95 * slow[k - 1] + rng.normal(0, 0.002)
    y = 0.004 + 0.08 * x[:, 0] + slow
    comp = train_compensator(x, y, ["pf_estimate"],
                             TrainSettings(seed=0, max_iter=3000, mse_goal=1e-3,
                                           weight_decay=0.01))
    far_side = np.array([[0.05], [0.10], [0.20]])
    assert np.allclose(comp.correction_batch(far_side), 0.08 * far_side[:, 0], rtol=0.15)


def test_the_gate_opens_on_innovations_like_the_training_frames_and_closes_on_others() -> None:
    """White innovations whose slow part is the reference's: the full correction, after the
    gate has seen them (it starts closed); a slow wave added (a filter lagging a curved
    seam): none; back to white: full again. Never outside [0, 1]."""
    from gap_tracking.estimation.compensator import slow_innovation_rms
    rng = np.random.default_rng(5)
    white = rng.normal(0.0, 0.002 * np.sqrt(32), 3000)  # slow mean (of 32) RMS = 0.002
    assert slow_innovation_rms([white], 32) == pytest.approx(0.002, rel=0.2)
    gate = _gate(slow_innovation_rms([white], 32))
    shares = np.array([gate(v) for v in white])
    assert shares[0] == 0.0 and shares[-1000:].mean() > 0.99
    wave = white + 0.01 * np.sin(np.arange(3000) / 100)
    shares = np.array([gate(v) for v in wave])
    assert shares[-1000:].max() == 0.0
    shares = np.array([gate(v) for v in white])
    assert shares[-500:].mean() > 0.99
    assert ((shares >= 0) & (shares <= 1)).all()


def test_a_transient_closes_the_gate_at_once() -> None:
    """A step in the innovations (the filter catching up with a step in the seam) stops the
    correction within a few frames, not one smoothing time later; NaN (no measurement)
    holds the gate where it was."""
    rng = np.random.default_rng(6)
    white = rng.normal(0.0, 0.002 * np.sqrt(32), 2000)
    gate = _gate()
    for v in white:
        gate(v)
    assert gate(float("nan")) == 1.0
    shares = [gate(0.1) for _ in range(5)]
    assert shares[-1] == 0.0


def test_the_gate_reference_round_trips_and_weights_without_it_are_ungated(
        tmp_path: Path) -> None:
    from gap_tracking.config import CompensatorParams, FilterParams
    from gap_tracking.estimation.estimator import GapEstimator
    x, y = _data()
    comp = train_compensator(x, y, ["pf_estimate", "innovation"], TrainSettings(max_iter=50))
    comp.save(tmp_path / "plain.json")
    assert "gate" not in json.loads((tmp_path / "plain.json").read_text())
    plain = BpCompensator.load(tmp_path / "plain.json")
    assert GapEstimator(FilterParams(), 1e-3, plain, CompensatorParams()).gate is None
    comp.innovation_reference_mm, comp.gate_window_frames = 0.0021, 16
    comp.save(tmp_path / "gated.json")
    gated = BpCompensator.load(tmp_path / "gated.json")
    assert (gated.innovation_reference_mm, gated.gate_window_frames) == (0.0021, 16)
    est = GapEstimator(FilterParams(), 1e-3, gated, CompensatorParams())
    assert est.gate is not None and est.gate.window == 16
    assert GapEstimator(FilterParams(), 1e-3, gated, CompensatorParams(gate=False)).gate is None
    doc = json.loads((tmp_path / "gated.json").read_text())
    doc["gate"]["innovation_slow_rms_mm"] = -1.0
    (tmp_path / "bad.json").write_text(json.dumps(doc))
    with pytest.raises(WeightsError):
        BpCompensator.load(tmp_path / "bad.json")
