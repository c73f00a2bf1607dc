"""A reliable writer's wait for its reader's acknowledgement, with the DDS profile a node
process of the package starts with (argv: "reader", or "writer" and how many messages).

The reader prints "listening" and takes messages until stopped. The writer sends one
message at a time, waits after each until the reader has acknowledged it, and prints the
longest of those waits (s), then each wait."""

import sys
import time

import rclpy
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from gap_tracking.nodes.common.middleware import use_package_profile

use_package_profile()  # as run_nodes does, before rclpy.init
rclpy.init()
node = rclpy.create_node(f"acks_{sys.argv[1]}")
qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
if sys.argv[1] == "reader":
    node.create_subscription(String, "/acks_probe", lambda m: None, qos)
    print("listening", flush=True)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
else:
    pub = node.create_publisher(String, "/acks_probe", qos)
    while pub.get_subscription_count() < 1:
        rclpy.spin_once(node, timeout_sec=0.05)
    time.sleep(0.2)  # the reader's side of the match too
    waits = []
    for k in range(int(sys.argv[2])):
        pub.publish(String(data=str(k)))
        t0 = time.monotonic()
        assert pub.wait_for_all_acked(Duration(seconds=10.0))
        waits.append(time.monotonic() - t0)
    print(f"{max(waits):.3f}", " ".join(f"{w:.3f}" for w in waits), flush=True)
node.destroy_node()
rclpy.try_shutdown()
