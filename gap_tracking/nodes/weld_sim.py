"""weld_sim: a weld simulated in closed loop -> /camera/ir/image_raw.

Each frame is rendered from the scenario's seam minus the head position *at
the frame's stamp* (the stamped /welding_head/position feedback,
interpolated, or extrapolated over at most 20 ms), so the tracking really
steers the head; /gap/ground_truth carries the true deviation of each frame.

Without lock-step the world runs on the system clock, as a cell does: frame
k is exposed at start + k frame periods (its stamp, on the system clock the
servo simulation also runs on) and rendered as soon as that time has come;
``rate`` must then be 1. Like a camera driver, it holds at most
``buffer_frames`` frames for a tracker that is behind and drops the older
ones, so a stall leaves no backlog. A frame sent more than 4 ms after its
stamp is counted late, and the final log line says whether the run kept
real time and how many frames it dropped. In lock-step frame k + 1 waits for
the estimate and the head position of frame k: the run is deterministic.

What to send is ``camera.sources.WeldFrames`` over ``camera.world.WeldWorld``,
the world the ROS-free ``closed_loop`` steps too; the start gate, lock-step,
pause and step, and the end are the frame source's (``frame_source``).
``camera_replay`` is the other frame source: a bag, open loop.
"""

from __future__ import annotations

import time
from typing import Any

from geometry_msgs.msg import PointStamped
from rclpy.context import Context

from gap_tracking import topics
from gap_tracking.camera.scenarios import get_scenario
from gap_tracking.camera.schedule import BUFFER_FRAMES
from gap_tracking.camera.sources import WeldFrames
from gap_tracking.camera.world import WeldWorld
from gap_tracking.config import FrameIds, RendererParams
from gap_tracking.graph import WeldSimModes
from gap_tracking.nodes.common.head import HeadFeed
from gap_tracking.nodes.common.local_bus import LocalBus
from gap_tracking.nodes.common.params import declare_section
from gap_tracking.nodes.common.process import run_nodes
from gap_tracking.nodes.common.qos import STATE_QOS
from gap_tracking.nodes.frame_source import FrameSourceNode, Parameters

WALL_TICK_LEAD_NS = 100_000  # on the wall clock, a frame's exposure precedes its tick by this


class WeldSimNode(FrameSourceNode):
    """A scenario's weld rendered where the simulated head is, on the system clock (as a
    cell runs) or in lock-step."""

    NAME = "weld_sim"
    MODE = "closed_loop"
    OWN: Parameters = {
        "scenario": ("", "the scenario to render (gap-tracking scenarios)"),
        "seed": (-1, "the scenario's noise seed (-1: its own)"),
        "buffer_frames": (BUFFER_FRAMES, "on the wall clock: frames the camera holds for a "
                                         "reader that is behind; older ones are dropped"),
    }

    def __init__(self, bus: LocalBus | None = None, context: Context | None = None) -> None:
        super().__init__(bus, context)
        self.ready.subscription(PointStamped, topics.HEAD_POSITION, self.on_head, STATE_QOS,
                                local=False)

    def make_source(self, p: dict[str, Any]) -> WeldFrames:
        """The weld, its frames' backgrounds rendered ahead, and the head it sees."""
        seam_frame = declare_section(self, "frames", FrameIds).seam  # the truth's
        renderer = declare_section(self, "renderer", RendererParams)
        world = WeldWorld(get_scenario(self.options.scenario), self.camera, renderer,
                          self.options.seed)
        self.get_logger().info(f"closed loop: {world.n_frames} frame backgrounds rendered "
                               f"ahead in {world.render_ahead():.1f} s")
        self.head = HeadFeed(self.diag)
        return WeldFrames(world, self.options.wall_clock, self.head.at,
                          (self.camera.frame_id, seam_frame))

    def modes(self) -> WeldSimModes:
        """On the wall clock or in lock-step."""
        return WeldSimModes(self.lockstep)

    def start_ticker(self) -> None:
        """The first exposure just before the first tick: each tick then comes just after
        a frame's exposure time."""
        period = self._period_ns
        self.schedule.start_wall_clock(time.time_ns() + period - WALL_TICK_LEAD_NS)
        self._ticker = self.create_timer(self.camera.period_s, self.on_wall_tick)

    def on_wall_tick(self) -> None:
        """Drop the frames the camera's buffer lost, send those exposed whose head position
        is known (the camera sees the head where it really was; ``camera.schedule``: how
        long a frame waits for it)."""
        if self._frames is None:
            return
        due = self.schedule.wall_clock_due(time.time_ns())
        for _ in range(due.drop):
            if not self._drop_frame():
                self._next()  # every frame is exposed: the end
                return
        for _ in range(due.send):
            if not self._next():
                return

    def on_head(self, raw: bytes) -> None:
        """The head's stamped lateral position (m)."""
        stamp = self.head.take(raw)
        if stamp is None:
            return
        self.schedule.head(stamp)
        if self.wall_clock and self._ticker is not None:
            self.on_wall_tick()  # a frame may have been waiting for this position
        self._maybe_release()

    def _drop_frame(self) -> bool:
        """The camera's buffer lost the next frame. False: none was left."""
        assert isinstance(self.source, WeldFrames)
        if not self.source.drop(self.schedule):
            return False
        self.diag.count("dropped_frames")
        return True


def main(args: list[str] | None = None) -> int:
    """Run the node; exits when the simulated weld is done."""
    return run_nodes([WeldSimNode], args)


if __name__ == "__main__":
    raise SystemExit(main())
