"""Frames out of a bag, paired with their ground truth, in stamp order, streamed."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

from gap_tracking import topics
from gap_tracking.bagio import BagReader, stamp_ns_of
from gap_tracking.config import CameraGeometry
from gap_tracking.errors import BagError, FrameError
from gap_tracking.measurement.frames import image_to_array

# An image waits at most this long (log time) for its ground truth message.
TRUTH_WAIT_NS = 5_000_000


@dataclass(frozen=True)
class BagFrame:
    """A frame from a bag: index, header stamp (ns), (H, W) image, true deviation (mm or
    NaN; ``truth_m`` the bag's own value, m, which a run bag carries on unchanged)."""

    index: int
    stamp_ns: int
    image: np.ndarray
    truth_m: float

    @property
    def truth_mm(self) -> float:
        """The true deviation, mm (NaN: none in the bag)."""
        return self.truth_m * 1e3  # as evaluation reads a run bag's metres


def open_image_bag(path: str | Path) -> BagReader:
    """Open a bag and check it carries images; BagError naming the problem otherwise."""
    bag = BagReader(path)
    try:
        bag.require(topics.IMAGE, topics.IMAGE_TYPE)
    except BagError:
        bag.close()
        raise
    return bag


def iter_bag_frames(path: str | Path, camera: CameraGeometry) -> Iterator[BagFrame]:
    """Stream the frames of a bag with their ground truth (NaN when the bag has none).

    Raises BagError for an unusable bag and FrameError (naming the frame) for
    an image of a wrong encoding or size.
    """
    with open_image_bag(path) as bag:
        has_truth = bag.topics.get(topics.GROUND_TRUTH) == topics.POINT_TYPE
        wanted = [topics.IMAGE] + ([topics.GROUND_TRUTH] if has_truth else [])
        waiting: deque[tuple[int, np.ndarray]] = deque()
        truth: dict[int, float] = {}
        index = 0
        for m in bag.messages(wanted):
            msg = m.decode()
            stamp = stamp_ns_of(msg)
            if m.topic == topics.GROUND_TRUTH:
                truth[stamp] = float(msg.point.y)
            else:
                try:
                    waiting.append((stamp, image_to_array(msg, camera)))
                except FrameError as exc:
                    raise FrameError(f"{bag.path}: frame {index + len(waiting)} "
                                     f"(stamp {stamp} ns): {exc}") from None
            while waiting and (not has_truth or waiting[0][0] in truth
                               or waiting[0][0] < m.log_time_ns - TRUTH_WAIT_NS):
                s, image = waiting.popleft()
                yield BagFrame(index, s, image, truth.pop(s, float("nan")))
                index += 1
        while waiting:
            s, image = waiting.popleft()
            yield BagFrame(index, s, image, truth.pop(s, float("nan")))
            index += 1
