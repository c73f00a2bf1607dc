"""A robot interface with a 100 ms deadline on the commands: missed while the command
node runs, and once it falls silent."""

import json
import time

import rclpy
from geometry_msgs.msg import PointStamped
from rclpy.duration import Duration
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.qos import QoSProfile
from std_srvs.srv import SetBool

from probe_lib import wait_for_command_node

rclpy.init()
node = rclpy.create_node("robot_interface_probe")
missed, got = [], []
qos = QoSProfile(depth=10)
qos.deadline = Duration(seconds=0.1)  # the robot side wants a setpoint every 100 ms
node.create_subscription(
    PointStamped, "/welding_head/cmd_offset", lambda m: got.append(time.monotonic()), qos,
    event_callbacks=SubscriptionEventCallbacks(
        deadline=lambda e: missed.append(time.monotonic())))
pub = node.create_publisher(PointStamped, "/gap/path_position", 5000)
enable = node.create_client(SetBool, "/offset_command/enable")
wait_for_command_node(node, pub, enable)
for k in range(300):
    msg = PointStamped()
    msg.header.stamp.sec, msg.header.stamp.nanosec = 1, k * 1_000_000
    msg.point.y = 0.1e-3
    pub.publish(msg)
    rclpy.spin_once(node, timeout_sec=0.001)
end = time.monotonic() + 0.5
while time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.01)
first = got[0] if got else time.monotonic()
before = len([t for t in missed if t > first + 0.05])  # the watchdog holds, every 5 ms
future = enable.call_async(SetBool.Request(data=False))  # now the command node falls silent
rclpy.spin_until_future_complete(node, future, timeout_sec=10.0)
silent = time.monotonic()
while time.monotonic() < silent + 0.6:
    rclpy.spin_once(node, timeout_sec=0.01)
print(json.dumps({"commands": len(got), "missed_before": before,
                  "missed_after": len([t for t in missed if t > silent])}), flush=True)
node.destroy_node()
rclpy.try_shutdown()
