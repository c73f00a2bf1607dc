"""The welding head's position as a node hears it on /welding_head/position."""

from __future__ import annotations

import time
from collections import deque
from typing import Callable

from gap_tracking import wire
from gap_tracking.nodes.common.diagnostics import Diagnostics
from gap_tracking.servo.feedback import HeadHistory
from gap_tracking.units import MM


class HeadFeed:
    """The stamped head positions a node has heard (``history``, mm), for its frames:
    malformed messages and frames that needed more than interpolation are counted in
    the node's diagnostics."""

    def __init__(self, diag: Diagnostics) -> None:
        self.diag = diag
        self.history = HeadHistory()

    def take(self, raw: bytes) -> int | None:
        """Add the position of a /welding_head/position message (m); its stamp, or None
        if the message is malformed."""
        msg = self.diag.read(wire.read_point_stamped, raw, work=False)
        if msg is None:
            return None
        self.history.add(msg[0], msg[2] / MM)
        return msg[0]

    def at(self, stamp_ns: int, fallback_mm: float) -> float:
        """The head position (mm) at a frame's stamp, ``fallback_mm`` while none is known;
        counts every frame that needed more than interpolation (``head_<source>``)."""
        at = self.history.at(stamp_ns)
        if at.source != "interpolated":
            self.diag.count(f"head_{at.source}")
        return fallback_mm if at.position_mm is None else at.position_mm


class HeadWait:
    """Stamped messages waiting for the head's feedback to reach their stamp, ``wait_s``
    at most (0: none waits), then handed to ``handle`` in order (``head_waits`` counts
    the ones that waited). The head's motion is the loop's own: a position extrapolated
    past the feedback is an error the loop feeds back, a wait is dead time it can lead
    over."""

    def __init__(self, feed: HeadFeed, handle: Callable[[bytes], None], wait_s: float) -> None:
        self.feed, self.handle, self.wait_s = feed, handle, max(wait_s, 0.0)
        self._waiting: deque[tuple[float, bytes]] = deque()  # (since, message CDR)

    def offer(self, raw: bytes) -> None:
        """Handle ``raw`` now, or once the feedback reaches its stamp (in order)."""
        newest = self.feed.history.newest_ns
        if self.wait_s <= 0 or len(raw) < 12 or newest is None \
                or not self._waiting and wire.stamp_of(raw) <= newest:
            self.handle(raw)  # (a malformed one is rejected at once)
            return
        self._waiting.append((time.monotonic(), bytes(raw)))
        self.feed.diag.count("head_waits")
        self.release()

    def release(self) -> None:
        """Hand over the waiting messages whose stamp the feedback reached, or that
        waited ``wait_s``, in order."""
        newest = self.feed.history.newest_ns or 0
        now = time.monotonic()
        while self._waiting:
            since, raw = self._waiting[0]
            if wire.stamp_of(raw) > newest and now - since < self.wait_s:
                return
            self._waiting.popleft()
            self.handle(raw)

    def clear(self) -> None:
        """Forget the waiting messages."""
        self._waiting.clear()
