"""`calibrate`: a new camera's block from a bag of its first seconds, and a config checked
against a bag; on cameras rendered in every mounting, in bgr8 and as 12-bit mono16."""

from __future__ import annotations

import dataclasses
import subprocess
from pathlib import Path

import pytest
import yaml

from conftest import CLI
from gap_tracking.camera.calibrate import check, propose
from gap_tracking.camera.mounting import mounted
from gap_tracking.camera.scenarios import get_scenario
from gap_tracking.camera.synth import write_scenario_bag
from gap_tracking.config import Config, load_config

# (advance, mirror, encoding, scenario, seed): every mounting, and the colour and 12-bit
# cameras; unseen seeds.
CAMERAS = [("down", False, "mono8", "paper_ramp", 2001), ("down", True, "mono8", "step", 2002),
           ("up", False, "mono8", "sine", 2003), ("up", True, "bgr8", "paper_ramp", 2002),
           ("right", False, "mono12", "step", 2001), ("right", True, "mono8", "sine", 2002),
           ("left", False, "bgr8", "step", 2003), ("left", True, "mono12", "paper_ramp", 2003)]


def _camera_bag(tmp: Path, advance: str, mirror: bool, encoding: str, scenario: str,
                seed: int) -> tuple[Path, Config]:
    base = load_config()
    cam = mounted(base.camera, advance, mirror, "red" if encoding == "bgr8" else None)
    bits = 12 if encoding == "mono12" else 8
    config = dataclasses.replace(base, camera=dataclasses.replace(
        cam, bit_depth=bits if bits != 8 else 0))
    bag = tmp / "bag"
    write_scenario_bag(get_scenario(scenario), config, bag, seed=seed, progress=False,
                       bit_depth=bits, colour=encoding == "bgr8")
    return bag, config


@pytest.mark.slow
@pytest.mark.parametrize("advance, mirror, encoding, scenario, seed", CAMERAS)
def test_calibrate_finds_the_camera_block_and_the_chain_runs_with_it(
        tmp_path: Path, advance: str, mirror: bool, encoding: str, scenario: str,
        seed: int) -> None:
    bag, truth = _camera_bag(tmp_path, advance, mirror, encoding, scenario, seed)
    base = load_config()
    proposal = propose(bag, base, mm_per_px=base.camera.mm_per_px, max_frames=500)
    cam = proposal.camera
    assert (cam.height_px, cam.width_px) == (truth.camera.height_px, truth.camera.width_px)
    assert abs(cam.beam_row_px - truth.camera.beam_row_px) <= 3
    assert abs(cam.beam_col_px - truth.camera.beam_col_px) <= 3
    assert cam.advance == advance
    assert cam.bit_depth == truth.camera.bit_depth
    assert cam.channel == ("red" if encoding == "bgr8" else "gray")
    assert cam.frame_rate_hz == pytest.approx(1000.0)
    assert cam.p1_ahead_px == 45  # 0.40 mm ahead
    assert any("mirror" in w for w in proposal.warnings)  # the image cannot tell it
    config = dataclasses.replace(base, camera=cam, measurement=dataclasses.replace(
        base.measurement, **proposal.measurement))
    result = check(bag, config)
    assert result.valid_fraction >= 0.95 and result.keyhole_fraction >= 0.95 and result.fits


@pytest.mark.slow
def test_calibrate_writes_an_overlay_that_check_passes_and_a_wrong_one_fails(
        tmp_path: Path) -> None:
    bag, _ = _camera_bag(tmp_path, "right", False, "mono8", "step", 2003)
    found = tmp_path / "cam.yaml"
    out = subprocess.run(CLI + ["calibrate", str(bag), "--mm-per-px", "0.0088", "--out",
                                str(found)], capture_output=True, text=True, check=True).stdout
    assert "advance right" in out and f"wrote {found}" in out
    doc = yaml.safe_load(found.read_text())
    assert doc["/**"]["ros__parameters"]["camera"]["advance"] == "right"
    assert load_config(found).camera.advance == "right"  # --config takes it
    ok = subprocess.run(CLI + ["calibrate", str(bag), "--check", str(found)],
                        capture_output=True, text=True)
    assert ok.returncode == 0 and "fits" in ok.stdout
    wrong = tmp_path / "wrong.yaml"
    camera = dict(doc["/**"]["ros__parameters"]["camera"], advance="left")
    wrong.write_text(yaml.safe_dump({"/**": {"ros__parameters": {"camera": camera}}}))
    bad = subprocess.run(CLI + ["calibrate", str(bag), "--check", str(wrong)],
                         capture_output=True, text=True)
    assert bad.returncode == 1 and "does not fit" in bad.stdout
    again = subprocess.run(CLI + ["calibrate", str(bag), "--out", str(found)],
                           capture_output=True, text=True)
    assert again.returncode == 2 and "exists" in again.stderr


