"""Never move on what was not seen: the estimator and the command law, property-tested.

ROS-free: the cores the nodes call. For any stream of measurements (valid,
NaN, outliers, huge values, stamp gaps, repeated or backwards stamps), every
command is finite and inside its limits, and once nothing has been seen for
longer than the coast time the setpoint brakes and then stays where it is.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import REPO

from gap_tracking.command.controller import OffsetController
from gap_tracking.config import Config, load_config
from gap_tracking.errors import GapTrackingError
from gap_tracking.estimation.estimator import GapEstimator

MS = 1_000_000
VALUES = st.one_of(st.floats(-0.6, 0.6), st.just(math.nan),
                   st.sampled_from([1e6, -1e6, 5.0, 1e300, math.inf, -math.inf]))
STEPS = st.sampled_from([1, 1, 1, 1, 2, 0, -3, 40, 250])  # ms; 0 and < 0: repeated, backwards


def _braking_s(config: Config) -> float:
    c = config.command
    return c.max_velocity_mm_s / c.max_accel_mm_s2 + 0.002


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(stream=st.lists(st.tuples(STEPS, VALUES), min_size=20, max_size=300))
def test_commands_stay_inside_the_limits_and_still_when_unobserved(
        config: Config, stream: list) -> None:
    est = GapEstimator(config.filter, config.camera.period_s)
    ctl = OffsetController(config.command)
    c = config.command
    t = 1_000 * MS
    last_ok_t = None  # the last stamp the controller accepted
    last_v = last_x = 0.0
    last_valid_ns = None
    held_at = None
    for step_ms, y in stream:
        t += step_ms * MS
        try:
            e = est.update(t, y, 0.0)
        except GapTrackingError:  # a repeated or backwards stamp: the node rejects it
            continue
        if abs(y) <= config.filter.max_abs_measurement_mm:
            last_valid_ns = t
        cmd = ctl.update_path(e.path_mm, t)
        assert math.isfinite(cmd.velocity_mm_s) and math.isfinite(cmd.offset_mm)
        assert abs(cmd.velocity_mm_s) <= c.max_velocity_mm_s + 1e-9
        assert abs(cmd.offset_mm) <= c.max_offset_mm + 1e-12
        if last_ok_t is not None:
            dt = min((t - last_ok_t) * 1e-9, 0.1)
            assert abs(cmd.velocity_mm_s - last_v) <= c.max_accel_mm_s2 * dt + 1e-6
            assert abs(cmd.offset_mm - last_x) <= c.max_velocity_mm_s * dt + 1e-9
        unobserved_s = math.inf if last_valid_ns is None else (t - last_valid_ns) * 1e-9
        if unobserved_s > config.filter.coast_s:
            assert math.isnan(e.estimate_mm) and e.estimate_var_mm2 == math.inf
        if unobserved_s > config.filter.coast_s + _braking_s(config):
            held_at = cmd.offset_mm if held_at is None else held_at
            assert cmd.offset_mm == held_at and cmd.velocity_mm_s == 0.0
        else:
            held_at = None
        last_ok_t, last_v, last_x = t, cmd.velocity_mm_s, cmd.offset_mm


def test_a_stream_without_a_valid_measurement_never_moves(config: Config) -> None:
    """The real coaxial video case: no frame shows a gap, so nothing is commanded."""
    est = GapEstimator(config.filter, config.camera.period_s)
    ctl = OffsetController(config.command)
    for k in range(600):
        e = est.update((k + 1) * MS, math.nan, 0.0)
        assert math.isnan(e.estimate_mm)
        cmd = ctl.update_path(e.path_mm, (k + 1) * MS)
        assert cmd.offset_mm == 0.0 and cmd.velocity_mm_s == 0.0


def test_after_a_long_occlusion_the_filter_starts_over_at_the_measurement(
        config: Config) -> None:
    est = GapEstimator(config.filter, config.camera.period_s)
    k = 0
    for k in range(1, 200):
        est.update(k * MS, 0.1, 0.0)
    coast_ms = config.filter.coast_s * 1e3
    for k in range(200, 400):  # 200 ms unseen: valid while coasting, then NaN
        e = est.update(k * MS, math.nan, 0.0)
        assert math.isnan(e.estimate_mm) == (k - 199 > coast_ms)
    n = config.filter.reacquire_frames
    again = [est.update(k * MS, -0.3, 0.0) for k in range(400, 400 + n)]  # elsewhere
    assert all(math.isnan(e.estimate_mm) for e in again[:-1])  # not yet: n must agree
    assert abs(again[-1].pf_mm + 0.3) < 0.05
    within = [est.update(k * MS, math.nan, 0.0).estimate_mm for k in range(400 + n, 420)]
    assert np.all(np.isfinite(within))  # coasting on the new track, up to coast_s


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_coasting_through_a_gap_the_seam_goes_on_curving(config: Config, seed: int) -> None:
    """A 1.5 Hz seam (0.3 mm) loses its measurements for 30 frames where it curves most:
    coasting on the curvature the filter's rate showed before (``coast_curve_frames``)
    is closer to the seam than the paper's straight line, over the gap and at its end;
    with no gap the two are the same filter."""
    t = np.arange(1200) * 1e-3
    seam = 0.3 * np.sin(2 * math.pi * 1.5 * t)
    y = seam + np.random.default_rng(seed).normal(0, 0.012, t.size)
    gap = slice(833, 863)  # the crest: 26.6 mm/s^2
    errors = {}
    for frames in (0, config.filter.coast_curve_frames):
        for hole in (False, True):
            est = GapEstimator(replace(config.filter, coast_curve_frames=frames), 1e-3)
            z = y.copy()
            if hole:
                z[gap] = np.nan
            errors[frames, hole] = np.array(
                [est.update((k + 1) * MS, float(v)).pf_mm for k, v in enumerate(z)]) - seam
    curved, straight = errors[config.filter.coast_curve_frames, True], errors[0, True]
    rms = lambda e: math.sqrt(np.mean(e[gap] ** 2))  # noqa: E731
    assert rms(curved) < 0.9 * rms(straight)
    assert abs(curved[gap.stop - 1]) < 0.85 * abs(straight[gap.stop - 1])
    assert np.array_equal(errors[0, False], errors[config.filter.coast_curve_frames, False])


FOLLOW = 3.0  # filter.accel_follow_ratio for a strongly curved seam (off by default)


@pytest.mark.slow
@pytest.mark.parametrize("seam_hz, amplitude_mm", [(3.0, 0.3), (5.0, 0.1)])
def test_a_seam_curving_faster_than_the_model_is_followed(config: Config, seam_hz: float,
                                                          amplitude_mm: float) -> None:
    """A seam curving at 3 Hz (0.3 mm: 107 mm/s^2) or 5 Hz (0.1 mm: 99 mm/s^2), beyond the
    configured acceleration noise (60 mm/s^2): with the noise fixed the filter lags the
    curves and is worse than the raw measurement; with the noise following the seam's
    acceleration (``accel_follow_ratio`` 3) it is well under it. On the 1.5 Hz seam
    (27 mm/s^2) the configured noise is kept."""
    t = np.arange(4000) * 1e-3
    rng = np.random.default_rng(3)
    rms = {}
    for hz, amp in ((seam_hz, amplitude_mm), (1.5, 0.3)):
        seam = amp * np.sin(2 * math.pi * hz * t)
        y = seam + rng.normal(0, 0.012, t.size)
        for ratio in (0.0, FOLLOW):
            est = GapEstimator(replace(config.filter, accel_follow_ratio=ratio), 1e-3)
            e = np.array([est.update((k + 1) * MS, float(v)).pf_mm for k, v in enumerate(y)])
            rms[hz, ratio] = math.sqrt(np.mean((e - seam)[500:] ** 2)) / 0.012
            if hz == 1.5 and ratio > 0:
                assert est.curve.accel_std_mm_s2 == config.filter.accel_std_mm_s2
    assert rms[seam_hz, 0.0] > 1.2
    assert rms[seam_hz, FOLLOW] < 0.8
    assert rms[1.5, FOLLOW] == rms[1.5, 0.0]


def test_after_a_long_occlusion_a_stray_first_value_is_not_followed(config: Config) -> None:
    """A stretch without a gap (zero gap, a plume), then a false measurement and the true
    track: the filter starts over on the track, never near the stray value, and reports
    no estimate until consecutive measurements agree."""
    est = GapEstimator(config.filter, config.camera.period_s)
    for k in range(1, 200):
        est.update(k * MS, 0.1, 0.0)
    for k in range(200, 400):
        est.update(k * MS, math.nan, 0.0)
    stray = est.update(400 * MS, 0.45, 0.0)
    assert math.isnan(stray.estimate_mm) and math.isnan(stray.measured_mm)
    track = [est.update(k * MS, -0.05 + 0.001 * (k % 3), 0.0) for k in range(401, 430)]
    found = [e for e in track if math.isfinite(e.estimate_mm)]
    assert len(found) >= len(track) - config.filter.reacquire_frames
    assert all(abs(e.estimate_mm + 0.05) < 0.03 for e in found)


def test_an_absurd_measurement_is_no_measurement(config: Config) -> None:
    """1e300 once broke the particle weights for good; now it is a NaN frame."""
    est = GapEstimator(config.filter, config.camera.period_s)
    for k in range(1, 50):
        est.update(k * MS, 0.1, 0.0)
    for k, y in enumerate((1e300, math.inf, -1e9), start=50):
        assert est.update(k * MS, y, 0.0).estimate_mm == pytest.approx(0.1, abs=0.02)
    assert est.update(60 * MS, 0.1, 0.0).estimate_mm == pytest.approx(0.1, abs=0.02)


def test_one_frame_far_off_is_held_and_dropped_a_step_is_taken_from_its_second_frame(
        config: Config) -> None:
    """A spatter taken for the gap, 0.3 mm off for one frame: no estimate for that frame
    (step or outlier: the next frame says), then the track as before. A 0.15 mm step in
    the seam: taken from its second frame on. Without the hold the bootstrap filter's
    jumps follow the outlier; the default filter's Student-t particles barely move."""
    rng = np.random.default_rng(8)
    noise = rng.normal(0.0, 0.012, 400)
    ys = 0.05 + noise
    ys[150] = 0.35  # one false measurement
    ys[250:] += 0.15  # a step
    results = {}
    bootstrap = load_config(REPO / "config" / "bootstrap_pf.yaml").filter
    for name, params in (("held", config.filter),
                         ("unheld", replace(config.filter, confirm_sigma=0.0)),
                         ("unheld bootstrap", replace(bootstrap, confirm_sigma=0.0))):
        est = GapEstimator(params, config.camera.period_s)
        results[name] = (est, [est.update(k * MS, float(y), 0.0) for k, y in enumerate(ys, 1)])
    est, out = results["held"]
    assert math.isnan(out[150].estimate_mm) and est.outliers == 1
    assert max(abs(e.estimate_mm - 0.05) for e in out[151:250]) < 0.03
    assert math.isnan(out[250].estimate_mm)  # the step's first frame: not yet known
    assert abs(out[251].estimate_mm - 0.2) < 0.03 and abs(out[260].estimate_mm - 0.2) < 0.03
    _, unheld = results["unheld"]
    assert abs(unheld[150].estimate_mm - 0.05) < 0.02  # the Student-t particles
    _, unheld = results["unheld bootstrap"]
    assert abs(unheld[150].estimate_mm - 0.05) > 0.1  # the jumps follow it
