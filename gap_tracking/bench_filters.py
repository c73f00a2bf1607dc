"""The filters' benchmarks: our particle filters per step, the peer libraries' (pfilter,
particles) on the same stream, our Kalman filter against filterpy's; and the timing
helpers every benchmark of ``gap-tracking bench`` uses.

A peer that is not installed is reported as None (``make bench`` installs them).
"""

from __future__ import annotations

import time
from typing import Any, Callable

import numpy as np

from gap_tracking.config import Config
from gap_tracking.estimation.filter_base import PfSettings
from gap_tracking.estimation.kalman import KalmanFilter
from gap_tracking.estimation.model import GapStateModel
from gap_tracking.estimation.particle_filter import ParticleFilter
from gap_tracking.estimation.rao_blackwell import RaoBlackwellParticleFilter


def per_call_us(fn: Callable[[], Any], reps: int) -> float:
    """Microseconds a call of ``fn``, over ``reps`` calls after one to warm up."""
    fn()  # warm-up (JIT compilation, caches)
    start = time.perf_counter()
    for _ in range(reps):
        fn()
    return (time.perf_counter() - start) / reps * 1e6


def best_of(fn: Callable[[], float], rounds: int) -> float:
    """The fastest of several rounds: the least disturbed by the other core's load."""
    return min(fn() for _ in range(rounds))


def stream(n: int, seed: int = 0) -> np.ndarray:
    """``n`` measurements (mm) of a 1.5 Hz sine seam, 0.012 mm noise, at 1000 frames/s."""
    rng = np.random.default_rng(seed)
    k = np.arange(n)
    return 0.3 * np.sin(2 * np.pi * 1.5 * k / 1000.0) + rng.normal(0.0, 0.012, n)


def bench_pf(config: Config, steps: int, rounds: int) -> dict[str, float]:
    """Our bootstrap PF step at N = 1000 and 10 000, and the Rao-Blackwellised one's at
    N = 100 (the default) and 1000 (the configured model and resampling). The first size
    of each runs ``steps`` steps, the larger a fifth of them."""
    out = {}
    ys = stream(steps + 1)
    for key, cls, sizes in (("pf", ParticleFilter, (1000, 10000)),
                            ("rbpf", RaoBlackwellParticleFilter, (100, 1000))):
        for n in sizes:
            count = steps if n == sizes[0] else max(steps // 5, 50)

            def run(cls: type = cls, n: int = n, count: int = count) -> float:
                pf = cls(GapStateModel.from_params(config.filter), n, np.random.default_rng(0),
                         PfSettings(resampling=config.filter.resampling))
                it = iter(ys)
                return per_call_us(lambda: pf.step(next(it), 1e-3), count)
            out[f"{key}_step_us_{n}"] = best_of(run, rounds)
    return out


def bench_peers_pf(steps: int) -> dict[str, Any]:
    """PF step of the peer libraries at N = 1000 (None when the library is missing)."""
    out: dict[str, Any] = {}
    ys = stream(steps + 1)
    try:
        import pfilter
        a = np.array([[1.0, 1e-3, 0.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
        rng = np.random.default_rng(0)
        pf = pfilter.ParticleFilter(
            prior_fn=lambda n: rng.uniform(-0.5, 0.5, (n, 3)),
            observe_fn=lambda x: x[:, :1],
            n_particles=1000,
            dynamics_fn=lambda x: x @ a.T,
            noise_fn=lambda x: x + rng.normal(0, 1, (len(x), 1)) * [5e-5, 0.1, 0.0],
            weight_fn=lambda hyp, y: pfilter.squared_error(hyp, y, sigma=0.02),
            resample_fn=pfilter.residual_resample)
        it = iter(ys)
        out["pfilter_pf_step_us_1000"] = per_call_us(lambda: pf.update(np.array([next(it)])),
                                                     max(steps // 10, 50))
    except ImportError:
        out["pfilter_pf_step_us_1000"] = None
    try:
        import particles
        from particles import distributions as dists
        from particles import state_space_models as ssm

        class RandomWalk(ssm.StateSpaceModel):  # 1-D: particles' own simplest model
            def PX0(self):  # noqa: N802 - the library's names
                return dists.Uniform(a=-0.5, b=0.5)

            def PX(self, t, xp):  # noqa: N802
                return dists.Normal(loc=xp, scale=0.002)

            def PY(self, t, xp, x):  # noqa: N802
                return dists.Normal(loc=x, scale=0.02)

        n_steps = max(steps // 5, 100)
        fk = ssm.Bootstrap(ssm=RandomWalk(), data=list(ys[:n_steps]))
        alg = particles.SMC(fk=fk, N=1000, resampling="residual", ESSrmin=1.0,
                            store_history=False, collect=None, verbose=False)
        start = time.perf_counter()
        alg.run()
        out["particles_pf_step_us_1000"] = (time.perf_counter() - start) / n_steps * 1e6
    except ImportError:
        out["particles_pf_step_us_1000"] = None
    return out


def bench_kf(config: Config, steps: int) -> dict[str, Any]:
    """Our KF against filterpy's on the same model and stream: time and accuracy."""
    model = GapStateModel.from_params(config.filter)
    rng = np.random.default_rng(5)
    k = np.arange(steps)
    truth = 0.3 * np.sin(2 * np.pi * 1.5 * k / 1000.0)
    ys = truth + rng.normal(0.0, 0.012, steps)
    kf = KalmanFilter(model)
    ours = np.array([kf.step(y, 1e-3).mean_mm for y in ys])
    kf.reset()
    it = iter(np.tile(ys, 3))
    out: dict[str, Any] = {"kf_step_us": per_call_us(lambda: kf.step(next(it), 1e-3), steps),
                           "kf_rmse_mm": float(np.sqrt(np.mean((ours - truth) ** 2)))}
    try:
        from filterpy.kalman import KalmanFilter as FpKalman
        fp = FpKalman(dim_x=3, dim_z=1)
        fp.F = model.transition_matrix(1e-3)
        fp.H = model.h[None, :]
        fp.Q = model.process_covariance(1e-3)
        fp.R = np.array([[model.measurement_variance()]])
        fp.P = np.diag([0.09, 1.0, 0.09])
        fp.x = np.zeros(3)
        est = []
        for y in ys:
            fp.predict()
            fp.update(np.array([y]))
            est.append(float(fp.x[0]))
        out["filterpy_kf_rmse_mm"] = float(np.sqrt(np.mean((np.array(est) - truth) ** 2)))
        out["kf_max_abs_diff_vs_filterpy_mm"] = float(np.max(np.abs(np.array(est) - ours)))

        def fp_step() -> None:
            fp.predict()
            fp.update(np.array([next(it)]))
        out["filterpy_kf_step_us"] = per_call_us(fp_step, steps)
    except ImportError:
        out["filterpy_kf_step_us"] = out["filterpy_kf_rmse_mm"] = None
    return out
