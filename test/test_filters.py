"""State-space model, Kalman filter and particle filter."""

import math

import numpy as np
import pytest

from dataclasses import replace

from gap_tracking.config import FilterParams
from gap_tracking.errors import ConfigError
from gap_tracking.estimation import particle_kernels as kernels
from gap_tracking.estimation.filter_base import PfSettings
from gap_tracking.estimation.kalman import KalmanFilter
from gap_tracking.estimation.model import RECORD_SIZE, GapStateModel
from gap_tracking.estimation.particle_filter import ParticleFilter
from gap_tracking.fastrandom import NORMAL_LUT_4096


def _model(**overrides: float) -> GapStateModel:
    """The paper's model (no jumps) from the default filter parameters, with overrides."""
    params = replace(FilterParams(), **{"jump_prob": 0.0, **overrides})
    return GapStateModel.from_params(params)


def test_transition_matrices_are_eq14() -> None:
    m = _model()
    assert np.array_equal(m.transition_matrix(0.001),
                          [[1, 0.001, 0], [0, 1, 0], [1, 0, 0]])
    assert np.allclose(m.noise_gain(0.002), [2e-6, 0.002, 0])
    assert np.array_equal(m.h, [1, 0, 0])


@pytest.mark.parametrize("kwargs", [{"meas_std_mm": 0.0}, {"jump_prob": 1.0},
                                    {"accel_std_mm_s2": float("nan")}, {"vibration_hz": -1.0}])
def test_model_refuses_bad_parameters(kwargs: dict) -> None:
    with pytest.raises(ConfigError, match=next(iter(kwargs))):
        _model(**kwargs)


def test_kf_matches_a_hand_computed_step() -> None:
    m = _model(accel_std_mm_s2=10.0, meas_std_mm=0.1, meas_dof=0.0)
    kf = KalmanFilter(m, init_std_mm=0.2, init_rate_std_mm_s=1.0)
    kf.x = np.array([0.05, 2.0, 0.04])
    t = 0.001
    est = kf.step(0.1, t, head_move_mm=0.01)
    # By hand: prediction
    x1, x2, x3 = 0.05 + t * 2.0 - 0.01, 2.0, 0.05
    p = np.diag([0.04, 1.0, 0.04])
    a = np.array([[1, t, 0], [0, 1, 0], [1, 0, 0]])
    b = np.array([t * t / 2, t, 0])
    p = a @ p @ a.T + np.outer(b, b) * 100.0
    s = p[0, 0] + 0.01
    k = p[:, 0] / s
    x = np.array([x1, x2, x3]) + k * (0.1 - x1)
    p = p - np.outer(k, p[0])
    assert est.mean_mm == pytest.approx(x[0], rel=1e-12)
    assert est.rate_mm_s == pytest.approx(x[1], rel=1e-12)
    assert est.var_mm2 == pytest.approx(p[0, 0], rel=1e-12)
    assert kf.x[2] == pytest.approx(x[2], rel=1e-12)


def test_kf_nan_measurement_is_predict_only() -> None:
    kf = KalmanFilter(_model())
    kf.x = np.array([0.1, 1.0, 0.1])
    est = kf.step(math.nan, 0.01)
    assert not est.updated and est.mean_mm == pytest.approx(0.11)


def _linear_gaussian(n: int, seed: int):
    rng = np.random.default_rng(seed)
    t = 0.001
    truth = np.cumsum(np.cumsum(rng.normal(0, 50.0 * t, n)) * t) + 0.1
    return truth, truth + rng.normal(0, 0.02, n)


def test_pf_converges_to_the_kf_on_a_linear_gaussian_case() -> None:
    m = _model(accel_std_mm_s2=50.0, meas_std_mm=0.02, meas_dof=0.0)
    truth, y = _linear_gaussian(1500, 3)
    kf = KalmanFilter(m, init_std_mm=0.5)
    pf = ParticleFilter(m, 5000, np.random.default_rng(4), PfSettings(init_range_mm=0.5))
    k_est = np.array([kf.step(v, 0.001).mean_mm for v in y])
    p_est = np.array([pf.step(v, 0.001).mean_mm for v in y])
    late = slice(200, None)
    gap = np.sqrt(np.mean((k_est[late] - p_est[late]) ** 2))
    k_err = np.sqrt(np.mean((k_est[late] - truth[late]) ** 2))
    assert gap < 0.25 * k_err  # PF tracks the optimal filter far closer than the noise


@pytest.mark.parametrize("scheme", ["residual", "systematic", "stratified", "multinomial"])
def test_pf_tracks_with_every_scheme_and_threshold(scheme: str) -> None:
    m = _model(accel_std_mm_s2=50.0, meas_std_mm=0.02)
    truth, y = _linear_gaussian(800, 5)
    for ess in (1.0, 0.5):
        pf = ParticleFilter(m, 1000, np.random.default_rng(6),
                            PfSettings(resampling=scheme, ess_threshold=ess))
        est = np.array([pf.step(v, 0.001).mean_mm for v in y])
        assert np.sqrt(np.mean((est[100:] - truth[100:]) ** 2)) < 0.5 * 0.02


