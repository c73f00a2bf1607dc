"""Benchmarks (pytest-benchmark). `make test` runs each once as a smoke test
(--benchmark-disable); `make bench` times them. Targets are reported, not asserted."""

import json

import numpy as np
import pytest

from conftest import run_cli
from gap_tracking.camera.renderer import IrCameraRenderer
from gap_tracking.config import Config
from gap_tracking.estimation.model import GapStateModel
from gap_tracking.estimation.particle_filter import ParticleFilter
from gap_tracking.measurement.robust import GapMeasurer


@pytest.mark.parametrize("n", [1000, 10000])
def test_bench_pf_step(benchmark, config: Config, n: int) -> None:
    pf = ParticleFilter(GapStateModel.from_params(config.filter), n, np.random.default_rng(0))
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
    for key in ("pf_step_us_1000", "pf_step_us_10000", "rbpf_step_us_100",
                "measurement_us_per_frame", "measurement_without_edge_step_us_per_frame",
                "offline_frames_per_s", "render_frames_per_s",
                "kf_step_us", "regress_bags_per_s_1w", "regress_frames_per_s_per_worker_2w",
                "vibration_quick_look_us_per_frame", "vibration_quick_look_us_per_look",
                "vibration_spectrum_us_per_frame", "vibration_spectrum_us_per_look",
                "estimator_us_per_frame_p50", "estimator_us_per_frame_p99",
                "estimator_us_per_frame_max"):
        assert doc["results"][key] > 0
    assert doc["results"]["estimator_us_per_frame_p50"] \
        <= doc["results"]["estimator_us_per_frame_p99"] \
        <= doc["results"]["estimator_us_per_frame_max"]
    assert 0.0 <= doc["results"]["estimator_share_of_frames_over_period"] <= 1.0
    assert doc["ratios"]["estimator_p99_over_frame_period"] > 0
    assert doc["ratios"]["measurement_over_without_edge_step"] > 0
    assert doc["ratios"]["vibration_spectrum_look_over_frame_period"] > 0
    assert set(doc["targets"]) == {"pf_step_us_1000", "pf_step_us_10000",
                                   "offline_frames_per_s", "render_frames_per_s"}


# The nodes' wire path against rclpy's message objects, per message: what the
# raw subscriptions and byte publishing save on each of the ~12 messages a
# frame costs the graph (README, "Real time").
def _rclpy_pose_bytes(stamp_ns: int, y_m: float, var_m2: float) -> bytes:
    from geometry_msgs.msg import PoseWithCovarianceStamped
    from rclpy.serialization import serialize_message
    msg = PoseWithCovarianceStamped()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    msg.header.frame_id = "camera"
    msg.pose.pose.position.y = y_m
    msg.pose.pose.orientation.w = 1.0
    cov = [0.0] * 36
    cov[7] = var_m2
    msg.pose.covariance = cov
    return serialize_message(msg)


@pytest.mark.parametrize("path", ["rclpy", "wire"])
def test_bench_encode_estimate(benchmark, path: str) -> None:
    from gap_tracking import wire
    encode = _rclpy_pose_bytes if path == "rclpy" else \
        (lambda s, y, v: wire.pose_with_covariance_stamped(s, "camera", y, v))
    raw = benchmark(encode, 1_700_000_000_001_000_000, 1e-4, 1e-10)
    assert wire.read_pose_y(raw) == (1_700_000_000_001_000_000, "camera", 1e-4)


@pytest.mark.parametrize("path", ["rclpy", "wire"])
def test_bench_decode_estimate(benchmark, path: str) -> None:
    from geometry_msgs.msg import PoseWithCovarianceStamped
    from rclpy.serialization import deserialize_message
    from gap_tracking import wire
    raw = _rclpy_pose_bytes(1_700_000_000_001_000_000, 1e-4, 1e-10)
    decode = (lambda b: deserialize_message(b, PoseWithCovarianceStamped).pose.pose.position.y) \
        if path == "rclpy" else (lambda b: wire.read_pose_y(b)[2])
    assert benchmark(decode, raw) == 1e-4
