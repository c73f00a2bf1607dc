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


@pytest.mark.slow
@pytest.mark.parametrize("n", [1000, 10000])
def test_bench_pf_step(benchmark, config: Config, n: int) -> None:
    pf = ParticleFilter(GapStateModel.from_params(config.filter), n, np.random.default_rng(0))
    est = benchmark(pf.step, 0.1, 1e-3)
    assert np.isfinite(est.mean_mm)


@pytest.mark.slow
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
                "estimator_us_per_frame_max", "estimator_inline_us_per_frame_p99",
                "bag_to_result_frames_per_s", "offline_default_frames_per_s"):
        assert doc["results"][key] > 0
    assert doc["results"]["estimator_us_per_frame_p50"] \
        <= doc["results"]["estimator_us_per_frame_p99"] \
        <= doc["results"]["estimator_us_per_frame_max"]
    assert 0.0 <= doc["results"]["estimator_share_of_frames_over_period"] <= 1.0
    assert doc["ratios"]["estimator_p99_over_frame_period"] > 0
    assert doc["ratios"]["bag_to_result_over_chain_in_memory"] > 0
    assert doc["results"]["estimator_frames_waiting_for_looks"] >= 0
    assert doc["ratios"]["measurement_over_without_edge_step"] > 0
    assert doc["ratios"]["vibration_spectrum_look_over_frame_period"] > 0
    assert set(doc["targets"]) == {"pf_step_us_1000", "pf_step_us_10000",
                                   "offline_frames_per_s", "render_frames_per_s"}


# The nodes' wire path against rclpy's message objects, per message: what the
# raw subscriptions and byte publishing save on each of the ~12 messages a
# frame costs the graph (docs/benchmarks.md, "The graph on the wall clock").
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


def test_the_wakeup_floor_is_measured_under_the_scheduling_asked() -> None:
    """The machine's floor: 300 wake-ups 1 ms apart, how late each was; under SCHED_FIFO
    where this process may use it (root here), or said to be normal."""
    import subprocess
    import sys
    for spec in ("", "fifo:10"):
        out = subprocess.run([sys.executable, "-m", "gap_tracking.realtime", "floor", "0.3",
                              *([spec] if spec else [])], capture_output=True, text=True,
                             check=True).stdout
        floor = json.loads(out)
        assert floor["wakeups"] == 300
        assert 0.0 <= floor["p50_ms"] <= floor["p99_ms"] <= floor["p999_ms"] <= floor["max_ms"]
        assert floor["scheduling"] in ((spec or "normal"), "normal")
    bad = subprocess.run([sys.executable, "-m", "gap_tracking.realtime", "flor", "1"],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and "usage" in bad.stderr


def test_the_worst_of_repeated_runs_is_each_figure_at_its_worst() -> None:
    from gap_tracking.graph_bench import worst_of

    def run(p99: float, mx: float, dropped: int, floor: float) -> dict:
        return {"latency": {"p50_ms": 0.5, "p99_ms": p99, "max_ms": mx}, "dropped": dropped,
                "floor": {"p99_ms": floor}}
    failed = {"error": "x", "returncode": 1}
    worst = worst_of([run(1.1, 3.0, 0, 0.05), run(2.9, 2.0, 4, 0.4), failed])
    assert worst == {"runs": 3, "failed": 1, "p99_ms": 2.9, "max_ms": 3.0, "dropped": 4,
                     "floor_p99_ms": 0.4}
    loop = worst_of([{"latency": {"p99_ms": 1.0, "max_ms": 2.0}, "beam_on_gap": 0.995},
                     {"latency": {"p99_ms": 0.9, "max_ms": 1.0}, "beam_on_gap": 0.97}])
    assert loop["beam_on_gap"] == 0.97 and "dropped" not in loop


@pytest.mark.slow
@pytest.mark.graph
def test_bench_graph_repeats_a_deployment_and_gives_the_worst() -> None:
    """``bench --graph --deployment single --loops 1 --repeat 2 --floor-s 0.5``: each run
    with the machine's floor beside it (500 wake-ups), then the worst of the two."""
    out = run_cli("bench", "--graph", "--deployment", "single", "--loops", "1", "--repeat",
                  "2", "--floor-s", "0.5", check=True, timeout=900).stdout
    assert "deployment single" in out
    for kind in ("replay 1", "replay 2", "closed_loop 1", "closed_loop 2"):
        assert f"  {kind}: latency" in out, kind
    assert out.count("the machine's floor, the same scheduling") == 4
    assert "replay: worst of 2: p99" in out and "closed_loop: worst of 2: p99" in out


def test_the_tail_account_times_the_collectors_passes_and_counts_faults() -> None:
    """Passes of the garbage collector made while counting are timed, by generation;
    memory touched for the first time shows as minor page faults."""
    import gc

    import numpy as np

    from gap_tracking.realtime import TailAccount
    tail = TailAccount()
    tail.start()
    for _ in range(3):
        a = []
        a.append(a)  # a cycle only the collector frees
        gc.collect()
    np.ones(8_000_000).sum()  # 64 MB touched
    tail.stop()
    gc.collect()  # after stop: not counted
    assert tail.passes[2] == 3 and len(tail.gc_ms) == 3 and min(tail.gc_ms) >= 0.0
    assert tail.usage["minflt"] > 0  # fewer than 64 MB / 4 kB where huge pages back it
    line = tail.line()
    assert line.startswith("tail causes while streaming: gc 3 passes (generation 2: 3)")
    assert "page faults" in line and "involuntary" in line
