"""``gap-tracking bench``: the performance suite, figures and ratios.

Everything here times the ROS-free cores on this machine; the graph's
latency is measured by ``gap-tracking launch`` and reported in its summary.
Peers (pfilter, particles, filterpy) are timed when installed
(``make bench`` installs them) and reported as missing otherwise.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from gap_tracking.bench_filters import bench_kf, bench_peers_pf, bench_pf, per_call_us, stream
from gap_tracking.camera.renderer import IrCameraRenderer
from gap_tracking.camera.scenarios import get_scenario
from gap_tracking.camera.synth import synthesize, write_scenario_bag
from gap_tracking.config import Config, load_config
from gap_tracking.estimation.compensator import FeatureTracker, FilterView
from gap_tracking.estimation.estimator import GapEstimator, load_compensator
from gap_tracking.measurement.reference import measure_reference
from gap_tracking.measurement.robust import GapMeasurer

TARGETS = {
    "pf_step_us_1000": 30.0,        # PF step at N = 1000
    "pf_step_us_10000": 1000.0,     # 10 000 particles inside one 1 ms frame
    "offline_frames_per_s": 10000.0,
    "render_frames_per_s": 1000.0,  # faster than the camera
}


def bench_render(config: Config, frames: int) -> dict[str, float]:
    """Synthetic camera frames per second (one core)."""
    r = IrCameraRenderer(config.camera, config.renderer, 1)
    us = per_call_us(lambda: r.render(0.1), frames)
    # Closed loop: the head-independent part rendered ahead, the rest at the exposure.
    ahead = [r.prepare() for _ in range(frames + 1)]
    it = iter(ahead)
    finish_us = per_call_us(lambda: r.finish_background(*next(it), 0.1), frames)
    return {"render_us_per_frame": us, "render_frames_per_s": 1e6 / us,
            "render_closed_loop_us_per_frame": finish_us}


def bench_measurement(config: Config, frames: int, rounds: int = 3) -> dict[str, float]:
    """Production and reference measurement cost per frame; the production one also
    without the plates' step (``edge_step_frames`` 0), in rounds taken in turn with it,
    so the two see the same machine."""
    r = IrCameraRenderer(config.camera, config.renderer, 2)
    images = [r.render(float(d)) for d in np.linspace(-0.25, 0.25, 64)]
    m = GapMeasurer(config.camera, config.measurement)
    plain = GapMeasurer(config.camera, dataclasses.replace(config.measurement,
                                                           edge_step_frames=0))
    it = iter(range(10**9))
    robust, without = math.inf, math.inf
    for _ in range(rounds):
        robust = min(robust, per_call_us(lambda: m.measure(images[next(it) % 64]), frames))
        without = min(without, per_call_us(lambda: plain.measure(images[next(it) % 64]),
                                           frames))
    ref = per_call_us(lambda: measure_reference(images[next(it) % 64], config.camera,
                                                config.reference), frames)
    return {"measurement_us_per_frame": robust,
            "measurement_without_edge_step_us_per_frame": without,
            "reference_measurement_us_per_frame": ref}


def bench_vibration(config: Config, frames: int) -> dict[str, float]:
    """The searches for a robot vibration mode, per frame: the quick looks on a plain
    1.5 Hz seam under noise (they run on every weld until a mode is found), the 256-frame
    spectra on the same seam with a 25 Hz, 0.02 mm mode (they always run; seeing a mode
    is their costly case). Averaged over all frames and over the frames
    that look (their mean): a look is what one frame may cost the estimator on top of
    its filter step."""
    from gap_tracking.estimation.quick_look import QuickLook
    from gap_tracking.estimation.vibration import VibrationFinder
    p = config.filter
    period = config.camera.period_s
    plain = stream(frames, seed=6)
    vibrating = plain + 0.02 * np.sin(2 * np.pi * 25.0 * np.arange(frames) * period)
    out: dict[str, float] = {}
    for name, search, y in (
            ("quick_look", QuickLook(period, p.vibration_first_window_frames, 8,
                                     p.vibration_min_hz, p.vibration_max_hz), plain),
            ("spectrum", VibrationFinder(period, p.vibration_window_frames, 32,
                                         p.vibration_min_hz, p.vibration_max_hz,
                                         p.vibration_snr, confirm=1), vibrating)):
        costs = np.empty(frames)
        for i, v in enumerate(y):
            start = time.perf_counter()
            search.add(float(v))
            costs[i] = time.perf_counter() - start
        looking = costs[search.window - 1::search.every]  # the frames that looked
        out[f"vibration_{name}_us_per_frame"] = float(costs.mean() * 1e6)
        out[f"vibration_{name}_us_per_look"] = float(looking.mean() * 1e6)
    return out


def _until(when: float) -> None:
    """Wait until perf_counter() reaches ``when`` (sleep, then spin the last 0.3 ms)."""
    ahead = when - time.perf_counter()
    if ahead > 3e-4:
        time.sleep(ahead - 3e-4)
    while time.perf_counter() < when:
        pass


def bench_estimator_tail(config: Config, frames: int) -> dict[str, float]:
    """The estimator's cost per frame as a node runs it (no Kalman baseline, the
    vibration looks in their worker process), its tail included: a 1.5 Hz seam under
    noise with a 25 Hz, 0.02 mm vibration and 1 % of the frames without a measurement,
    so the mode is found and the searches that keep and refine it run. A frame's cost
    beyond the camera's period is a frame the tracker is late on. Frames come at the
    camera's rate (the worker keeps up with a camera, not with a loop run flat out).
    Beside it the same with the looks inline, on the frame path (as offline runs
    them)."""
    period = config.camera.period_s
    k = np.arange(frames)
    y = stream(frames, seed=7) + 0.02 * np.sin(2 * np.pi * 25.0 * k * period)
    y[np.random.default_rng(7).random(frames) < 0.01] = np.nan
    comp, _ = load_compensator(config)
    out: dict[str, float] = {}
    for name, apart in (("estimator", True), ("estimator_inline", False)):
        est = GapEstimator(dataclasses.replace(config.filter, run_kf=False), period, comp,
                           config.compensator, looks_apart=apart)
        est.update(1, float(y[0]))  # warm-up: the compiled kernels
        costs = np.empty(frames - 1)
        begun = time.perf_counter()
        for i in range(1, frames):
            _until(begun + i * period)  # frames as a camera sends them
            start = time.perf_counter()
            est.update(1 + round(i * period * 1e9), float(y[i]))
            costs[i - 1] = time.perf_counter() - start
        if est.vibration is None and est.vibrations_lost == 0:  # the costly case not measured
            raise RuntimeError("bench_estimator_tail: the estimator found no vibration mode")
        if apart:
            out["estimator_frames_waiting_for_looks"] = est.looks.waits if est.looks else 0
        est.close()
        costs *= 1e6
        out.update({f"{name}_us_per_frame_p50": float(np.median(costs)),
                    f"{name}_us_per_frame_p99": float(np.percentile(costs, 99)),
                    f"{name}_us_per_frame_max": float(costs.max()),
                    f"{name}_share_of_frames_over_period": float(np.mean(costs > period * 1e6))})
    return out


def bench_offline(config: Config, frames: int) -> dict[str, float]:
    """Measurement + PF + BP per frame, frames in memory (no bag I/O), one core."""
    scenario = get_scenario("sine")
    images = [f.image for f, _ in zip(synthesize(scenario, config), range(frames))]
    comp, _ = load_compensator(config)
    m = GapMeasurer(config.camera, config.measurement)
    params = config.filter
    from dataclasses import replace
    est = GapEstimator(replace(params, run_kf=False), config.camera.period_s, comp,
                       config.compensator)
    m.measure(images[0])
    est.update(1, 0.0)
    start = time.perf_counter()
    for k, image in enumerate(images):
        est.update(2 + k * 1_000_000, m.measure(image).deviation_mm)
    elapsed = time.perf_counter() - start
    bp_us = math.nan
    if comp is not None:
        ft = FeatureTracker(comp.features)
        x = ft(FilterView(0.1, 0.01, 1.0, 0.1, 0.11))
        bp_us = per_call_us(lambda: comp.correction(x), 2000)
    return {"offline_frames_per_s": len(images) / elapsed,
            "offline_us_per_frame": elapsed / len(images) * 1e6, "bp_us_per_frame": bp_us}


def bench_bag_to_result(config: Config) -> dict[str, float]:
    """``offline`` from a bag on disk to a run bag (``sine``, 3000 frames; the
    rendering not timed, the kernels loaded before the clock): with ``--results-only``
    (what the tracker publishes and the truth) and as ``offline`` records by default
    (the paper's reference measurement and the Kalman baseline beside every frame)."""
    import tempfile

    from gap_tracking.pipeline import run_offline
    comp, _ = load_compensator(config)
    out: dict[str, float] = {}
    with tempfile.TemporaryDirectory(prefix="gap-bench-bag-") as tmp:
        bag = Path(tmp) / "bag"
        write_scenario_bag(get_scenario("sine"), config, bag, progress=False)
        for name, only in (("bag_to_result", True), ("offline_default", False)):
            summary = run_offline(bag, Path(tmp) / name, config, comp, progress=False,
                                  results_only=only)
            out[f"{name}_frames_per_s"] = summary["frames_per_s"]
    return out


def bench_regress(bags: int) -> dict[str, float]:
    """``regress`` throughput: ``bags`` rendered step bags (2000 frames each, rendering
    not timed), offline, no cache; one worker, then two local worker processes."""
    import tempfile

    from gap_tracking.regress.runner import run_suite
    from gap_tracking.regress.suite import load_suite
    out: dict[str, float] = {}
    with tempfile.TemporaryDirectory(prefix="gap-bench-regress-") as tmp:
        root = Path(tmp)
        config = load_config()
        for k in range(bags):
            write_scenario_bag(get_scenario("step"), config, root / f"b{k}", seed=4000 + k,
                               progress=False)
        (root / "suite.yaml").write_text(
            "defaults: {expect: {frames.count: {min: 1}}}\ncases:\n" +
            "".join(f"  - {{bag: b{k}}}\n" for k in range(bags)))
        cases = load_suite(root / "suite.yaml").cases
        for workers in (1, 2):
            start = time.perf_counter()
            results = run_suite(cases, None, workers=workers)
            elapsed = time.perf_counter() - start
            frames = sum(r.metrics["frames.count"] for r in results)
            out[f"regress_bags_per_s_{workers}w"] = len(results) / elapsed
            out[f"regress_frames_per_s_per_worker_{workers}w"] = frames / elapsed / workers
    return out


def run_bench(config: Config, quick: bool = False, progress: bool = True) -> dict[str, Any]:
    """Run every benchmark; returns the figures, the targets and their ratios."""
    steps = 1000 if quick else 5000
    rounds = 2 if quick else 3
    results: dict[str, Any] = {}
    stages = [("render", lambda: bench_render(config, 300 if quick else 1000)),
              ("measurement", lambda: bench_measurement(config, 500 if quick else 3000)),
              ("particle filter", lambda: bench_pf(config, steps, rounds)),
              ("peer particle filters", lambda: bench_peers_pf(steps)),
              ("Kalman filter vs filterpy", lambda: bench_kf(config, steps)),
              ("vibration searches", lambda: bench_vibration(config, 2000 if quick else 6000)),
              ("estimator per frame, its tail",
               lambda: bench_estimator_tail(config, 2000 if quick else 6000)),
              ("offline cores", lambda: bench_offline(config, 1000 if quick else 3000)),
              ("bag to result", lambda: bench_bag_to_result(config)),
              ("regression suite throughput", lambda: bench_regress(2 if quick else 6))]
    for i, (name, fn) in enumerate(stages, 1):
        if progress:
            print(f"[{i}/{len(stages)}] {name} ...", file=sys.stderr, flush=True)
        results.update(fn())
    ratios = {}
    ours = results["pf_step_us_1000"]
    for peer in ("pfilter_pf_step_us_1000", "particles_pf_step_us_1000"):
        if results.get(peer):
            ratios[f"{peer.split('_')[0]}_over_ours"] = results[peer] / ours
    ratios["bag_to_result_over_chain_in_memory"] = (results["bag_to_result_frames_per_s"]
                                                    / results["offline_frames_per_s"])
    ratios["regress_2w_over_1w_bags_per_s"] = (results["regress_bags_per_s_2w"]
                                               / results["regress_bags_per_s_1w"])
    ratios["measurement_over_without_edge_step"] = (
        results["measurement_us_per_frame"]
        / results["measurement_without_edge_step_us_per_frame"])
    ratios["vibration_spectrum_look_over_frame_period"] = (
        results["vibration_spectrum_us_per_look"] / (config.camera.period_s * 1e6))
    ratios["estimator_p99_over_frame_period"] = (
        results["estimator_us_per_frame_p99"] / (config.camera.period_s * 1e6))
    if results.get("filterpy_kf_step_us"):
        ratios["filterpy_kf_over_ours"] = results["filterpy_kf_step_us"] / results["kf_step_us"]
    targets = {}
    for key, target in TARGETS.items():
        value = results[key]
        better = value >= target if key.endswith("per_s") else value <= target
        targets[key] = {"value": value, "target": target, "met": bool(better)}
    return {"results": results, "ratios": ratios, "targets": targets}


def format_bench(report: dict[str, Any]) -> str:
    """The human-readable report."""
    lines = ["figure                                         value"]
    for key, value in report["results"].items():
        text = "not installed" if value is None else f"{value:,.2f}"
        lines.append(f"  {key:<44} {text}")
    lines.append("ratios (peer time / our time; bag to result over the chain in memory; "
                 "regress: two workers' bags/s over one's; measurement: with the plates' "
                 "step over without; a spectrum's look and the estimator's 99th-percentile "
                 "frame over the camera's frame period)")
    for key, value in report["ratios"].items():
        lines.append(f"  {key:<44} {value:,.2f}x")
    lines.append("targets")
    for key, t in report["targets"].items():
        mark = "met" if t["met"] else "NOT met"
        lines.append(f"  {key:<44} {t['value']:,.1f} (target {t['target']:,.0f}): {mark}")
    return "\n".join(lines)
