"""A setpoint running away at 10 mm/s, then silence: the simulated servo's positions."""

import time

import rclpy
from geometry_msgs.msg import PointStamped

from probe_lib import await_ready

rclpy.init()
node = rclpy.create_node("robot_side_probe")
seen = []
node.create_subscription(PointStamped, "/welding_head/position",
                         lambda m: seen.append((time.monotonic(), m.point.y)), 100)
pub = node.create_publisher(PointStamped, "/welding_head/cmd_offset", 100)
await_ready(node, ["servo_sim"], pub)
t0 = time.monotonic()
while time.monotonic() < t0 + 0.5:  # a setpoint running away at 10 mm/s, then silence
    msg = PointStamped()
    ns = time.time_ns()
    msg.header.stamp.sec, msg.header.stamp.nanosec = ns // 10**9, ns % 10**9
    msg.point.y = 10e-3 * (time.monotonic() - t0)
    pub.publish(msg)
    rclpy.spin_once(node, timeout_sec=0.001)
stopped = time.monotonic()
while time.monotonic() < stopped + 1.0:
    rclpy.spin_once(node, timeout_sec=0.01)
before = [y for t, y in seen if t0 < t < stopped]
after = [y for t, y in seen if t > stopped + 0.2]
print(max(before) - min(before), len(after), max(after) - min(after))
node.destroy_node()
rclpy.try_shutdown()
