"""The seam's curvature from the filter's rates, without the filter."""

from __future__ import annotations

from dataclasses import replace

import pytest

from gap_tracking.config import Config
from gap_tracking.estimation.seam_curve import ACCEL_EVERY, SeamCurve


def test_the_acceleration_is_the_slope_of_the_rates_and_bends_the_coast(config: Config) -> None:
    """Rates rising at 40 mm/s^2: that is the acceleration; coasting, the seam bends by
    0.5 a t^2 over the frames since the last measurement, and not at all once measured."""
    curve = SeamCurve(config.filter)
    n = config.filter.coast_curve_frames
    assert curve.acceleration() == 0.0  # too few rates
    for k in range(n):
        curve.add_rate(k * 1e-3, 2.0 + 40.0 * k * 1e-3)
    assert curve.acceleration() == pytest.approx(40.0)
    bends = [curve.bend(1e-3, True, lambda dt: dt) for _ in range(3)]
    assert sum(bends) == pytest.approx(0.5 * 40.0 * 0.003 ** 2)
    assert curve.bend(1e-3, False, lambda dt: dt) == 0.0


def test_the_noise_follows_a_fast_curve_and_keeps_the_configured_one_on_a_slow(
        config: Config) -> None:
    """With accel_follow_ratio 3: rates of a seam accelerating at 300 mm/s^2 ask for more
    noise than the configured one (within ACCEL_EVERY frames of enough rates); at 5 mm/s^2
    the configured noise stays; with the ratio 0 nothing follows."""
    params = replace(config.filter, accel_follow_ratio=3.0)
    for accel, follows in ((300.0, True), (5.0, False)):
        curve = SeamCurve(params)
        wanted = []
        for k in range(params.coast_curve_frames + 2 * ACCEL_EVERY):
            curve.add_rate(k * 1e-3, accel * k * 1e-3)
            wanted.append(curve.follow())
        changed = [w for w in wanted if w is not None]
        assert bool(changed) is follows
        assert curve.accel_std_mm_s2 >= params.accel_std_mm_s2
        if follows:
            assert curve.accel_std_mm_s2 == changed[-1] > params.accel_std_mm_s2
    still = SeamCurve(replace(config.filter, accel_follow_ratio=0.0))
    for k in range(200):
        still.add_rate(k * 1e-3, 300.0 * k * 1e-3)
        assert still.follow() is None
