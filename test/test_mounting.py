"""A camera mounted any way round (turned, mirrored, a colour sensor) tracks as the upright
one: the weld frame every core works in, and the camera blocks that describe it."""

from __future__ import annotations

import dataclasses
import itertools
import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import CLI
from gap_tracking import wire
from gap_tracking.camera.mounting import Mounting, mounted, weld_geometry
from gap_tracking.camera.renderer import IrCameraRenderer
from gap_tracking.camera.scenarios import get_scenario
from gap_tracking.camera.synth import as_bgr8, write_scenario_bag
from gap_tracking.camera.geometry import ADVANCES
from gap_tracking.config import CameraGeometry, Config, load_config
from gap_tracking.estimation.estimator import load_compensator
from gap_tracking.evaluation import evaluate_run, load_run, run_overview
from gap_tracking.measurement.frames import image_to_array
from gap_tracking.measurement.robust import GapMeasurer
from gap_tracking.pipeline import run_offline

MOUNTINGS = list(itertools.product(ADVANCES, (False, True)))
SEED = 2001  # an unseen seed: never used to tune anything


@pytest.mark.parametrize("advance, mirror", MOUNTINGS)
def test_the_mounting_maps_pixels_as_it_maps_frames(advance: str, mirror: bool) -> None:
    cam = CameraGeometry(width_px=48, height_px=40, beam_row_px=9, beam_col_px=13,
                         advance=advance, mirror=mirror, p1_ahead_px=5)
    m = Mounting(cam)
    delivered = np.arange(40 * 48).reshape(40, 48)
    weld = m.to_weld(delivered)
    assert weld.shape == m.weld_shape == (m.weld_geometry.height_px, m.weld_geometry.width_px)
    assert np.array_equal(m.from_weld(weld), delivered)
    for row, col in ((0, 0), (9, 13), (39, 47), (17, 30)):
        r, c = m.pixel_to_weld(row, col)
        assert weld[int(r), int(c)] == delivered[row, col]
        assert m.pixel_from_weld(r, c) == (row, col)
    # The beam stays the keyhole's pixel; the weld advances toward larger weld rows.
    beam = m.pixel_to_weld(cam.beam_row_px, cam.beam_col_px)
    assert beam == (m.weld_geometry.beam_row_px, m.weld_geometry.beam_col_px)
    step = {"down": (1, 0), "up": (-1, 0), "right": (0, 1), "left": (0, -1)}[advance]
    ahead = m.pixel_to_weld(cam.beam_row_px + step[0], cam.beam_col_px + step[1])
    assert ahead == (beam[0] + 1, beam[1])


@pytest.mark.parametrize("advance, mirror", MOUNTINGS)
def test_a_mounted_camera_block_turns_back_to_the_weld_frame(advance: str, mirror: bool,
                                                             config: Config) -> None:
    cam = mounted(config.camera, advance, mirror)
    assert (cam.advance, cam.mirror) == (advance, mirror)
    assert weld_geometry(cam) == config.camera
    # The renderer delivers the camera's own image: the weld frame turned to the mounting.
    upright = IrCameraRenderer(config.camera, config.renderer, 3).render(0.12)
    turned = IrCameraRenderer(cam, config.renderer, 3).render(0.12)
    assert turned.shape == (cam.height_px, cam.width_px)
    assert np.array_equal(Mounting(cam).to_weld(turned), upright)


def test_the_colour_channel_that_carries_the_nir_is_read(config: Config) -> None:
    frame = IrCameraRenderer(config.camera, config.renderer, 3).render(0.05)
    bgr = as_bgr8(frame)
    cam = config.camera
    for channel, expect in (("red", frame), ("green", bgr[:, :, 1]), ("blue", bgr[:, :, 0]),
                            ("max", frame)):
        view = wire.read_image(wire.image(1, "cam", "bgr8", bgr))
        got = image_to_array(view, dataclasses.replace(cam, channel=channel))
        assert np.array_equal(got, expect), channel
    # The luma dims the saturated keyhole below 98 % of full scale; the levels follow the
    # keyhole core's level, so the gap is measured in it too, where the red channel has it.
    gray = image_to_array(wire.read_image(wire.image(1, "cam", "bgr8", bgr)), cam)
    assert gray.max() < 0.98 * 255
    red = image_to_array(wire.read_image(wire.image(1, "cam", "bgr8", bgr)),
                         dataclasses.replace(cam, channel="red"))
    in_red = GapMeasurer(cam, config.measurement).measure(red)
    in_gray = GapMeasurer(cam, config.measurement).measure(gray)
    assert in_red.valid and in_gray.valid
    assert abs(in_gray.deviation_mm - in_red.deviation_mm) < 0.01


