"""Scenario bags: contents, determinism, independent readers, calibration, bad input."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from conftest import BagFactory, run_cli
from gap_tracking import topics, wire
from gap_tracking.bagio import BagReader, BagWriter, Image, header, stamp_ns_of
from gap_tracking.camera.replay import iter_bag_frames
from gap_tracking.config import Config
from gap_tracking.evaluation import PAPER_TABLE3, error_stats
from gap_tracking.measurement.reference import measure_reference


def _mcap_file(bag: Path) -> Path:
    return next(bag.glob("*.mcap"))


@pytest.mark.slow
def test_synth_cli_writes_the_paper_ramp(tmp_path: Path) -> None:
    out = tmp_path / "ramp"
    proc = run_cli("synth", "--scenario", "paper_ramp", "--out", out, "--quiet", check=True)
    assert "1000 frames" in proc.stdout
    with BagReader(out) as bag:
        assert bag.count(topics.IMAGE) == 1000
        assert bag.count(topics.GROUND_TRUTH) == 1000
        stamps = {t: [] for t in (topics.IMAGE, topics.GROUND_TRUTH)}
        for m in bag.messages(stamps):
            stamps[m.topic].append(stamp_ns_of(m.decode()))
    for series in stamps.values():
        assert np.all(np.diff(series) == 1_000_000)  # 1 ms spacing
    assert stamps[topics.IMAGE] == stamps[topics.GROUND_TRUTH]


@pytest.mark.slow
def test_independent_mcap_reader_decodes_the_bag(scenario_bag: BagFactory,
                                                 config: Config) -> None:
    counts = {topics.IMAGE: 0, topics.GROUND_TRUTH: 0, topics.GROUND_TRUTH_WIDTH: 0}
    first = None
    with _mcap_file(scenario_bag("paper_ramp")).open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for _schema, channel, _message, msg in reader.iter_decoded_messages():
            counts[channel.topic] += 1
            if channel.topic == topics.IMAGE and first is None:
                first = msg
            elif channel.topic == topics.GROUND_TRUTH and counts[topics.GROUND_TRUTH] == 1:
                assert msg.point.y == pytest.approx(-0.278e-3, abs=2e-5)
            elif channel.topic == topics.GROUND_TRUTH_WIDTH:
                assert msg.point.y == pytest.approx(config.renderer.gap_width_mm * 1e-3)
    assert counts == {topics.IMAGE: 1000, topics.GROUND_TRUTH: 1000,
                      topics.GROUND_TRUTH_WIDTH: 1000}
    assert first.encoding == "mono8"
    assert (first.height, first.width) == (config.camera.height_px, config.camera.width_px)
    assert len(first.data) == first.height * first.step


def _images(bag: Path, config: Config) -> list[bytes]:
    return [f.image.tobytes() for f in iter_bag_frames(bag, config.camera)]


@pytest.mark.slow
def test_same_seed_identical_images_other_seed_other_noise(scenario_bag: BagFactory,
                                                           tmp_path: Path,
                                                           config: Config) -> None:
    again = tmp_path / "again"
    run_cli("synth", "--scenario", "paper_ramp", "--out", again, "--quiet", check=True)
    first = _images(scenario_bag("paper_ramp"), config)
    assert first == _images(again, config)
    other = _images(scenario_bag("paper_ramp", seed=99), config)
    assert sum(a != b for a, b in zip(first, other)) == len(first)


def test_reference_measurement_is_calibrated_to_table3(scenario_bag: BagFactory,
                                                       config: Config) -> None:
    """The paper's own method on frames 501-1000 shows Table 3's measured errors +-25 %."""
    measured, truth = [], []
    for f in iter_bag_frames(scenario_bag("paper_ramp"), config.camera):
        measured.append(measure_reference(f.image, config.camera, config.reference).deviation_mm)
        truth.append(f.truth_mm)
    stats = error_stats(measured[500:], truth[500:])
    paper = PAPER_TABLE3["measured"]
    assert stats["mean_abs_mm"] == pytest.approx(paper["mean_mm"], rel=0.25)
    assert stats["variance_mm2"] == pytest.approx(paper["variance_mm2"], rel=0.25)


@pytest.mark.slow
def test_reference_cli_prints_table(scenario_bag: BagFactory) -> None:
    proc = run_cli("reference", scenario_bag("paper_ramp"), check=True)
    assert "frames 501-1000" in proc.stdout and "paper measured" in proc.stdout


# ------------------------------------------------------------------ bad input
def _one_line_error(proc, *words: str) -> None:
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    for word in words:
        assert word in lines[0], lines[0]


def _write_bag(path: Path, image: object | None, truth: bool = True) -> Path:
    types = {topics.GROUND_TRUTH: topics.POINT_TYPE}
    if image is not None:
        types[topics.IMAGE] = topics.IMAGE_TYPE
    with BagWriter(path, types) as bag:
        for k in range(3):
            stamp = 1_000_000_000 + k * 1_000_000
            if image is not None and image != "empty":
                bag.write(topics.IMAGE, stamp, image(stamp))  # type: ignore[operator]
            if truth and image != "empty":
                bag.write(topics.GROUND_TRUTH, stamp, wire.point_stamped(stamp, "ir", 0.0))
    return path


def _image(encoding: str, height: int, width: int, bpp: int):
    def make(stamp: int):
        return Image(header=header(stamp, "ir"), height=height, width=width, encoding=encoding,
                     is_bigendian=0, step=width * bpp,
                     data=np.zeros(height * width * bpp, dtype=np.uint8))
    return make


def test_synth_unknown_scenario(tmp_path: Path) -> None:
    _one_line_error(run_cli("synth", "--scenario", "nope", "--out", tmp_path / "x"),
                    "unknown scenario", "paper_ramp")


def test_synth_refuses_existing_output(tmp_path: Path) -> None:
    _one_line_error(run_cli("synth", "--scenario", "step", "--out", tmp_path), "already exists")


def test_synth_bad_config(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("/**:\n  ros__parameters:\n    camera:\n      mm_per_px: .nan\n")
    _one_line_error(run_cli("synth", "--scenario", "step", "--out", tmp_path / "o",
                            "--config", bad), "mm_per_px")


def test_missing_bag(tmp_path: Path) -> None:
    _one_line_error(run_cli("reference", tmp_path / "nothing"), "no such bag")


def test_foreign_folder(tmp_path: Path) -> None:
    (tmp_path / "notes.txt").write_text("hello")
    _one_line_error(run_cli("reference", tmp_path), "not a rosbag2 bag")


def test_empty_bag(tmp_path: Path) -> None:
    bag = _write_bag(tmp_path / "empty", "empty")
    _one_line_error(run_cli("reference", bag), "holds no messages")


def test_bag_without_image_topic(tmp_path: Path) -> None:
    bag = _write_bag(tmp_path / "noimg", None)
    _one_line_error(run_cli("reference", bag), "no topic /camera/ir/image_raw")


def test_truncated_bag(scenario_bag: BagFactory, tmp_path: Path) -> None:
    bag = tmp_path / "cut"
    shutil.copytree(scenario_bag("paper_ramp"), bag)
    mcap = _mcap_file(bag)
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) // 2])
    _one_line_error(run_cli("reference", bag), str(bag))


@pytest.mark.slow
def test_foreign_encoding(tmp_path: Path) -> None:
    bag = _write_bag(tmp_path / "float", _image("32FC1", 256, 320, 4))
    _one_line_error(run_cli("reference", bag), "32FC1", "frame 0")


def test_wrong_size(tmp_path: Path) -> None:
    bag = _write_bag(tmp_path / "small", _image("mono8", 100, 120, 1))
    _one_line_error(run_cli("reference", bag), "100x120", "256x320")


def test_short_image_buffer(tmp_path: Path) -> None:
    def make(stamp: int):
        return Image(header=header(stamp, "ir"), height=256, width=320, encoding="mono8",
                     is_bigendian=0, step=320, data=np.zeros(1000, dtype=np.uint8))
    bag = _write_bag(tmp_path / "short", make)
    _one_line_error(run_cli("reference", bag), "bytes")
