"""The Rao-Blackwellised particle filter: exact where the model is linear and Gaussian,
robust where it is not, and the estimator's default."""

import math
from dataclasses import fields, replace

import numpy as np
import pytest

from gap_tracking.config import FilterParams
from gap_tracking.errors import ConfigError
from gap_tracking.estimation.estimator import FILTERS, GapEstimator
from gap_tracking.estimation.filter_base import PfSettings
from gap_tracking.estimation.kalman import KalmanFilter
from gap_tracking.estimation.model import GapStateModel
from gap_tracking.estimation.particle_filter import ParticleFilter
from gap_tracking.estimation.rao_blackwell import RaoBlackwellParticleFilter
from gap_tracking.estimation.resampling import SCHEMES

PERIOD = 1e-3


def _model(**overrides: float) -> GapStateModel:
    return GapStateModel.from_params(replace(FilterParams(), **overrides))


def _curved_seam(n: int, seed: int, noise_mm: float = 0.012):
    """The 0.3 mm, 1.5 Hz seam under white measurement noise."""
    t = np.arange(n) * PERIOD
    seam = 0.3 * np.sin(2 * math.pi * 1.5 * t)
    return seam, seam + np.random.default_rng(seed).normal(0.0, noise_mm, n)


def test_without_jumps_and_with_gaussian_noise_it_is_the_kalman_filter() -> None:
    """Nothing left to sample: every particle is the same Kalman filter, so the estimate is
    the KF's (same prior), to rounding, head moves and missing measurements included."""
    m = _model(meas_dof=0.0, jump_prob=0.0)
    rb = RaoBlackwellParticleFilter(m, 20, np.random.default_rng(0),
                                    PfSettings(init_range_mm=0.5, init_rate_mm_s=1.0))
    kf = KalmanFilter(m, init_std_mm=0.5 / math.sqrt(3), init_rate_std_mm_s=1.0 / math.sqrt(3))
    _, y = _curved_seam(600, 1)
    y[100:130] = np.nan
    for k, v in enumerate(y):
        head = 0.01 if k % 50 == 0 else 0.0
        a, b = rb.step(float(v), PERIOD, head), kf.step(float(v), PERIOD, head)
        assert a.mean_mm == pytest.approx(b.mean_mm, abs=1e-12)
        assert a.var_mm2 == pytest.approx(b.var_mm2, rel=1e-9)
        assert a.rate_mm_s == pytest.approx(b.rate_mm_s, abs=1e-9)


def test_the_student_t_likelihood_is_not_pulled_by_a_spatter_outlier() -> None:
    """One measurement 0.3 mm off: the KF on the same model moves toward it by its gain, the
    particles that drew a low precision for that frame take the weight, and the estimate
    barely moves."""
    m = _model(meas_dof=3.0, jump_prob=0.0)
    rb = RaoBlackwellParticleFilter(m, 200, np.random.default_rng(2))
    kf = KalmanFilter(_model(meas_dof=0.0, jump_prob=0.0))
    for _ in range(300):
        rb.step(0.05, PERIOD)
        kf.step(0.05, PERIOD)
    a, b = rb.step(0.35, PERIOD), kf.step(0.35, PERIOD)
    assert abs(b.mean_mm - 0.05) > 0.01
    assert abs(a.mean_mm - 0.05) < 0.3 * abs(b.mean_mm - 0.05)


def test_a_jump_is_followed_in_the_frames_it_shows() -> None:
    """With the jump component on, a 0.15 mm step is met within a few frames: the particles
    that took the jump widen their position variance and their predictive likelihood wins."""
    m = _model(jump_prob=0.002, meas_dof=0.0)
    rb = RaoBlackwellParticleFilter(m, 500, np.random.default_rng(3))
    rng = np.random.default_rng(4)
    for _ in range(300):
        rb.step(float(rng.normal(0.0, 0.012)), PERIOD)
    for _ in range(5):
        est = rb.step(float(0.15 + rng.normal(0.0, 0.012)), PERIOD)
    assert est.mean_mm == pytest.approx(0.15, abs=0.02)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [5, 6])
def test_on_a_curved_seam_it_beats_the_bootstrap_filter_with_a_tenth_of_its_particles(
        seed: int) -> None:
    """The default model (Student-t noise) in the estimator: 100 particles of Kalman filters
    against 1000 sampled states. The bootstrap filter's rates are samples, and their Monte
    Carlo noise is in its estimate; each particle's Kalman rate is exact."""
    seam, y = _curved_seam(3000, seed)
    err = {}
    for name, n in (("rao_blackwell", 100), ("bootstrap", 1000)):
        est = GapEstimator(replace(FilterParams(), algorithm=name, n_particles=n), PERIOD)
        pf = np.array([est.update(int(1e9 + k * 1e6), float(v)).pf_mm for k, v in enumerate(y)])
        err[name] = float(np.sqrt(np.nanmean((pf[300:] - seam[300:]) ** 2)))
    assert err["rao_blackwell"] < 0.5 * 0.012
    assert err["rao_blackwell"] < 0.95 * err["bootstrap"], err


def test_dropping_the_vibration_mode_keeps_what_each_particle_observes() -> None:
    vib = _model(vibration_hz=25.0, jump_prob=0.0)
    rb = RaoBlackwellParticleFilter(vib, 50, np.random.default_rng(7))
    k = np.arange(500)
    y = 0.1 + 0.02 * np.sin(2 * math.pi * 25.0 * k * PERIOD)
    for v in y:
        before = rb.step(float(v), PERIOD)
    seen = rb.x[0] + rb.x[3]
    seen_var = rb.p[0, 0] + 2 * rb.p[0, 3] + rb.p[3, 3]
    rb.drop_vibration(_model(jump_prob=0.0))
    assert rb.x.shape == (3, 50) and rb.p.shape == (3, 3, 50)
    assert np.allclose(rb.x[0], seen) and np.allclose(rb.p[0, 0], seen_var)
    after = rb.step(math.nan, PERIOD)
    assert after.prior_mean_mm == pytest.approx(before.mean_mm + PERIOD * before.rate_mm_s,
                                                abs=1e-3)


def test_reinit_keeps_each_particles_rate() -> None:
    rb = RaoBlackwellParticleFilter(_model(), 30, np.random.default_rng(8))
    rb.x[1] = 3.0
    rb.p[1, 1] = 0.25
    rb.reinit(0.2)
    assert np.allclose(rb.x[0], 0.2) and np.allclose(rb.x[1], 3.0)
    assert np.allclose(rb.p[1, 1], 0.25) and np.all(rb.p[0, 0] > 0)


def test_the_estimator_runs_either_filter_and_the_config_refuses_another() -> None:
    params = FilterParams()
    assert params.algorithm == "rao_blackwell"
    assert isinstance(GapEstimator(params, PERIOD).pf, RaoBlackwellParticleFilter)
    boot = GapEstimator(replace(params, algorithm="bootstrap"), PERIOD)
    assert isinstance(boot.pf, ParticleFilter)
    algorithm = next(f for f in fields(FilterParams) if f.name == "algorithm")
    assert set(algorithm.metadata["choices"]) == set(FILTERS)
    resampling = next(f for f in fields(FilterParams) if f.name == "resampling")
    assert set(resampling.metadata["choices"]) == set(SCHEMES)
    with pytest.raises(ConfigError, match="algorithm must be one of"):
        replace(params, algorithm="kalman")
