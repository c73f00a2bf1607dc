"""camera_replay: a rosbag2 bag's frames -> /camera/ir/image_raw, open loop.

The bag's image and ground-truth messages are published as they are stored
(serialized CDR, never decoded), paced by their stamps at ``rate`` (0 = as
fast as the graph takes them), ``loop_count`` times (stamps shifted so they
keep increasing), from ``start_offset_s``; a bag of at most ``preload_mb`` is
read into memory first. Each frame's send time goes on
/camera/ir/frame_sent, so a run measures frame-to-command latency.

What to send is ``camera.sources.BagFrames``; the start gate, lock-step,
pause and step, and the end are the frame source's (``frame_source``).
``weld_sim`` is the other frame source: a weld rendered in closed loop.
"""

from __future__ import annotations

import time
from typing import Any, Iterator

from gap_tracking.camera.sources import BagFrames
from gap_tracking.graph import ReplayModes
from gap_tracking.nodes.common.process import run_nodes
from gap_tracking.nodes.frame_source import FrameSourceNode, Parameters


class CameraReplayNode(FrameSourceNode):
    """A bag's frames into the graph, at the stamps' pace (``rate``) or in lock-step."""

    NAME = "camera_replay"
    MODE = "replay"
    OWN: Parameters = {
        "bag": ("", "the rosbag2 folder (MCAP or sqlite3) of frames"),
        "loop_count": (1, "replay the frames this many times, each lap's stamps shifted on"),
        "start_offset_s": (0.0, "start this far into the bag (s)"),
        "preload_mb": (2048.0, "hold the bag's frames in memory up to this size (MB)"),
    }

    def make_source(self, p: dict[str, Any]) -> BagFrames:
        """The bag's frames (opened at the start)."""
        return BagFrames(self.options, self._period_ns, float(p["preload_mb"]),
                         self.get_logger().info)

    def modes(self) -> ReplayModes:
        """Lock-step or paced."""
        return ReplayModes(self.lockstep)

    def open_source(self, frames: Iterator[int]) -> None:
        """Open the bag (and read it into memory) while the graph matches."""
        next(frames)

    def start_ticker(self) -> None:
        """Paced (or, at rate 0, unpaced): a timer at the frames' pace."""
        rate = self.schedule.rate
        period = 0.0 if rate <= 0 else 1.0 / (self.camera.frame_rate_hz * rate)
        self._ticker = self.create_timer(max(period, 1e-4), self.on_tick)

    def on_tick(self) -> None:
        """Publish every frame whose time has come."""
        late = self.schedule.late
        n = self.schedule.paced_due(time.monotonic_ns(), time.time_ns())
        if self.schedule.late > late:
            self.diag.count("late_frames", self.schedule.late - late)
        for _ in range(n):
            if not self._next():
                return


def main(args: list[str] | None = None) -> int:
    """Run the node; exits when the replay is done."""
    return run_nodes([CameraReplayNode], args)


if __name__ == "__main__":
    raise SystemExit(main())
