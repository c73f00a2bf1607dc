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
