"""Finding the robot's vibration mode in the measurements, and the estimator modelling it."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from conftest import BagFactory
from gap_tracking.camera.replay import iter_bag_frames
from gap_tracking.config import Config
from gap_tracking.errors import ConfigError
from gap_tracking.estimation.quick_look import QuickLook
from gap_tracking.estimation.vibration import VibrationFinder, VibrationMode, fit_sinusoids
from gap_tracking.pipeline import FrameTracker

PERIOD = 1e-3
# The estimator's searches: the spectra that keep a mode (and may find one), shorter ones,
# and the quick least-squares looks that find one first.
LOOKS = [pytest.param({}, id="keeping"), pytest.param({"window": 128, "every": 16}, id="short"),
         pytest.param({"quick": True}, id="quick")]


def _first_mode(values: np.ndarray, quick: bool = False, **kwargs: float):
    finder = QuickLook(PERIOD, **kwargs) if quick else VibrationFinder(PERIOD, **kwargs)
    for k, v in enumerate(values):
        mode = finder.add(float(v))
        if mode is not None:
            return k, mode
    return None, None


@pytest.mark.parametrize("looks", LOOKS)
@pytest.mark.parametrize("hz", [12.0, 25.0, 61.3])
def test_a_vibration_on_a_seam_is_found_with_its_frequency_amplitude_and_phase(
        hz: float, looks: dict) -> None:
    """A sinusoid of 0.02 mm under 0.012 mm of noise on a curved seam: found after one
    window and two more looks, within 1 % of its frequency and 10 % of its amplitude (the
    half as long looks: 3 % and 15 %; the quick looks of 80 frames: 6 % and 20 %, from 19 Hz
    up); the fit's trend and oscillator states at that frame match the signal's."""
    if looks.get("quick") and hz < 19.0:
        pytest.skip("below 1.5 cycles in a quick look's window: the longer looks' band")
    if looks.get("window") == 128 and hz < 2.0 / (128 * PERIOD):
        pytest.skip("below 2 cycles in a short look's window: a curve fits it as well")
    rng = np.random.default_rng(1)
    t = np.arange(2000) * PERIOD
    seam = 0.3 * np.sin(2 * math.pi * 1.5 * t)
    vib = 0.02 * np.sin(2 * math.pi * hz * t + 0.7)
    k, mode = _first_mode(seam + vib + rng.normal(0, 0.012, t.size), **looks)
    window, every = ((80, 8) if looks.get("quick")
                     else (looks.get("window", 256), looks.get("every", 32)))
    assert k is not None and k < window + 2 * every
    assert mode.hz == pytest.approx(hz, rel={256: 0.01, 128: 0.03, 80: 0.06}[window])
    assert mode.amplitude_mm == pytest.approx(0.02, rel={256: 0.1, 128: 0.15, 80: 0.2}[window])
    assert mode.trend_mm == pytest.approx(seam[k], abs=0.01)  # a quadratic, at its end
    # The oscillator turns (o1, o2) by w dt a frame: o1 = R cos(w t + p), o2 = R sin(w t + p)
    # with o1 the sinusoid, 0.02 sin(w t + 0.7) = 0.02 cos(w t + 0.7 - pi / 2).
    w = 2 * math.pi * hz
    assert mode.o1_mm == pytest.approx(vib[k], abs=0.005)
    assert mode.o2_mm == pytest.approx(-0.02 * math.cos(w * t[k] + 0.7), abs=0.005)


@pytest.mark.parametrize("looks", LOOKS)
@pytest.mark.parametrize("kind", ["white", "ramp", "sine", "step", "gaps", "spikes"])
def test_no_vibration_is_found_where_there_is_none(kind: str, looks: dict) -> None:
    """White noise, a ramp, a 1.5 Hz curve, a 0.15 mm step, 20-frame gaps, spatter-like
    outliers: no mode, in 3000 frames of looks."""
    rng = np.random.default_rng(2)
    t = np.arange(3000) * PERIOD
    y = rng.normal(0, 0.012, t.size)
    if kind == "ramp":
        y += 0.3 * t
    elif kind == "sine":
        y += 0.3 * np.sin(2 * math.pi * 1.5 * t)
    elif kind == "step":
        y[1200:] += 0.15
    elif kind == "gaps":
        y += 0.3 * np.sin(2 * math.pi * 1.5 * t)
        for first in (500, 1100, 1600):
            y[first:first + 20] = np.nan
    elif kind == "spikes":
        y[rng.integers(0, t.size, 30)] += rng.choice([-0.2, 0.2], 30)
    assert _first_mode(y, **looks) == (None, None)


TRANSIENT = Path(__file__).parent / "data" / "loop_transient_path_mm.txt"


@pytest.mark.parametrize("looks", LOOKS)
def test_a_transient_of_the_loop_is_not_taken_for_a_vibration(looks: dict) -> None:
    """A recorded wall-clock run whose loop fell behind the camera (test/data): its
    disturbance peaks at 8-11 Hz, 100-200x the noise floor, but does not hold its amplitude
    and phase over a window: no mode. (Without that check, 8.13 Hz at frame 799.)"""
    y = np.loadtxt(TRANSIENT)
    assert _first_mode(y, **looks) == (None, None)


def _disturbed_seam(kind: str) -> tuple[np.ndarray, np.ndarray]:
    """Times (s) and a 1.5 Hz seam under noise with, from 1.2 s, the head braking and
    catching up (``bump``: 150 ms, 0.2 mm) or a correction ringing out (``ringing``: 9 Hz,
    0.08 mm, decaying in 0.1 s)."""
    rng = np.random.default_rng(2)
    t = np.arange(3000) * PERIOD
    y = rng.normal(0, 0.012, t.size) + 0.3 * np.sin(2 * math.pi * 1.5 * t)
    after = np.clip(t - 1.2, 0.0, None)
    if kind == "bump":
        y += np.where(after < 0.15, 0.2 * np.sin(math.pi * after / 0.15) ** 2, 0.0)
    else:
        y += np.where(after > 0, 0.08 * np.exp(-after / 0.1) * np.sin(2 * math.pi * 9 * after),
                      0.0)
    return t, y


@pytest.mark.parametrize("looks", LOOKS)
def test_a_bump_is_not_taken_for_a_vibration(looks: dict) -> None:
    """Its spectrum falls off from the lowest bins: no peak stands out of it."""
    assert _first_mode(_disturbed_seam("bump")[1], **looks) == (None, None)


def test_a_ringing_taken_for_a_vibration_is_dropped_again(config: Config) -> None:
    """A 9 Hz ringing that decays within the window holds its phase over both halves and
    may be taken for a mode (here it is, at 1.375 s); the refining looks no longer see it
    and the estimator drops it within 0.8 s: the model is the configured one again."""
    from gap_tracking.estimation.estimator import GapEstimator
    t, y = _disturbed_seam("ringing")
    est = GapEstimator(config.filter, PERIOD)
    held = []
    for k, v in enumerate(y):
        est.update(int(1e9 + k * 1e6), float(v))
        held.append(est.vibration is not None)
    held = np.array(held)
    assert held.any()  # the case this test is about
    assert not held[t > 1.2 + 0.256 + 0.8].any() and est.vibrations_lost == 1


def test_a_vibration_that_dies_out_is_dropped_from_the_model(config: Config) -> None:
    """25 Hz for 1.5 s, then none: found, then dropped within 0.8 s of its end (three
    refining looks of 1024 frames miss it); the filter goes on with the configured model
    and follows the seam."""
    from gap_tracking.estimation.estimator import GapEstimator
    est = GapEstimator(config.filter, PERIOD)
    rng = np.random.default_rng(4)
    t = np.arange(4000) * PERIOD
    seam = 0.3 * np.sin(2 * math.pi * 1.5 * t)
    y = seam + np.where(t < 1.5, 0.02 * np.sin(2 * math.pi * 25.0 * t), 0.0) \
        + rng.normal(0, 0.012, t.size)
    found = lost = None
    errors = []
    for k, v in enumerate(y):
        e = est.update(int(1e9 + k * 1e6), float(v))
        if found is None and est.vibration is not None:
            found = t[k]
        if found is not None and lost is None and est.vibration is None:
            lost = t[k]
        errors.append(e.pf_mm - seam[k])
    assert found is not None and found < 0.4
    assert lost is not None and 1.5 < lost < 2.3, lost
    assert est.vibrations_lost == 1 and not est.model.has_vibration
    assert est.pf.x.shape[0] == 3
    tail = np.array(errors[3000:])
    assert math.sqrt(np.mean(tail ** 2)) < 0.5 * 0.012  # half the measurement noise


@pytest.mark.slow
@pytest.mark.parametrize("seam_hz", [1.5, 3.0])
def test_a_vibration_on_a_curved_seam_is_kept_while_it_lasts(config: Config,
                                                             seam_hz: float) -> None:
    """25 Hz, 0.02 mm under 0.012 mm of noise, on a 0.3 mm seam of 1.5 or 3 Hz (up to
    107 mm/s^2): found once and kept for the 6 s it lasts. The seam leaves power at the
    lowest bins of a look's spectrum, which a quadratic trend does not take out, and the
    mode's peak fails the test against its flanks there; the mode is kept while the
    spectrum still shows its peak (before: dropped and found again 6 and 17 times)."""
    from gap_tracking.estimation.estimator import GapEstimator
    est = GapEstimator(config.filter, PERIOD)
    rng = np.random.default_rng(11)
    t = np.arange(6000) * PERIOD
    y = 0.3 * np.sin(2 * math.pi * seam_hz * t) + 0.02 * np.sin(2 * math.pi * 25.0 * t) \
        + rng.normal(0, 0.012, t.size)
    held = []
    for k, v in enumerate(y):
        est.update(int(1e9 + k * 1e6), float(v))
        held.append(est.vibration is not None)
    assert est.vibrations_lost == 0
    assert np.all(held[400:]) and est.vibration.hz == pytest.approx(25.0, rel=0.01)


@pytest.mark.slow
def test_the_gap_path_position_leaves_the_robots_vibration_out(config: Config) -> None:
    """The robot vibrates (25 Hz, 0.02 mm) and the head feedback does not see it: the
    deviation vibrates, the gap does not. Once the mode is modelled, the estimate follows
    the deviation, vibration and all, and the path position (what the command steers to)
    the gap's path alone, as closely (with the vibration in it, it would be off by all of
    it)."""
    from gap_tracking.estimation.estimator import GapEstimator
    est = GapEstimator(config.filter, PERIOD)
    rng = np.random.default_rng(12)
    t = np.arange(3000) * PERIOD
    gap = 0.3 * np.sin(2 * math.pi * 1.5 * t)
    vibration = 0.02 * np.sin(2 * math.pi * 25.0 * t + 0.4)
    deviation = gap - vibration  # the beam moves with the robot: gap - beam
    out = [est.update(int(1e9 + k * 1e6), float(v))
           for k, v in enumerate(deviation + rng.normal(0, 0.012, t.size))]
    assert est.vibration is not None and (est.vibration_found_ns - 1e9) * 1e-9 < 0.5
    late = slice(1000, None)
    rms = lambda e: math.sqrt(np.mean(np.square(e)))  # noqa: E731
    estimate = np.array([e.estimate_mm for e in out])
    path = np.array([e.path_mm for e in out])
    # Both off by the filter's own error only (here 5.9 and 6.3 um); the estimate is off
    # the gap by the whole vibration (14.5 um, the vibration's RMS 14.1).
    own = rms(estimate[late] - deviation[late])
    assert own < 0.5 * rms(vibration)
    assert rms(path[late] - gap[late]) < 1.2 * own
    assert rms(estimate[late] - gap[late]) > 0.9 * rms(vibration)
    assert np.array([e.vibration_mm for e in out])[:50].tolist() == [0.0] * 50  # no mode yet


@pytest.mark.parametrize("hz", [
    [0.0, 7.8, 24.6, 25.3, 190.0],    # uneven
    list(21.1 + 0.39 * np.arange(21)),  # an even grid, as a spectrum's frequency search
    list(19.0 + 2.5 * np.arange(73)),   # the quick looks' grid, up to 199 Hz
    [24.9]])                            # one frequency
@pytest.mark.parametrize("all_frames", [True, False])
def test_the_batched_fits_are_least_squares_fits(hz: list[float], all_frames: bool) -> None:
    """``fit_sinusoids`` (normal equations, the trend's part shared) gives what
    ``np.linalg.lstsq`` gives, frequency by frequency, on uneven and even grids and one
    frequency, with every frame and with frames left out, and at 0 Hz, where the cosine is
    the constant again."""
    rng = np.random.default_rng(5)
    t = (np.arange(256) - 255) * PERIOD
    trend = np.vander(t, 3)
    y = 0.3 * t + 0.02 * np.sin(2 * math.pi * 25 * t + 0.3) + rng.normal(0, 0.012, t.size)
    ok = rng.random(t.size) > (0.0 if all_frames else 0.1)
    hz = np.array(hz)
    fit, rss = fit_sinusoids(hz, t, trend, y, ok)
    assert fit.shape == (hz.size, 5) and rss.shape == (hz.size,)
    for f, r, h in zip(fit, rss, hz):
        basis = np.column_stack([trend, np.cos(2 * math.pi * h * t),
                                 np.sin(2 * math.pi * h * t)])[ok]
        ref, *_ = np.linalg.lstsq(basis, y[ok], rcond=None)
        assert r == pytest.approx(float(np.sum((y[ok] - basis @ ref) ** 2)), rel=1e-9)
        if h > 0:
            assert np.allclose(f, ref, rtol=1e-8, atol=1e-10)


def test_a_young_mode_is_refined_while_the_window_fills() -> None:
    """A mode found 2 Hz off by a short look: fitted again to the 96-255 frames the
    finder's window holds, its frequency comes within 1 Hz of the true 25 Hz; before 96
    frames with a measurement, or with the window full, there is nothing to refine."""
    rng = np.random.default_rng(6)
    t = np.arange(300) * PERIOD
    y = 0.3 * np.sin(2 * math.pi * 1.5 * t) + 0.02 * np.sin(2 * math.pi * 25 * t) \
        + rng.normal(0, 0.012, t.size)
    finder = VibrationFinder(PERIOD)
    rough = VibrationMode(23.0, 0.02, 0.0, 0.0, 0.0, 0.0, 40.0)
    for k, v in enumerate(y):
        finder.add(float(v))
        young = finder.refine(rough)
        if k + 1 < 96 or k + 1 >= finder.window:
            assert young is None
        else:
            assert young.hz == pytest.approx(25.0, abs=1.0), k
            assert young.amplitude_mm == pytest.approx(0.02, rel=0.25)


def test_bad_finder_settings_are_config_errors() -> None:
    with pytest.raises(ConfigError, match="half the frame rate"):
        VibrationFinder(PERIOD, max_hz=600.0)
    with pytest.raises(ConfigError, match="fewer than 5 bins"):
        VibrationFinder(PERIOD, window=32, min_hz=100.0, max_hz=150.0)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [3001, 3002])
def test_the_default_estimator_finds_the_robots_vibration_and_then_halves_the_error(
        scenario_bag: BagFactory, config: Config, seed: int) -> None:
    """The vibration scenario with the default config (no mode configured), seeds never
    used in tuning: the estimator finds 25 Hz within 0.1 s (the quick looks); from frame
    501 on, PF + BP is at most half the measurement's RMSE, as with the mode configured;
    the other scenarios at the same seed find no mode."""
    tracker = FrameTracker(config, _weights(config))
    t = list(tracker.track(iter_bag_frames(scenario_bag("vibration", seed), config.camera)))
    mode = tracker.estimator.vibration
    assert mode is not None and mode.hz == pytest.approx(25.0, abs=0.2)
    assert (tracker.estimator.vibration_found_ns - t[0].frame.stamp_ns) * 1e-9 < 0.1
    truth = np.array([r.frame.truth_mm for r in t[500:]])
    err = lambda v: math.sqrt(np.nanmean((np.array(v) - truth) ** 2))  # noqa: E731
    assert err([r.estimate.estimate_mm for r in t[500:]]) <= \
        0.5 * err([r.measurement.deviation_mm for r in t[500:]])
    for name in ("paper_ramp", "sine", "step", "dropout"):
        other = FrameTracker(config, _weights(config))
        for _ in other.track(iter_bag_frames(scenario_bag(name, seed), config.camera)):
            pass
        assert other.estimator.vibration is None, name


@pytest.mark.slow
def test_a_mode_too_small_against_the_noise_is_not_modelled(config: Config) -> None:
    """40 Hz of 0.0025 mm under 0.012 mm of noise (0.21x): an 8192-frame look finds it;
    below vibration_min_amplitude_ratio (0.25) x the noise it is not modelled (too
    small to help the filter, likelier a chance peak), with the ratio 0 it is."""
    import dataclasses

    from gap_tracking.estimation.estimator import GapEstimator
    rng = np.random.default_rng(5)
    t = np.arange(12000) * PERIOD
    y = 0.0025 * np.sin(2 * math.pi * 40.0 * t) + rng.normal(0, 0.012, t.size)
    modelled = {}
    for ratio in (0.25, 0.0):
        est = GapEstimator(dataclasses.replace(config.filter, vibration_window_frames=8192,
                                               vibration_min_amplitude_ratio=ratio), PERIOD)
        for k, v in enumerate(y):
            est.update(int(1e9 + k * 1e6), float(v))
        modelled[ratio] = est.vibration
    assert modelled[0.25] is None
    found = modelled[0.0]
    assert found is not None and found.hz == pytest.approx(40.0, abs=0.1)
    assert found.amplitude_mm < 0.25 * found.noise_mm


@pytest.mark.parametrize("scenario, seed", [("sine", 2001), ("step", 2002),
                                            ("paper_ramp", 2003)])
@pytest.mark.slow
def test_a_2_khz_camera_finds_no_mode_on_a_seam_without_vibration(
        config: Config, scenario: str, seed: int) -> None:
    """At 2000 frames/s a 256-frame look spans 0.128 s: a curved seam's 1.5 Hz fits a
    slow sinusoid there as well as a cubic does (a 9 Hz, 0.024 mm mode on sine 2001,
    found and dropped 0.14 s later). A look searches only where a mode makes two cycles
    in it (15.6 Hz up), and none is found; the robot's 25 Hz still is."""
    import dataclasses

    from gap_tracking.camera.scenarios import get_scenario
    from gap_tracking.camera.synth import synthesize
    fast = dataclasses.replace(config, camera=dataclasses.replace(config.camera,
                                                                  frame_rate_hz=2000.0))
    tracker = FrameTracker(fast, None)
    ever = False
    for _ in tracker.track(synthesize(get_scenario(scenario), fast, seed)):
        ever |= tracker.estimator.vibration is not None
    assert not ever and tracker.estimator.vibrations_lost == 0
    assert tracker.estimator.finder.min_hz == pytest.approx(2.0 / (256 / 2000.0))


def test_a_2_khz_camera_finds_the_robots_vibration(config: Config) -> None:
    import dataclasses

    from gap_tracking.camera.scenarios import get_scenario
    from gap_tracking.camera.synth import synthesize
    fast = dataclasses.replace(config, camera=dataclasses.replace(config.camera,
                                                                  frame_rate_hz=2000.0))
    tracker = FrameTracker(fast, None)
    for tf in tracker.track(synthesize(get_scenario("vibration"), fast, 2001)):
        if tf.frame.index == 1000:
            break
    mode = tracker.estimator.vibration
    assert mode is not None and mode.hz == pytest.approx(25.0, abs=0.5)


def _weights(config: Config):
    from gap_tracking.estimation.estimator import load_compensator
    return load_compensator(config)[0]


@pytest.mark.parametrize("rate_hz", [100.0, 200.0, 500.0])
def test_a_slower_camera_searches_below_its_nyquist_frequency(config: Config,
                                                              rate_hz: float) -> None:
    """The default band reaches 200 Hz; a camera of 100-500 frames/s searches what it can
    see (below 90 % of half its rate) instead of failing, and finds a 20 Hz vibration."""
    from gap_tracking.estimation.estimator import GapEstimator
    period = 1.0 / rate_hz
    est = GapEstimator(config.filter, period)
    assert est.finder is not None
    rng = np.random.default_rng(3)
    for k in range(int(3 * rate_hz)):
        t = k * period
        est.update(int(1e9 + k * period * 1e9),
                   0.02 * math.sin(2 * math.pi * 20.0 * t) + rng.normal(0, 0.012))
    assert est.vibration is not None and est.vibration.hz == pytest.approx(20.0, abs=0.5)


@pytest.mark.parametrize("vibrating", [False, True])
def test_frames_that_never_came_are_frames_without_a_measurement(config: Config,
                                                                 vibrating: bool) -> None:
    """On the wall clock a tracker that falls behind skips frames: the estimator gets
    stamps 1-3 ms apart. The finders' windows count the frames that never came as frames
    without a measurement: a 25 Hz vibration with 10 % of its frames skipped is found at
    its frequency (taken as evenly spaced, those samples showed it at another, or not at
    all), and a curved seam under noise with 40 % skipped shows none."""
    from gap_tracking.estimation.estimator import GapEstimator
    rng = np.random.default_rng(5)
    t = np.arange(4000) * PERIOD
    y = 0.3 * np.sin(2 * math.pi * 1.5 * t) + rng.normal(0, 0.012, t.size)
    if vibrating:
        y += 0.02 * np.sin(2 * math.pi * 25.0 * t)
    kept = rng.random(t.size) >= (0.1 if vibrating else 0.4)
    est = GapEstimator(config.filter, PERIOD)
    found = []
    for k in np.flatnonzero(kept):
        est.update(int(1e9 + k * 1e6), float(y[k]))
        found.append(est.vibration is not None)
    if vibrating:
        assert est.vibration is not None and est.vibration.hz == pytest.approx(25.0, rel=0.01)
    else:
        assert not any(found) and est.vibrations_lost == 0


@pytest.mark.slow
def test_a_tracker_taking_only_half_the_frames_still_finds_the_vibration(
        config: Config) -> None:
    """A tracker behind a wall-clock camera that takes 56 % of the frames: the spectra
    (80 % of their window needed) cannot look, the quick looks (half needed, least squares
    on the frames there are) find the 25 Hz mode within 0.4 s. No spectrum confirms it,
    so it is dropped after 1 s unseen and found again: modelled most of the run, not all
    of it (before, never). The same seam without the vibration shows none."""
    from gap_tracking.estimation.estimator import GapEstimator
    rng = np.random.default_rng(8)
    t = np.arange(4000) * PERIOD
    seam = 0.3 * np.sin(2 * math.pi * 1.5 * t)
    noise = rng.normal(0, 0.012, t.size)
    kept = np.flatnonzero(rng.random(t.size) < 0.56)
    for vib in (0.02, 0.0):
        y = seam + noise + vib * np.sin(2 * math.pi * 25.0 * t)
        est = GapEstimator(config.filter, PERIOD)
        held = []
        for k in kept:
            est.update(int(1e9 + k * 1e6), float(y[k]))
            held.append(est.vibration is not None)
        held = np.array(held)
        if vib:
            assert held[t[kept] < 0.4].any() and held.mean() > 0.7, held.mean()
            assert est.vibrations_lost >= 2  # dropped after 1 s unseen, found again
        else:
            assert not held.any()