def test_pf_uniform_start_and_reproducible_from_seed() -> None:
    m = _model()
    a = ParticleFilter(m, 1000, np.random.default_rng(9), PfSettings(init_range_mm=0.4))
    assert a.x[0].min() >= -0.4 and a.x[0].max() <= 0.4 and np.std(a.x[0]) > 0.2
    assert np.allclose(np.exp(a.logw), 1e-3)
    b = ParticleFilter(m, 1000, np.random.default_rng(9), PfSettings(init_range_mm=0.4))
    ys = [0.1, 0.12, math.nan, 0.11]
    assert [a.step(v, 0.001) for v in ys] == [b.step(v, 0.001) for v in ys]


def test_pf_predict_only_on_nan_keeps_moving() -> None:
    m = _model(accel_std_mm_s2=1.0)
    pf = ParticleFilter(m, 500, np.random.default_rng(0))
    pf.x[0], pf.x[1] = 0.1, 2.0
    est = pf.step(math.nan, 0.01)
    assert not est.updated and est.mean_mm == pytest.approx(0.12, abs=1e-3)


def test_pf_reinit_keeps_the_predicted_rates() -> None:
    """Re-drawn around a measurement after a long stretch unseen, the cloud keeps the rates
    it was predicted with: the seam does not stop because the camera lost it."""
    pf = ParticleFilter(_model(accel_std_mm_s2=1.0), 1000, np.random.default_rng(7))
    pf.x[1] = 3.0
    pf.reinit(0.2)
    assert np.mean(pf.x[0]) == pytest.approx(0.2, abs=0.01)
    assert np.allclose(pf.x[1], 3.0)


def test_pf_head_motion_is_a_known_input() -> None:
    """A head move toward the gap lowers the deviation at once; the filter does not lag it."""
    m = _model(accel_std_mm_s2=20.0, meas_std_mm=0.01)
    pf = ParticleFilter(m, 1000, np.random.default_rng(1))
    for _ in range(1000):
        before = pf.step(0.2, 0.001)
    est = pf.step(0.1, 0.001, head_move_mm=0.1)
    assert est.prior_mean_mm == pytest.approx(before.mean_mm - 0.1, abs=0.002)
    assert est.mean_mm == pytest.approx(0.1, abs=0.005)
    assert abs(est.rate_mm_s - before.rate_mm_s) < 0.5  # the head move is not seam motion


def test_pf_recovers_when_the_weights_collapse() -> None:
    m = _model(accel_std_mm_s2=1.0, meas_std_mm=0.01, meas_dof=0.0)
    pf = ParticleFilter(m, 1000, np.random.default_rng(2), PfSettings(recover_frames=3))
    for _ in range(200):
        pf.step(0.0, 0.001)
    for _ in range(10):
        est = pf.step(0.5, 0.001)
    assert pf.recoveries >= 1
    assert est.mean_mm == pytest.approx(0.5, abs=0.02)


def test_vibration_mode_tracks_a_known_robot_mode() -> None:
    rng = np.random.default_rng(3)
    k = np.arange(2000)
    truth = 0.02 * np.sin(2 * np.pi * 25.0 * k / 1000.0)
    y = truth + rng.normal(0, 0.012, k.size)
    plain = _model(accel_std_mm_s2=100.0, meas_std_mm=0.012, meas_dof=0.0)
    vib = _model(accel_std_mm_s2=100.0, meas_std_mm=0.012, meas_dof=0.0,
                 vibration_hz=25.0, vibration_std_mm=0.015)
    err = {}
    for name, m in (("plain", plain), ("vib", vib)):
        kf = KalmanFilter(m)
        est = np.array([kf.step(v, 0.001).mean_mm for v in y])
        err[name] = np.sqrt(np.mean((est[500:] - truth[500:]) ** 2))
    assert err["vib"] < 0.6 * err["plain"]


@pytest.mark.parametrize("vibration_hz", [0.0, 25.0])
def test_the_compiled_step_applies_the_models_transition(vibration_hz: float) -> None:
    """Noise-free (a zero lookup table), the kernel's propagation is A(t) X less the head's
    move on x1, with A from the model: the record carries the model's own numbers."""
    m = _model(vibration_hz=vibration_hz, pos_std_mm=0.001)
    rng = np.random.default_rng(5)
    x = rng.normal(0.0, 0.1, (m.dim, 64))
    rec = np.zeros(RECORD_SIZE)
    dt = 0.0013
    m.step_record(dt, rec)
    bits = rng.integers(0, 65536, (6, 64), dtype=np.uint16)
    expected = m.transition_matrix(dt) @ x
    expected[0] -= 0.004
    kernels.propagate(x, bits, np.zeros_like(NORMAL_LUT_4096), 0.004, math.nan, rec)
    assert np.allclose(x, expected, rtol=0, atol=1e-15)


def test_the_kernels_noise_is_the_models_process_noise() -> None:
    """With the real lookup table, the spread one step adds to x1 and x2 is the model's Q
    (acceleration, position noise; no jumps)."""
    m = _model(accel_std_mm_s2=200.0, pos_std_mm=0.002)
    n = 200_000
    rng = np.random.default_rng(6)
    x = np.zeros((3, n))
    rec = np.zeros(RECORD_SIZE)
    m.step_record(0.002, rec)
    kernels.propagate(x, rng.integers(0, 65536, (4, n), dtype=np.uint16), NORMAL_LUT_4096,
                      0.0, math.nan, rec)
    q = m.process_covariance(0.002)
    assert np.var(x[0]) == pytest.approx(q[0, 0], rel=0.02)
    assert np.var(x[1]) == pytest.approx(q[1, 1], rel=0.02)
