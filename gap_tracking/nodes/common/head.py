"""The welding head's position as a node hears it on /welding_head/position."""

from __future__ import annotations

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
