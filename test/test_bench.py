"""Benchmarks (pytest-benchmark). `make test` runs each once as a smoke test
(--benchmark-disable); `make bench` times them. Targets are reported, not asserted."""

import json

import numpy as np
import pytest

from conftest import run_cli
from gap_tracking.camera.renderer import IrCameraRenderer
from gap_tracking.config import Config
from gap_tracking.estimation.estimator import model_from
from gap_tracking.estimation.particle_filter import ParticleFilter
from gap_tracking.measurement.robust import GapMeasurer


@pytest.mark.parametrize("n", [1000, 10000])
def test_bench_pf_step(benchmark, config: Config, n: int) -> None:
    pf = ParticleFilter(model_from(config.filter), n, np.random.default_rng(0))
    est = benchmark(pf.step, 0.1, 1e-3)
    assert np.isfinite(est.mean_mm)


def test_bench_measurement(benchmark, config: Config) -> None:
    frame = IrCameraRenderer(config.camera, config.renderer, 1).render(0.1)
    m = GapMeasurer(config.camera, config.measurement)
    res = benchmark(m.measure, frame)
    assert res.valid and abs(res.deviation_mm - 0.1) < 0.05


def test_bench_render(benchmark, config: Config) -> None:
    r = IrCameraRenderer(config.camera, config.renderer, 1)
    frame = benchmark(r.render, 0.1)
    assert frame.shape == (config.camera.height_px, config.camera.width_px)


@pytest.mark.slow
def test_bench_cli_reports_figures_and_targets() -> None:
    doc = json.loads(run_cli("bench", "--quick", "--json", check=True).stdout)
    assert {"results", "ratios", "targets"} == set(doc)
    for key in ("pf_step_us_1000", "pf_step_us_10000", "measurement_us_per_frame",
                "offline_frames_per_s", "render_frames_per_s", "kf_step_us"):
        assert doc["results"][key] > 0
    assert set(doc["targets"]) == {"pf_step_us_1000", "pf_step_us_10000",
                                   "offline_frames_per_s", "render_frames_per_s"}
