"""The true deviation of a real weld, from a seam path known beforehand.

A real weld has no ``/gap/ground_truth``; the paper took its truth from a
designed seam. A calibration weld does the same: a straight seam at a known
angle to the robot's path and a known lateral offset at the start
(``SeamPath.line``), or a seam whose lateral position was measured along it
(``SeamPath.from_csv``: ``distance_mm,lateral_mm`` rows, the distance from the
weld's start). The frames' stamps and the welding speed give each frame's
distance along the weld (the first frame at 0); where the bag records the head's
lateral position (``/welding_head/position``: the head moved, a closed loop),
the true deviation is the seam there less the head, else the seam itself (the
head on its path).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gap_tracking import topics, wire
from gap_tracking.bagio import BagReader
from gap_tracking.errors import BagError, ConfigError

PAPER_SPEED_MM_S = 2500.0 / 60.0  # the paper's 2.5 m/min


@dataclass(frozen=True)
class SeamPath:
    """The seam's lateral position (mm) against the distance along the weld (mm), welded
    at ``speed_mm_s``."""

    distance_mm: np.ndarray
    lateral_mm: np.ndarray
    speed_mm_s: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.speed_mm_s) and self.speed_mm_s > 0):
            raise ConfigError(f"weld speed must be > 0 mm/s, got {self.speed_mm_s}")
        d = self.distance_mm
        if d.size < 2 or d.shape != self.lateral_mm.shape or np.any(np.diff(d) <= 0) \
                or not np.all(np.isfinite(self.lateral_mm)):
            raise ConfigError("a seam path needs 2 points at least, distances rising, "
                              "finite positions")

    @classmethod
    def line(cls, angle_deg: float, offset_mm: float,
             speed_mm_s: float = PAPER_SPEED_MM_S) -> SeamPath:
        """A straight seam at ``angle_deg`` to the path (+: toward + deviation as the weld
        advances), ``offset_mm`` from the beam at the first frame."""
        if not (math.isfinite(angle_deg) and abs(angle_deg) < 45.0 and math.isfinite(offset_mm)):
            raise ConfigError(f"a seam line needs |angle| < 45 deg and a finite offset, got "
                              f"{angle_deg}, {offset_mm}")
        reach = 1e7  # mm: any weld
        return cls(np.array([0.0, reach]),
                   np.array([offset_mm, offset_mm + math.tan(math.radians(angle_deg)) * reach]),
                   speed_mm_s)

    @classmethod
    def parse_line(cls, text: str, speed_mm_s: float = PAPER_SPEED_MM_S) -> SeamPath:
        """``line`` from "ANGLE_DEG,OFFSET_MM"."""
        try:
            angle, offset = (float(v) for v in text.split(","))
        except ValueError:
            raise ConfigError(f"--seam-line takes ANGLE_DEG,OFFSET_MM, got {text!r}") from None
        return cls.line(angle, offset, speed_mm_s)

    @classmethod
    def from_csv(cls, path: str | Path, speed_mm_s: float = PAPER_SPEED_MM_S) -> SeamPath:
        """Rows ``distance_mm,lateral_mm`` (a header line allowed)."""
        path = Path(path)
        if not path.is_file():
            raise ConfigError(f"seam path {path} does not exist")
        try:
            rows = np.loadtxt(path, delimiter=",", ndmin=2)
        except ValueError:
            try:  # a header line
                rows = np.loadtxt(path, delimiter=",", ndmin=2, skiprows=1)
            except ValueError as exc:
                raise ConfigError(f"seam path {path}: not distance_mm,lateral_mm rows "
                                  f"({str(exc).splitlines()[0]})") from None
        if rows.shape[1] != 2:
            raise ConfigError(f"seam path {path}: {rows.shape[1]} columns, expected 2 "
                              f"(distance_mm,lateral_mm)")
        return cls(rows[:, 0].astype(float), rows[:, 1].astype(float), speed_mm_s)

    def lateral_at(self, t_s: np.ndarray) -> np.ndarray:
        """The seam's lateral position (mm) at ``t_s`` (s from the first frame); NaN beyond
        the path's ends."""
        d = np.asarray(t_s, dtype=float) * self.speed_mm_s
        return np.interp(d, self.distance_mm, self.lateral_mm, left=np.nan, right=np.nan)

    def deviation_mm(self, bag: str | Path) -> dict[int, float]:
        """The true deviation of each frame of ``bag`` (an image bag or a run bag): {stamp
        ns: mm}; the head's recorded position taken out where the bag has it."""
        with BagReader(bag) as reader:
            found = reader.topics
            frames_topic = next((t for t in (topics.IMAGE, topics.MEASUREMENT)
                                 if t in found and reader.count(t)), None)
            if frames_topic is None:
                raise BagError(f"{bag}: neither {topics.IMAGE} nor {topics.MEASUREMENT}: "
                               f"no frames to give a truth")
            stamps = np.array(sorted(wire.stamp_of(m.raw)
                                     for m in reader.messages([frames_topic])), np.int64)
            head = {}
            if found.get(topics.HEAD_POSITION) == topics.POINT_TYPE:
                for m in reader.messages([topics.HEAD_POSITION]):
                    ns, _, y = wire.read_point_stamped(m.raw)
                    head[ns] = y * 1e3
        seam = self.lateral_at((stamps - stamps[0]) * 1e-9)
        if head:
            hs = np.array(sorted(head), np.int64)
            seam = seam - np.interp(stamps, hs, np.array([head[int(s)] for s in hs]))
        return {int(s): float(v) for s, v in zip(stamps, seam)}
