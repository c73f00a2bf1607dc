"""The camera node's frame sources without ROS: the weld world, a bag's laps, the options."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from gap_tracking import wire
from gap_tracking.camera.scenarios import get_scenario
from gap_tracking.camera.schedule import ReplaySchedule
from gap_tracking.camera.sources import BagFrames, ReplayOptions, WeldFrames
from gap_tracking.camera.synth import frame_stamp_ns, write_scenario_bag
from gap_tracking.camera.world import WeldWorld
from gap_tracking.config import Config
from gap_tracking.errors import GapTrackingError
from gap_tracking.measurement.frames import image_to_array
from gap_tracking.units import MM

MS = 1_000_000


class Collected:
    """A FrameSink that keeps what it is given."""

    def __init__(self, schedule: ReplaySchedule) -> None:
        self.schedule = schedule
        self.images: list[bytes] = []
        self.truths: list[bytes] = []

    def send(self, stamp_ns: int, image: bytes, due_ns: int | None) -> None:
        self.images.append(image)
        self.schedule.sent_frame(stamp_ns, 0, 0, due_ns)

    def send_truth(self, truth: bytes) -> None:
        self.truths.append(truth)


def _short(name: str, n: int = 40):
    return replace(get_scenario(name), n_frames=n)


def test_the_world_rendered_ahead_gives_the_frames_rendered_one_by_one(config: Config) -> None:
    """The graph's camera renders every background before the first frame, the ROS-free
    closed loop renders each frame whole: from one seed the pixels are the same, for
    any head position, and the truth is seam - head - robot error."""
    scenario = _short("vibration")
    ahead = WeldWorld(scenario, config.camera, config.renderer, 5001)
    whole = WeldWorld(scenario, config.camera, config.renderer, 5001)
    assert ahead.render_ahead() >= 0.0
    heads = np.random.default_rng(6001).uniform(-0.3, 0.3, scenario.n_frames)
    for k, head in enumerate(heads):
        truth = whole.truth_mm(k, head)
        assert truth == pytest.approx(whole.seam[k] - head - whole.robot[k], abs=0)
        assert np.array_equal(ahead.frame(k, truth), whole.frame(k, truth))
    with pytest.raises(AssertionError, match="rendered or dropped"):
        ahead.frame(0, 0.0)  # each frame once


def test_weld_frames_count_every_exposure_dropped_ones_too(config: Config) -> None:
    """In closed loop each frame is rendered where the head is at its stamp; a frame the
    camera's buffer dropped is never sent, but its truth still counts for beam on gap."""
    scenario = _short("sine", 150)  # the figures start 100 ms in
    world = WeldWorld(scenario, config.camera, config.renderer, 5002)
    schedule = ReplaySchedule(int(config.camera.period_s * 1e9), lockstep=True,
                              closed_loop=True)
    sink = Collected(schedule)
    heads: list[int] = []

    def head_at(stamp: int, fallback: float) -> float:
        heads.append(stamp)
        return 0.05

    source = WeldFrames(world, False, head_at, ("ir_camera", "gap_seam"))
    frames = source.frames(schedule, sink)
    stamps = [next(frames) for _ in range(10)]
    assert source.drop(schedule)  # frame 10 lost in the camera's buffer
    stamps += list(frames)
    rate = config.camera.frame_rate_hz
    assert stamps == [frame_stamp_ns(k, rate) for k in range(150) if k != 10]
    assert len(sink.images) == len(sink.truths) == 149 and len(source.truths) == 150
    assert source.truths == pytest.approx([world.truth_mm(k, 0.05) for k in range(150)])
    sent_truth = [wire.read_point_stamped(t)[2] / MM for t in sink.truths]
    assert sent_truth == pytest.approx(source.truths[:10] + source.truths[11:])
    assert image_to_array(wire.read_image(sink.images[0])).shape == (
        config.camera.height_px, config.camera.width_px)
    assert 0.0 <= source.figures()["beam_on_gap"] <= 1.0
    assert not source.drop(schedule)  # nothing left to drop


def test_bag_frames_play_laps_with_stamps_shifted_on(tmp_path: Path, config: Config) -> None:
    """loop_count laps of the bag, each further lap's stamps (image and truth alike) one
    lap later, so they keep increasing; start_offset_s skips the bag's start."""
    bag = tmp_path / "short"
    write_scenario_bag(_short("sine", 20), config, bag, seed=5003, progress=False)
    period = int(round(1e9 / config.camera.frame_rate_hz))
    options = ReplayOptions(bag=str(bag), loop_count=3, start_offset_s=0.005).check()
    logged: list[str] = []
    source = BagFrames(options, period, 100.0, logged.append)
    assert source.count() == 60
    schedule = options.schedule(period)
    sink = Collected(schedule)
    frames = source.frames(schedule, sink)
    assert next(frames) == -1 and logged[-1].startswith("20 frames read into memory")
    stamps = list(frames)
    first = frame_stamp_ns(5, config.camera.frame_rate_hz)
    lap = 20 * period  # the bag's length: its last stamp less its first, and one period
    assert len(stamps) == 45 and stamps[0] == first
    assert stamps[15] == stamps[0] + lap and stamps[30] == stamps[0] + 2 * lap
    assert all(b > a for a, b in zip(stamps, stamps[1:]))
    assert [wire.stamp_of(m) for m in sink.images] == stamps
    assert [wire.stamp_of(m) for m in sink.truths] == stamps


@pytest.mark.parametrize("options, named", [
    (ReplayOptions(mode="play"), "mode must be"),
    (ReplayOptions(), "needs the parameter bag"),
    (ReplayOptions(mode="closed_loop", scenario="sine", rate=2.0), "runs at rate 1"),
    (ReplayOptions(bag="b", rate=-1.0), "rate must be >= 0"),
    (ReplayOptions(bag="b", loop_count=0), "loop_count >= 1"),
    (ReplayOptions(mode="closed_loop", scenario="sine", buffer_frames=0), "buffer_frames"),
    (ReplayOptions(mode="closed_loop", scenario="no_such_weld"), "no_such_weld"),
])
def test_bad_replay_options_are_refused_by_name(options: ReplayOptions, named: str) -> None:
    with pytest.raises(GapTrackingError, match=named):  # ConfigError, ScenarioError
        options.check()
    assert ReplayOptions(mode="closed_loop", scenario="sine", lockstep=True,
                         rate=0.0).check().wall_clock is False