def _figures(config: Config, bag: Path, run: Path) -> tuple[dict, dict, np.ndarray]:
    comp, _ = load_compensator(config)
    run_offline(bag, run, config, comp, progress=False)
    series = load_run(run)
    return (evaluate_run(series)["methods"], run_overview(run)["valid_fraction"],
            series.methods["measured"])


@pytest.fixture(scope="module")
def upright(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, dict, np.ndarray]:
    config = load_config()
    tmp = tmp_path_factory.mktemp("upright")
    write_scenario_bag(get_scenario("step"), config, tmp / "bag", seed=SEED, progress=False)
    return _figures(config, tmp / "bag", tmp / "run")


def _assert_as_upright(got: tuple[dict, dict, np.ndarray],
                       upright: tuple[dict, dict, np.ndarray]) -> None:
    methods, valid, measured = got
    for method in ("measured", "pf", "pf_bp"):
        assert methods[method]["rmse_mm"] == pytest.approx(
            upright[0][method]["rmse_mm"], rel=0.02), method
    for method, fraction in upright[1].items():
        assert abs(valid[method] - fraction) <= 0.01, method
    # Turning the image loses nothing: the very same measurements.
    assert np.array_equal(measured, upright[2], equal_nan=True)


@pytest.mark.parametrize("advance, mirror",
                         [m for m in MOUNTINGS if m != ("down", False)])
@pytest.mark.slow
def test_a_remounted_scenario_tracks_as_the_upright_one(
        advance: str, mirror: bool, upright: tuple[dict, dict, np.ndarray],
        tmp_path: Path) -> None:
    base = load_config()
    config = dataclasses.replace(base, camera=mounted(base.camera, advance, mirror))
    write_scenario_bag(get_scenario("step"), config, tmp_path / "bag", seed=SEED,
                       progress=False)
    _assert_as_upright(_figures(config, tmp_path / "bag", tmp_path / "run"), upright)


@pytest.mark.slow
def test_a_colour_camera_set_up_from_its_block_tracks_as_the_upright_one(
        upright: tuple[dict, dict, np.ndarray], tmp_path: Path) -> None:
    """Through the CLI as a user runs it: the camera block in a YAML overlay, a bgr8
    camera with the NIR in red, mounted turned and mirrored."""
    cam = mounted(load_config().camera, "left", True, channel="red")
    block = {k: getattr(cam, k) for k in ("width_px", "height_px", "beam_row_px",
                                          "beam_col_px", "advance", "mirror", "channel")}
    overlay = tmp_path / "camera.yaml"
    overlay.write_text(yaml.safe_dump({"/**": {"ros__parameters": {"camera": block}}}))
    bag, run = tmp_path / "bag", tmp_path / "run"
    for argv in (["synth", "--scenario", "step", "--seed", str(SEED), "--colour", "--quiet",
                  "--out", str(bag)],
                 ["offline", str(bag), "--out", str(run), "--quiet"]):
        subprocess.run(CLI + argv + ["--config", str(overlay)], check=True,
                       capture_output=True, text=True)
    out = subprocess.run(CLI + ["evaluate", str(run), "--json"], check=True,
                         capture_output=True, text=True).stdout
    methods = json.loads(out)["methods"]
    for method in ("measured", "pf", "pf_bp"):
        assert methods[method]["rmse_mm"] == pytest.approx(
            upright[0][method]["rmse_mm"], rel=0.02), method
    assert abs(run_overview(run)["valid_fraction"]["measured"] - upright[1]["measured"]) <= 0.01
