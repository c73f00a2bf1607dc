"""Frames out of a bag, paired with their ground truth, in stamp order, streamed."""

from __future__ import annotations

import struct
from collections import deque
from pathlib import Path
from typing import Iterator

from gap_tracking import topics, wire
from gap_tracking.bagio import BagMessage, BagReader
from gap_tracking.camera.frame import Frame
from gap_tracking.config import CameraGeometry
from gap_tracking.errors import BagError, FrameError
from gap_tracking.measurement.frames import image_to_array

# An image waits at most this long (log time) for its ground truth message.
TRUTH_WAIT_NS = 5_000_000


def open_image_bag(path: str | Path) -> BagReader:
    """Open a bag and check it carries images; BagError naming the problem otherwise."""
    bag = BagReader(path)
    try:
        bag.require(topics.IMAGE, topics.IMAGE_TYPE)
    except BagError:
        bag.close()
        raise
    return bag


def paired_messages(bag: BagReader, in_place: bool = False
                    ) -> Iterator[tuple[int, BagMessage, BagMessage | None]]:
    """Each image message of the bag with the ground-truth message of its header stamp:
    (stamp ns, image, truth or None). None when the bag has no ground truth, or none of
    that stamp came within ``TRUTH_WAIT_NS`` (log time) of the image. ``in_place``: the
    messages' bytes views into the mapped file (``BagReader.messages_in_place``)."""
    has_truth = bag.topics.get(topics.GROUND_TRUTH) == topics.POINT_TYPE
    wanted = [topics.IMAGE] + ([topics.GROUND_TRUTH] if has_truth else [])
    truth: dict[int, BagMessage] = {}
    waiting: deque[tuple[int, BagMessage]] = deque()
    for m in (bag.messages_in_place if in_place else bag.messages)(wanted):
        stamp = wire.stamp_of(m.raw)
        if m.topic == topics.GROUND_TRUTH:
            truth[stamp] = m
        else:
            waiting.append((stamp, m))
        while waiting and (not has_truth or waiting[0][0] in truth
                           or waiting[0][0] < m.log_time_ns - TRUTH_WAIT_NS):
            s, image = waiting.popleft()
            yield s, image, truth.pop(s, None)
    for s, image in waiting:
        yield s, image, truth.pop(s, None)


def iter_bag_frames(path: str | Path, camera: CameraGeometry) -> Iterator[Frame]:
    """Stream the frames of a bag with their ground truth (NaN when the bag has none).

    Raises BagError for an unusable bag and FrameError (naming the frame) for
    an image of a wrong encoding or size.
    """
    with open_image_bag(path) as bag:
        for index, (stamp, image, truth) in enumerate(paired_messages(bag, in_place=True)):
            try:  # the pixels a view into the mapped file, never copied
                pixels = image_to_array(wire.read_image(image.raw), camera)
            except (FrameError, struct.error) as exc:
                why = exc if isinstance(exc, FrameError) else "truncated image message"
                raise FrameError(f"{bag.path}: frame {index} (stamp {stamp} ns): {why}") \
                    from None
            y = wire.read_point_stamped(truth.raw)[2] if truth is not None else float("nan")
            yield Frame(index, stamp, pixels, y)
