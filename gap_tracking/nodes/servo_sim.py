"""servo_sim: /welding_head/cmd_offset or cmd_twist -> /welding_head/position.

Thin adapter over ``ServoAxis``, on one of two clocks (``servo.clock``):

* ``stamps`` (lock-step runs, bags): the axis runs in frame time. Each
  command advances it to the command's stamp (so a slowed-down or lock-step
  replay sees the same dynamics as real time) and the position is published
  with that stamp, at most ``servo.publish_rate_hz`` times per second of
  frame time. While no command comes, a slow wall-clock timer republishes
  the latest position (``KEEPALIVE_S``).
* ``system`` (the closed loop on the wall clock, as a cell runs): the axis
  runs on the system clock, the clock of the frames' stamps. A timer at
  ``servo.publish_rate_hz`` (the robot interface's feedback cycle) advances
  it to now and publishes the position stamped now; a command acts
  ``servo.dead_time_s`` after it *arrives*, whatever its stamp says.
"""

from __future__ import annotations

import time

from geometry_msgs.msg import PointStamped, TwistStamped
from rclpy.context import Context
from rclpy.node import Node

from gap_tracking import topics, wire
from gap_tracking.graph import ServoModes
from gap_tracking.config import FrameIds, ServoParams
from gap_tracking.nodes.common.diagnostics import Diagnostics
from gap_tracking.nodes.common.local_bus import LocalBus
from gap_tracking.nodes.common.params import declare_section
from gap_tracking.nodes.common.process import GapTrackingNode, run_nodes
from gap_tracking.nodes.common.qos import ROBOT_QOS, STATE_QOS
from gap_tracking.nodes.common.readiness import Readiness
from gap_tracking.servo.model import ServoAxis
from gap_tracking.units import MM, NS

KEEPALIVE_S = 0.1
SERVO_HARDWARE_ID = "welding_head_sim"  # the simulated axis, in /diagnostics


class ServoSimNode(GapTrackingNode, Node):
    """Simulates the head's lateral axis."""

    def __init__(self, bus: LocalBus | None = None, context: Context | None = None) -> None:
        super().__init__("servo_sim", context=context)
        p = declare_section(self, "servo", ServoParams)
        self.base_frame = declare_section(self, "frames", FrameIds).base  # the head position's
        self.params = p
        self.axis = ServoAxis(p)
        self.diag = Diagnostics(self, "simulated axis", SERVO_HARDWARE_ID)
        self.ready = Readiness(self, "servo_sim", ServoModes(p.input), bus)
        self.last_ns = 0
        self.next_publish_ns = 0
        self.cycle_ns = int(round(NS / p.publish_rate_hz))
        self.last_publish_wall = 0.0
        self._timed_out = False
        self._last_value = float("nan")  # the last command's value (m or m/s)
        self.pub = self.ready.publisher(PointStamped, topics.HEAD_POSITION, STATE_QOS)
        # One command topic, read one way (the graph's table picks it by servo.input): an
        # absolute setpoint (m) or a lateral velocity (m/s).
        if p.input == "offset":
            self._decode, self._command = wire.read_point_stamped, self.axis.command_offset
        else:
            self._decode, self._command = wire.read_twist_y, self.axis.command_velocity
        self.ready.subscription(PointStamped, topics.CMD_OFFSET, self.on_command, ROBOT_QOS)
        self.ready.subscription(TwistStamped, topics.CMD_TWIST, self.on_command, ROBOT_QOS)
        self.system_clock = p.clock == "system"
        self.origin_ns = self.now_ns()  # system clock: axis time is seconds since this
        if self.system_clock:
            self.axis.step(0.0)
            self.create_timer(1.0 / p.publish_rate_hz, self.on_cycle)
        else:
            self.create_timer(KEEPALIVE_S, self.on_keepalive)

    def on_command(self, raw: bytes) -> None:
        """One command (m or m/s): queue it on the axis; in frame time, advance to its stamp.

        A command that repeats the last one (a held setpoint, a zero velocity: what a
        command node sends while it holds the head at the end of a stream) is state
        that keeps coming, not work to finish before stopping: a stopped process drains
        once the commands change nothing, not only once they cease. It is input all the
        same: an axis held by its commands is not one whose commands stopped."""
        msg = self.diag.read(self._decode, raw, work=False)
        if msg is None:
            return
        t, _, value = msg
        self.diag.received(work=value != self._last_value)
        self._last_value = value
        if self.system_clock:
            self._command((self.now_ns() - self.origin_ns) / NS, value / MM)
            self.diag.count("commands")
            return
        self._command(t / NS, value / MM)
        self._advance(t)

    def on_cycle(self) -> None:
        """System clock: one feedback cycle, the axis advanced to now."""
        now = self.now_ns()
        self.axis.step((now - self.origin_ns) / NS)
        self.last_ns = now
        self.publish()

    def _advance(self, t_ns: int) -> None:
        if t_ns > self.last_ns:
            self.axis.step(t_ns / NS)
            self.last_ns = t_ns
        self.diag.count("commands")
        if self.last_ns >= self.next_publish_ns:
            self.next_publish_ns = self.last_ns + self.cycle_ns - self.cycle_ns // 10
            self.publish()

    def on_keepalive(self) -> None:
        """Republish the latest position while no command has come for a while."""
        if time.monotonic() - self.last_publish_wall >= KEEPALIVE_S:
            self.publish()

    def publish(self) -> None:
        """Publish the latest position, stamped with the axis time."""
        self.pub.publish(wire.point_stamped(self.last_ns, self.base_frame,
                                            self.axis.position_mm * MM))
        self.last_publish_wall = time.monotonic()
        self.diag.values["position_mm"] = f"{self.axis.position_mm:.4f}"
        if self.axis.timed_out and not self._timed_out:
            self.diag.count("command_timeouts")
            self.get_logger().warning("no command for longer than servo.command_timeout_s: "
                                      "axis stopped")
        self._timed_out = self.axis.timed_out


def main(args: list[str] | None = None) -> int:
    """Run the node."""
    return run_nodes([ServoSimNode], args)


if __name__ == "__main__":
    raise SystemExit(main())
