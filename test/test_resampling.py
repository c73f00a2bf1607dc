"""Resampling schemes: one signature, the counts each promises."""

import numpy as np
import pytest

from gap_tracking.estimation.resampling import SCHEMES, resample


def _weights(n: int, seed: int = 0) -> np.ndarray:
    w = np.random.default_rng(seed).gamma(0.5, size=n)
    return w / w.sum()


@pytest.mark.parametrize("name", sorted(SCHEMES))
def test_every_scheme_returns_n_valid_indices(name: str) -> None:
    w = _weights(500)
    idx = resample(name, w, np.random.default_rng(1))
    assert idx.shape == (500,) and idx.dtype.kind == "i"
    assert idx.min() >= 0 and idx.max() < 500
    assert w[idx].mean() > w.mean()  # heavy particles are preferred


@pytest.mark.parametrize("name", sorted(SCHEMES))
def test_counts_are_unbiased(name: str) -> None:
    w = _weights(50, seed=3)
    rng = np.random.default_rng(4)
    counts = np.zeros(50)
    reps = 2000
    for _ in range(reps):
        counts += np.bincount(resample(name, w, rng), minlength=50)
    assert np.allclose(counts / reps, 50 * w, atol=0.15)


def test_residual_keeps_the_deterministic_part_exactly() -> None:
    w = _weights(1000, seed=5)
    floor = np.floor(1000 * w).astype(int)
    for seed in range(20):
        counts = np.bincount(resample("residual", w, np.random.default_rng(seed)), minlength=1000)
        assert np.all(counts >= floor)
        assert counts.sum() == 1000
        assert (counts - floor).sum() == 1000 - floor.sum()


def test_residual_with_exact_multiples_is_deterministic() -> None:
    w = np.array([0.5, 0.25, 0.25, 0.0])
    assert np.array_equal(resample("residual", w, np.random.default_rng(0)), [0, 0, 1, 2])


@pytest.mark.parametrize("scheme", ["systematic", "stratified"])
def test_low_variance_schemes_stay_within_one_of_n_w(scheme: str) -> None:
    w = _weights(300, seed=6)
    counts = np.bincount(resample(scheme, w, np.random.default_rng(7)), minlength=300)
    slack = 1 if scheme == "systematic" else 2
    assert np.all(np.abs(counts - 300 * w) <= slack + 1e-9)
