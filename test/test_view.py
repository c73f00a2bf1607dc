"""``gap-tracking view``: annotated frames, a video and a contact sheet of real pixels."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from conftest import BagFactory, real_camera_config, real_recording, run_cli
from gap_tracking.config import Config, load_config
from gap_tracking.view import (FRONT, MEASURED, P1_ROW, RIDGE, annotate, sheet_choice,
                               view_frames)


@pytest.fixture(scope="module")
def dropout_run(scenario_bag: BagFactory, tmp_path_factory: pytest.TempPathFactory
                ) -> tuple[Path, Path]:
    """The dropout scenario (seed 3007: plume and spatter bursts) and its offline run."""
    bag = scenario_bag("dropout", 3007)
    run = tmp_path_factory.mktemp("view") / "run"
    run_cli("offline", bag, "--out", run, "--quiet", check=True)
    return bag, run


def _near(img: np.ndarray, x: int, y: int, colour: tuple, r: int = 3) -> bool:
    patch = img[max(y - r, 0):y + r + 1, max(x - r, 0):x + r + 1].reshape(-1, 3)
    return bool((np.abs(patch.astype(int) - colour).sum(axis=1) < 60).any())


def test_the_drawing_shows_what_the_measurement_found(dropout_run: tuple[Path, Path],
                                                      config: Config) -> None:
    """The ridge ring, the keyhole front cross and the measured column sit where the core's
    result puts them; every frame re-measured agrees with the run."""
    bag, run = dropout_run
    frames, differ = view_frames(run, bag, config, 1, 600)
    assert len(frames) == 600 and differ == 0
    cam = config.camera
    f = next(f for f in frames if f.measurement.valid and math.isfinite(f.measurement.p1_mm))
    img = annotate(f, cam, scale=2)
    assert img.shape == (2 * cam.height_px, 2 * cam.width_px, 3)
    m = f.measurement
    p1_y = int(round((cam.p1_row_px + 0.5) * 2))
    assert _near(img, 5, p1_y, P1_ROW, 1)
    ring_x = int(round((m.p1_col_px + 0.5) * 2))
    assert _near(img, ring_x + 6, p1_y, RIDGE) or _near(img, ring_x - 6, p1_y, RIDGE)
    cross = (int(round((m.front_col_px + 0.5) * 2)), int(round((m.front_row_px + 0.5) * 2)))
    assert _near(img, *cross, FRONT, 1)
    col = int(round((cam.deviation_to_col(f.measured_mm) + 0.5) * 2))
    assert _near(img, col, int(round((cam.beam_row_px + 6.5) * 2)), MEASURED, 1)
    # The front point is the keyhole's: ahead of the beam, near its column.
    assert m.front_row_px > cam.beam_row_px and abs(m.front_col_px - cam.beam_col_px) < 40


def test_the_contact_sheet_picks_the_worst_the_invalid_and_evenly_spaced_frames(
        dropout_run: tuple[Path, Path], config: Config) -> None:
    bag, run = dropout_run
    frames, _ = view_frames(run, bag, config, 401, 700)  # the plume burst at frame 501
    picks = sheet_choice(frames)
    invalid = [i for i, f in enumerate(frames) if not f.measurement.valid]
    assert invalid and set(picks) & set(invalid)
    err = [abs(f.estimate_mm - f.truth_mm) for f in frames]
    worst = int(np.nanargmax(err))
    assert worst in picks and 0 in picks and len(frames) - 1 in picks


def test_view_writes_a_video_and_a_sheet(dropout_run: tuple[Path, Path], tmp_path: Path
                                         ) -> None:
    bag, run = dropout_run
    video, sheet = tmp_path / "run.mp4", tmp_path / "sheet.png"
    proc = run_cli("view", run, "--bag", bag, "--from", "481", "--to", "560", "--out", video,
                   "--sheet", sheet, "--quiet")
    assert proc.returncode == 0, proc.stderr
    cap = cv2.VideoCapture(str(video))
    n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    ok, first = cap.read()
    cap.release()
    cam = load_config().camera
    assert ok and n == 80 and first.shape[1] == 2 * cam.width_px
    img = cv2.imread(str(sheet))
    assert img is not None and img.shape[0] > cam.height_px and img.shape[1] >= 4 * cam.width_px
    assert "80 frames" in proc.stdout and "sheet" in proc.stdout


def test_a_png_sequence_and_bad_arguments(dropout_run: tuple[Path, Path], tmp_path: Path
                                          ) -> None:
    bag, run = dropout_run
    proc = run_cli("view", run, "--bag", bag, "--from", "1", "--to", "5", "--out",
                   tmp_path / "frames", "--quiet")
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in (tmp_path / "frames").iterdir()) == \
        [f"frame_{k:05d}.png" for k in range(1, 6)]
    for args, expected in (((run, "--bag", bag, "--out", tmp_path / "x.avi"), "a .mp4 file"),
                           ((bag, "--bag", bag, "--out", tmp_path / "y.mp4"), "not a run bag"),
                           ((run, "--bag", bag, "--from", "9999", "--out", tmp_path / "z.mp4"),
                            "segment")):
        proc = run_cli("view", *args, "--quiet")
        assert proc.returncode == 2 and expected in proc.stderr, proc.stderr


def test_a_real_recording_is_drawn_with_why_no_gap_was_found(tmp_path: Path) -> None:
    """Real 512x512 mono16 melt-pool frames (another camera, no seam in view): the sheet
    shows each frame's reason."""
    bag = real_recording(tmp_path / "real")
    overlay = real_camera_config(tmp_path / "camera512.yaml")
    run_cli("offline", bag, "--out", tmp_path / "run", "--config", overlay, "--quiet",
            check=True)
    config = load_config(overlay)
    frames, differ = view_frames(tmp_path / "run", bag, config)
    assert differ == 0 and all(not f.measurement.valid for f in frames)
    assert all(f.measurement.reason for f in frames)
    proc = run_cli("view", tmp_path / "run", "--bag", bag, "--config", overlay, "--out",
                   tmp_path / "real.mp4", "--sheet", tmp_path / "real.png", "--quiet")
    assert proc.returncode == 0, proc.stderr
