"""Estimates for 1 s, then none: the command node's velocity commands and its watchdog's
diagnostics."""

import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseWithCovarianceStamped, TwistStamped

from probe_lib import await_ready

rclpy.init()
node = rclpy.create_node("probe")
twists, diags = [], []
node.create_subscription(TwistStamped, "/welding_head/cmd_twist",
                         lambda m: twists.append((time.monotonic(), m.twist.linear.y)), 100)
node.create_subscription(DiagnosticArray, "/diagnostics",
                         lambda m: diags.extend((s.level, s.message) for s in m.status
                                                if s.name.startswith("offset_command")), 10)
pub = node.create_publisher(PoseWithCovarianceStamped, "/gap/estimate", 100)
await_ready(node, ["offset_command"], pub)
k = 0
t_stop = time.monotonic() + 1.0
while time.monotonic() < t_stop:  # 1 s of estimates: gap 0.2 mm to the side
    msg = PoseWithCovarianceStamped()
    ns = 1_700_000_000_000_000_000 + k * 1_000_000
    msg.header.stamp.sec, msg.header.stamp.nanosec = ns // 10**9, ns % 10**9
    msg.pose.pose.position.y = 0.2e-3
    pub.publish(msg)
    k += 1
    rclpy.spin_once(node, timeout_sec=0.001)
stopped = time.monotonic()
while time.monotonic() < stopped + 2.5:
    rclpy.spin_once(node, timeout_sec=0.05)
moving = [v for t, v in twists if t < stopped]
after = [v for t, v in twists if t > stopped + 0.2]
print(max(abs(v) for v in moving) if moving else 0.0, len(after),
      max((abs(v) for v in after), default=-1.0),
      any("watchdog" in d and level == DiagnosticStatus.ERROR for level, d in diags))
node.destroy_node()
rclpy.try_shutdown()
