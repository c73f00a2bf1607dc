"""offset_command: /gap/estimate -> /welding_head/cmd_twist and/or /welding_head/cmd_offset.

Thin adapter over ``OffsetController``. Commands carry the estimate's
(frame's) stamp; after each, /welding_head/cmd_sent (TimeReference) says
when it left, for the frame-to-command latency. ``~/enable``
(std_srvs/SetBool) switches tracking on/off. A watchdog (wall clock) stops
motion when estimates stop or stay invalid longer than
``command.watchdog_s``: zero velocity, offset held; diagnostics say so;
tracking resumes with the next valid estimate.
"""

from __future__ import annotations

import math
import time

from geometry_msgs.msg import PointStamped, PoseWithCovarianceStamped, TwistStamped
from rclpy.node import Node
from sensor_msgs.msg import TimeReference
from std_srvs.srv import SetBool

from gap_tracking import topics, wire
from gap_tracking.command.controller import Command, OffsetController
from gap_tracking.config import CommandParams
from gap_tracking.nodes.common import (MM, NS, STATE_QOS, STREAM_QOS, Diagnostics, Readiness,
                                       declare_section, run_nodes)

WATCHDOG_CHECK_HZ = 200.0


class OffsetCommandNode(Node):
    """Turns estimates into robot correction commands."""

    def __init__(self) -> None:
        super().__init__("offset_command")
        self.params = declare_section(self, "command", CommandParams)
        self.controller = OffsetController(self.params)
        self.diag = Diagnostics(self)
        self.ready = Readiness(self)
        self.head_mm: float | None = None
        self.last_stamp = 0
        self.last_good_wall = None
        self.watchdog_active = False
        p = self.params
        self.pub_twist = self.ready.publisher(TwistStamped, topics.CMD_TWIST, STREAM_QOS) \
            if p.publish_twist else None
        self.pub_offset = self.ready.publisher(PointStamped, topics.CMD_OFFSET, STREAM_QOS) \
            if p.publish_offset else None
        self.pub_sent = self.ready.publisher(TimeReference, topics.CMD_SENT, STREAM_QOS)
        self.ready.subscription(PoseWithCovarianceStamped, topics.ESTIMATE, self.on_estimate,
                                STREAM_QOS)
        self.ready.subscription(PointStamped, topics.HEAD_POSITION, self.on_head, STATE_QOS)
        self.create_service(SetBool, "~/enable", self.on_enable)
        self.create_timer(1.0 / WATCHDOG_CHECK_HZ, self.on_watchdog)

    def on_head(self, raw: bytes) -> None:
        """Position feedback (m)."""
        self.head_mm = self.diag.head_mm(raw, self.head_mm)

    def on_estimate(self, raw: bytes) -> None:
        """Command from one estimate."""
        msg = self.diag.read(wire.read_pose_y, raw)
        if msg is None:
            return
        stamp, _, y = msg
        cmd = self.controller.update(y / MM if math.isfinite(y) else math.nan, stamp / NS,
                                     self.head_mm)
        if math.isfinite(y):
            self.last_good_wall = time.monotonic()
            if self.watchdog_active:
                self.watchdog_active = False
                self.get_logger().info("estimates are back: tracking resumed")
        self.last_stamp = stamp
        self._publish(cmd, stamp)
        self.pub_sent.publish(wire.time_reference(stamp, self.params.command_frame_id,
                                                  time.time_ns(), "offset_command"))

    def on_watchdog(self) -> None:
        """Stop motion when valid estimates have stopped for longer than watchdog_s."""
        if self.last_good_wall is None:
            return
        quiet = time.monotonic() - self.last_good_wall
        self.diag.values["since_last_estimate_s"] = f"{quiet:.3f}"
        if quiet > self.params.watchdog_s and self.controller.enabled:
            if not self.watchdog_active:
                self.watchdog_active = True
                self.diag.count("watchdog_trips")
                self.get_logger().warning(
                    f"no valid estimate for {quiet:.3f} s: zero velocity, offset held")
            self.controller.velocity_mm_s = 0.0
            self.controller.integral_mm_s = 0.0
            cmd = Command(0.0, self.controller.offset_mm, "watchdog")
            self._publish(cmd, self.last_stamp)
        self.diag.values["state"] = "watchdog" if self.watchdog_active else \
            self.controller.state
        self.diag.level = 1 if self.watchdog_active else 0
        self.diag.message = ("watchdog: no valid estimates, motion stopped"
                             if self.watchdog_active else "ok")

    def _publish(self, cmd: Command, stamp: int) -> None:
        frame_id = self.params.command_frame_id
        if self.pub_twist is not None:
            self.pub_twist.publish(wire.twist_stamped(stamp, frame_id, cmd.velocity_mm_s * MM))
        if self.pub_offset is not None:
            self.pub_offset.publish(wire.point_stamped(stamp, frame_id, cmd.offset_mm * MM))
        self.diag.count("commands")

    def on_enable(self, request: SetBool.Request, response: SetBool.Response
                  ) -> SetBool.Response:
        """Enable (true) or disable (false) tracking."""
        self.controller.enabled = bool(request.data)
        response.success = True
        response.message = "tracking enabled" if request.data else "tracking disabled"
        return response


def main(args: list[str] | None = None) -> int:
    """Run the node."""
    return run_nodes([OffsetCommandNode], args)


if __name__ == "__main__":
    raise SystemExit(main())
