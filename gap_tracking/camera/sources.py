"""Where the frame source's frames come from: a bag, or a weld simulated in closed loop.

The frame source nodes (``camera_replay``, ``weld_sim``) hold publishers,
timers and readiness; the schedule (``camera.schedule``) decides when a frame
goes out; a source decides what goes out. Two sources, ROS-free:

* ``BagFrames`` (``camera_replay``, mode ``replay``): a rosbag2 bag's image
  and ground-truth messages as stored (serialized CDR, never decoded), ``loop_count`` times
  with each further lap's stamps shifted on, from ``start_offset_s``, read
  into memory first when the bag is at most ``preload_mb``.
* ``WeldFrames`` (``weld_sim``, mode ``closed_loop``): each frame rendered
  from the scenario's seam minus the head position at its exposure
  (``camera.world.WeldWorld``), and the true deviation beside it, counted
  over every exposure (frames the camera's buffer dropped too) for beam on
  gap.

Both hand each frame to a ``FrameSink`` (the node) and yield its stamp.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, Callable, Iterator, Protocol

import numpy as np

from gap_tracking import topics, wire
from gap_tracking.bagio import BagReader
from gap_tracking.camera.replay import paired_messages
from gap_tracking.camera.scenarios import get_scenario
from gap_tracking.camera.schedule import ReplaySchedule
from gap_tracking.camera.synth import frame_stamp_ns
from gap_tracking.camera.world import WeldWorld
from gap_tracking.errors import ConfigError
from gap_tracking.evaluation import closed_loop_figures
from gap_tracking.units import MM, NS

BagFrame = tuple[int, bytes, "bytes | None"]  # (stamp, image CDR, ground truth CDR or None)


@dataclass(frozen=True)
class ReplayOptions:
    """The replay's own parameters, checked (``check``): what to send and how fast."""

    mode: str = "replay"
    bag: str = ""
    scenario: str = ""
    seed: int = -1
    rate: float = 1.0
    lockstep: bool = False
    lockstep_timeout_s: float = 1.0
    loop_count: int = 1
    start_offset_s: float = 0.0
    buffer_frames: int = 2

    @property
    def wall_clock(self) -> bool:
        """Closed loop without lock-step: the simulated world runs on the system clock."""
        return self.mode == "closed_loop" and not self.lockstep

    def schedule(self, period_ns: int) -> ReplaySchedule:
        """The schedule these options send by, for a camera of frame period ``period_ns``."""
        return ReplaySchedule(
            period_ns, rate=self.rate, lockstep=self.lockstep, wall_clock=self.wall_clock,
            closed_loop=self.mode == "closed_loop",
            lockstep_timeout_ns=int(self.lockstep_timeout_s * NS),
            buffer_frames=self.buffer_frames)

    def check(self) -> ReplayOptions:
        """Itself, or ConfigError naming the first bad option."""
        if self.mode not in ("replay", "closed_loop"):
            raise ConfigError(f"mode must be replay or closed_loop, got {self.mode!r}")
        if self.mode == "replay" and not self.bag:
            raise ConfigError("replay mode needs the parameter bag (a rosbag2 folder)")
        if self.mode == "closed_loop":
            get_scenario(self.scenario)
        if self.wall_clock and self.rate != 1.0:
            raise ConfigError(f"closed loop on the wall clock runs at rate 1 (got {self.rate})"
                              "; use lockstep for any other rate")
        if self.rate < 0 or self.loop_count < 1 or not math.isfinite(self.rate):
            raise ConfigError(f"rate must be >= 0 and loop_count >= 1 (got {self.rate}, "
                              f"{self.loop_count})")
        if self.buffer_frames < 1:
            raise ConfigError(f"buffer_frames must be >= 1, got {self.buffer_frames}")
        return self


class FrameSink(Protocol):
    """What a source hands its frames to (the node's publishers)."""

    def send(self, stamp_ns: int, image: bytes, due_ns: int | None) -> None:
        """Send a frame's image (CDR), stamped ``stamp_ns``, due at ``due_ns``."""

    def send_truth(self, truth: bytes) -> None:
        """Send the frame's ground truth (a PointStamped's CDR)."""


