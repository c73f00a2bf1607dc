"""The command node stopped (SIGINT, argv: its pid) while the head moves: what it
commands after."""

import json
import os
import signal
import sys
import time

import rclpy
from geometry_msgs.msg import PointStamped

from probe_lib import wait_for_command_node

rclpy.init()
node = rclpy.create_node("stop_probe")
offsets = []  # (written: DDS source timestamp, s; offset, m)
node.create_subscription(PointStamped, "/welding_head/cmd_offset",
                         lambda m, info: offsets.append((info["source_timestamp"] * 1e-9,
                                                         m.point.y)), 5000)
pub = node.create_publisher(PointStamped, "/gap/path_position", 5000)
wait_for_command_node(node, pub)
start = time.time_ns()
for k in range(300):  # the gap moving at 4 mm/s, stamped on the system clock: a live camera
    msg = PointStamped()
    now = time.time_ns()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(now, 10**9)
    msg.point.y = 4e-3 * (now - start) * 1e-9
    pub.publish(msg)
    rclpy.spin_once(node, timeout_sec=0.001)
stopped = time.time()
os.kill(int(sys.argv[1]), signal.SIGINT)  # stopped while moving, long before the watchdog
end = time.monotonic() + 1.5  # the node drains for 0.3 s, its watchdog would trip at 0.05
while time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.02)
moving = sum(1 for (_, y), (_, y0) in zip(offsets[1:], offsets) if y != y0)
after = [y for t, y in offsets if t > stopped]
print(json.dumps({"moving": moving, "after": after}), flush=True)
node.destroy_node()
rclpy.try_shutdown()
