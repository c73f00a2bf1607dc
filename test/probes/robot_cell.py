"""A robot cell's reader of the velocity commands (argv: how long at most, s): the
commands' stamps counted until they stop for 3 s."""

import sys

import rclpy
from geometry_msgs.msg import TwistStamped
from rclpy.qos import QoSProfile

from probe_lib import spin_until_quiet

rclpy.init()
node = rclpy.create_node("robot_cell")
stamps = set()
node.create_subscription(
    TwistStamped, "/welding_head/cmd_twist",
    lambda m: stamps.add(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec),
    QoSProfile(depth=2000))
print("listening", flush=True)
spin_until_quiet(node, stamps, float(sys.argv[1]), 3.0)  # until the commands stop
print(len(stamps), flush=True)
node.destroy_node()
rclpy.try_shutdown()