class BagFrames:
    """A bag's frames as stored, ``loop_count`` times, from ``start_offset_s``."""

    def __init__(self, options: ReplayOptions, period_ns: int, preload_mb: float,
                 log: Callable[[str], None]) -> None:
        self.options = options
        self.period_ns = period_ns
        self.preload_mb = preload_mb
        self.log = log
        self._lap_ns = 0  # a lap's length: the shift of each further lap's stamps
        BagReader(options.bag).close()  # fail now, naming the problem, not mid-run

    def count(self) -> int:
        """Frames the replay will send."""
        with BagReader(self.options.bag) as bag:
            return bag.count(topics.IMAGE) * self.options.loop_count

    def figures(self) -> dict[str, Any]:
        """Nothing beyond the schedule's figures."""
        return {}

    def frames(self, schedule: ReplaySchedule, sink: FrameSink) -> Iterator[int]:
        """The first step opens the bag (and reads it into memory): -1; each further one
        sends a frame (image, then its truth) and gives its stamp."""
        with BagReader(self.options.bag) as bag:
            bag.require(topics.IMAGE, topics.IMAGE_TYPE)
            frames = self._preload(bag)
            yield -1
            for stamp, raw, truth in self._laps(bag, frames):
                sink.send(stamp, raw, schedule.due_ns())
                if truth is not None:
                    sink.send_truth(truth)
                yield stamp

    def _preload(self, bag: BagReader) -> list[BagFrame] | None:
        """The bag's frames in memory when it is at most ``preload_mb`` (no frame then
        waits for the disk or the MCAP decoder), else None: read as it plays."""
        if bag.size_bytes > self.preload_mb * 1e6:
            self.log(f"bag larger than preload_mb ({self.preload_mb:g} MB): read as it plays")
            return None
        t0 = time.monotonic()
        frames = list(self._bag_pass(bag))
        self.log(f"{len(frames)} frames read into memory in {time.monotonic() - t0:.1f} s")
        return frames

    def _laps(self, bag: BagReader, frames: list[BagFrame] | None) -> Iterator[BagFrame]:
        """(stamp, image CDR, truth CDR or None), loop_count times, from start_offset_s;
        each further lap's stamps shifted by the lap's length, so they keep increasing."""
        skip_ns = self.options.start_offset_s * NS
        for lap in range(self.options.loop_count):
            first = None
            for ps, raw, truth in frames if frames is not None else self._bag_pass(bag):
                first = ps if first is None else first
                if ps - first < skip_ns:
                    continue
                if lap == 0:
                    yield ps, raw, truth
                    continue
                s = ps + lap * self._lap_ns
                yield s, wire.with_stamp(raw, s), wire.with_stamp(truth, s) if truth else None
            if lap == 0:
                self._lap_ns = (ps - first + self.period_ns) if first is not None else 0

    @staticmethod
    def _bag_pass(bag: BagReader) -> Iterator[BagFrame]:
        """One pass over the bag: (stamp, image CDR, its ground truth's CDR or None)."""
        for stamp, image, truth in paired_messages(bag):
            yield stamp, image.raw, truth.raw if truth is not None else None


class WeldFrames:
    """A scenario's weld filmed where the head is: each frame rendered for the true
    deviation at its exposure (seam - head - robot error)."""

    def __init__(self, world: WeldWorld, wall_clock: bool,
                 head_at: Callable[[int, float], float], frame_ids: tuple[str, str]) -> None:
        self.world = world
        self.wall_clock = wall_clock
        self.head_at = head_at  # (stamp ns, fallback mm) -> the head's position (mm)
        self.camera_frame, self.seam_frame = frame_ids
        self.truths: list[float] = []  # the true deviation at every exposure (mm)

    def count(self) -> int:
        """Frames the scenario has."""
        return self.world.n_frames

    def _truth(self, k: int, stamp_ns: int) -> float:
        truth = self.world.truth_mm(k, self.head_at(stamp_ns, 0.0))
        self.truths.append(truth)
        return truth

    def drop(self, schedule: ReplaySchedule) -> bool:
        """Wall clock: the camera's buffer lost the next frame; the beam's deviation at its
        exposure still counts (beam on gap is over every exposure). False: none was left."""
        k = schedule.handled
        if k >= self.world.n_frames:
            return False
        self._truth(k, schedule.dropped_frame())
        self.world.skip(k)
        return True

    def frames(self, schedule: ReplaySchedule, sink: FrameSink) -> Iterator[int]:
        """Each step renders and sends the next frame (image, then its truth): its stamp."""
        rate = self.world.camera.frame_rate_hz
        while (k := schedule.handled) < self.world.n_frames:
            due = schedule.due_ns()
            stamp = due if due is not None and self.wall_clock else frame_stamp_ns(k, rate)
            truth = self._truth(k, stamp)
            frame = self.world.frame(k, truth)
            sink.send(stamp, wire.image(stamp, self.camera_frame, "mono8", frame), due)
            sink.send_truth(wire.point_stamped(stamp, self.seam_frame, truth * MM))
            yield stamp

    def figures(self) -> dict[str, Any]:
        """Beam on gap and the largest deviation over every exposure so far."""
        if not self.truths:
            return {}
        cl = closed_loop_figures(np.array(self.truths),
                                 np.arange(len(self.truths)) * self.world.camera.period_s)
        return {"beam_on_gap": float(cl["beam_on_gap_fraction"]),
                "max_abs_deviation_mm": float(cl["max_abs_deviation_mm"])}
