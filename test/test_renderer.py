"""The synthetic IR camera: deterministic, and shaped by the physics it claims."""

import math

import numpy as np
import pytest

from gap_tracking.camera.disturbances import Occlusion
from gap_tracking.camera.renderer import IrCameraRenderer
from gap_tracking.camera.scenarios import SCENARIOS, get_scenario
from gap_tracking.camera.synth import synthesize, true_deviation_mm
from gap_tracking.config import Config
from gap_tracking.errors import ScenarioError
from gap_tracking.measurement.reference import keyhole_front_point


def _frames(config: Config, deviation_mm: float, n: int = 40, seed: int = 3) -> np.ndarray:
    r = IrCameraRenderer(config.camera, config.renderer, seed)
    return np.stack([r.render(deviation_mm) for _ in range(n)])


def test_same_seed_same_bytes_other_seed_other_noise(config: Config) -> None:
    a = _frames(config, 0.1, n=5, seed=1)
    b = _frames(config, 0.1, n=5, seed=1)
    c = _frames(config, 0.1, n=5, seed=2)
    assert a.dtype == np.uint8 and a.shape[1:] == (config.camera.height_px, config.camera.width_px)
    assert a.tobytes() == b.tobytes()
    assert (a != c).mean() > 0.3


@pytest.mark.parametrize("deviation_mm", [-0.25, -0.1, 0.0, 0.15, 0.25])
def test_p1_row_ridge_lies_on_the_gap(config: Config, deviation_mm: float) -> None:
    """Heat accumulates along the gap: the mean P1-row profile peaks at the gap column."""
    cam = config.camera
    frames = np.concatenate([_frames(config, deviation_mm, seed=s) for s in (3, 4, 5)])
    profile = frames[:, cam.p1_row_px, :].astype(float).mean(axis=0)
    assert abs(np.argmax(profile) - cam.deviation_to_col(deviation_mm)) <= 2.0


def test_keyhole_saturates_and_its_point_leans_toward_the_gap(config: Config) -> None:
    cam = config.camera
    tips = {}
    for d in (-0.2, 0.2):
        frames = _frames(config, d)
        assert (frames[:, cam.beam_row_px, cam.beam_col_px] == 255).all()
        tips[d] = np.nanmean([keyhole_front_point(f, cam, 250) for f in frames])
    assert tips[-0.2] < cam.beam_col_px - 5 < cam.beam_col_px + 5 < tips[0.2]


def test_pool_is_long_behind_short_ahead(config: Config) -> None:
    cam = config.camera
    # Gap well to the side, so the beam column shows the pool alone.
    mean = _frames(config, 0.25, n=10).astype(float).mean(axis=0)[:, cam.beam_col_px]
    behind = mean[cam.beam_row_px - 60]
    ahead = mean[min(cam.beam_row_px + 50, cam.height_px - 1)]
    assert behind > ahead  # 60 px behind is brighter than 50 px ahead


def test_plume_occlusion_hides_the_front(config: Config) -> None:
    cam = config.camera
    r = IrCameraRenderer(config.camera, config.renderer, 5)
    clear = r.render(0.0)
    hidden = r.render(0.0, Occlusion("plume"))
    row = cam.p1_row_px
    assert hidden[row].mean() > clear[row].mean() + 60


def test_scenarios_match_the_spec(config: Config) -> None:
    assert set(SCENARIOS) == {"paper_ramp", "sine", "step", "vibration", "dropout", "tacks",
                              "mismatch", "narrowing"}
    lengths = {"paper_ramp": 1000, "sine": 3000, "step": 2000, "vibration": 2000, "dropout": 2000,
               "tacks": 2000, "mismatch": 2000, "narrowing": 2000}
    for name, n in lengths.items():
        assert get_scenario(name).n_frames == n
    seam = get_scenario("paper_ramp").seam_mm(1000.0)
    assert seam[0] == pytest.approx(-0.278) and seam[-1] == pytest.approx(0.278, abs=1e-3)
    step = get_scenario("step").seam_mm(1000.0)
    assert step[799] == 0.0 and step[800] == pytest.approx(0.15)
    sine = get_scenario("sine").seam_mm(1000.0)
    assert sine.max() == pytest.approx(0.3, abs=1e-3)
    vib = true_deviation_mm(get_scenario("vibration"), config, 41) - \
        get_scenario("vibration").seam_mm(1000.0)
    assert 0.015 < np.abs(vib).max() < 0.035  # 0.02 mm vibration + a few um of jitter
    drop = get_scenario("dropout")
    assert sum(drop.occlusion_at(k) is not None for k in range(drop.n_frames)) == 60
    with pytest.raises(ScenarioError, match="paper_ramp"):
        get_scenario("nope")
    assert get_scenario("sine").weld_at(0, 1000.0) is None  # a plain gap: the old frames
    tacks = get_scenario("tacks")
    in_view = [k for k in range(tacks.n_frames)
               if math.isfinite(tacks.weld_at(k, 1000.0).tack_u_mm)]
    assert len(in_view) == 3 * 57  # 2.3 mm of seam at 0.04 mm per frame, three times
    assert tacks.weld_at(400, 1000.0).tack_u_mm == 0.0  # frame 400: the first at the keyhole
    narrowing = get_scenario("narrowing")
    widths = [narrowing.weld_at(k, 1000.0).gap_width_mm for k in (0, 750, 1100, 1999)]
    assert widths == pytest.approx([0.15, 0.075, 0.0, 0.10])


def test_render_is_quick_enough_to_run(config: Config) -> None:
    """Behaviour, not timing: a whole scenario renders and every frame is distinct."""
    frames = [f.image for f in synthesize(get_scenario("paper_ramp"), config)]
    assert len(frames) == 1000
    assert len({f.tobytes() for f in frames[:50]}) == 50


@pytest.mark.slow
def test_frames_rendered_ahead_and_finished_late_are_the_same_frames(config: Config) -> None:
    """The closed loop renders what the head cannot change ahead (``prepare``) and finishes
    each frame at its exposure (``finish_background``): byte for byte what ``render`` gives,
    for deviations across the whole search range."""
    kinds = [None, Occlusion("plume"), None, Occlusion("spatter"), None]
    whole = IrCameraRenderer(config.camera, config.renderer, 11)
    split = IrCameraRenderer(config.camera, config.renderer, 11)
    ahead = [split.prepare(kinds[k % 5]) for k in range(40)]
    for k, (draws, base) in enumerate(ahead):
        deviation = 0.9 * np.sin(k / 5.0)
        assert np.array_equal(split.finish_background(draws, base, deviation),
                              whole.render(deviation, kinds[k % 5])), k