# Two cameras nobody tuned for, with their own physics: (scene overlay, its mm/px, the
# extra line of the block a user writes by hand, the scenario filmed, seed, synth flags).
NEW_CAMERAS = {
    "2 kHz mono16 12-bit, advancing right, mirrored": (
        {"camera": {"width_px": 256, "height_px": 208, "frame_rate_hz": 2000.0,
                    "mm_per_px": 0.0080, "beam_row_px": 110, "beam_col_px": 150,
                    "advance": "right", "mirror": True, "p1_ahead_px": 50}},
        {"pool_peak": 0.8, "ridge_peak": 0.55, "gap_width_mm": 0.08,
         "keyhole_radius_mm": 0.12, "spatter_rate": 0.5, "read_noise_dn": 1.5,
         "camera_seed": 33},
        True, "sine", 7201, ["--bit-depth", "12"]),
    "bgr8, advancing up, its own optics": (
        {"camera": {"width_px": 288, "height_px": 240, "mm_per_px": 0.0105,
                    "beam_row_px": 150, "beam_col_px": 130, "advance": "up",
                    "p1_ahead_px": 38}},
        {"pool_peak": 0.6, "ridge_peak": 0.42, "gap_width_mm": 0.13, "tip_lean": 0.8,
         "read_noise_dn": 3.0, "exposure_gain": 0.9, "camera_seed": 21},
        False, "tacks", 7101, ["--colour"]),
}


@pytest.mark.slow
@pytest.mark.parametrize("name", NEW_CAMERAS)
def test_a_new_camera_set_up_as_the_readme_says_tracks(tmp_path: Path, name: str) -> None:
    """calibrate on a ramp from the camera, the mirror written by hand (an image cannot
    tell it), train on that ramp's frames, then a weld of another shape: >= 90 % valid,
    PF + BP <= 0.5x the measurement's RMSE and <= 0.01 mm, the measurement's p99 |error|
    <= 0.04 mm. (Measured: 2 kHz 0.36x on sine, bgr8 0.44x on tacks.)"""
    import json
    camera, renderer, mirror, scenario, seed, flags = NEW_CAMERAS[name]
    scene = tmp_path / "scene.yaml"
    scene.write_text(yaml.safe_dump({"/**": {"ros__parameters": camera},
                                     "/weld_sim": {"ros__parameters": {"renderer": renderer}}}))

    def cli(*args: object) -> str:
        return subprocess.run(CLI + [str(a) for a in args], capture_output=True, text=True,
                              check=True).stdout

    ramp, weld, run = tmp_path / "ramp", tmp_path / "weld", tmp_path / "run"
    cli("synth", "--config", scene, "--scenario", "paper_ramp", "--seed", seed, "--out",
        ramp, *flags)
    cli("synth", "--config", scene, "--scenario", scenario, "--seed", seed + 1, "--out",
        weld, *flags)
    block = tmp_path / "cam.yaml"
    cli("calibrate", ramp, "--mm-per-px", camera["camera"]["mm_per_px"], "--out", block)
    if mirror:
        block.write_text(block.read_text().replace("mirror: false", "mirror: true"))
    weights = tmp_path / "w.json"
    cli("train", ramp, "--out", weights, "--config", block)
    cli("offline", weld, "--out", run, "--weights", weights, "--config", block, "--quiet")
    scored = ["--scored", "both"] if scenario == "tacks" else []
    methods = json.loads(cli("evaluate", run, "--json", *scored))["methods"]
    measured, ours = methods["measured"], methods["pf_bp"]
    assert measured["valid_fraction"] >= 0.90
    assert ours["rmse_mm"] <= 0.5 * measured["rmse_mm"] and ours["rmse_mm"] <= 0.01
    assert measured["p99_abs_mm"] <= 0.04
