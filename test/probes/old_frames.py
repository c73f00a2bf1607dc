"""Estimates of frames exposed long ago (argv: their age, s): the velocity commands, and
when the head is at rest after they stop."""

import sys
import time

import rclpy
from geometry_msgs.msg import PoseWithCovarianceStamped, TwistStamped

from probe_lib import await_ready

rclpy.init()
node = rclpy.create_node("probe")
twists = []
node.create_subscription(TwistStamped, "/welding_head/cmd_twist",
                         lambda m: twists.append((time.monotonic(), m.twist.linear.y)), 100)
pub = node.create_publisher(PoseWithCovarianceStamped, "/gap/estimate", 100)
await_ready(node, ["offset_command"], pub)
age_ns = int(float(sys.argv[1]) * 1e9)
t_stop = time.monotonic() + 0.5
while time.monotonic() < t_stop:  # 0.5 s of estimates (the setpoint stays off the travel
    # limit), each frame exposed age_ns ago, the gap 0.01 mm to the side
    msg = PoseWithCovarianceStamped()
    ns = time.time_ns() - age_ns
    msg.header.stamp.sec, msg.header.stamp.nanosec = ns // 10**9, ns % 10**9
    msg.pose.pose.position.y = 0.01e-3
    pub.publish(msg)
    rclpy.spin_once(node, timeout_sec=0.001)
stopped = time.monotonic()
while time.monotonic() < stopped + 1.5:
    rclpy.spin_once(node, timeout_sec=0.01)
moving = [v for t, v in twists if stopped - 0.05 < t < stopped]
at_rest = next((t for t, v in twists if t > stopped and v == 0.0), None)
print(max(abs(v) for v in moving) if moving else 0.0,
      -1.0 if at_rest is None else at_rest - stopped)
node.destroy_node()
rclpy.try_shutdown()
