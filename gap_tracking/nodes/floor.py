"""The messaging floor: what one message a millisecond costs between two processes.

``python -m gap_tracking.nodes.floor pub|sub SECONDS``: ``pub`` sends a
PointStamped every ms from a timer, ``sub`` takes them (raw), each on the
nodes' executor; each prints its CPU share (of one core, all its threads)
and the messages taken. ``gap-tracking bench --graph`` runs the pair.
"""

from __future__ import annotations

import sys
import time

import rclpy
from geometry_msgs.msg import PointStamped

from gap_tracking import wire
from gap_tracking.nodes.common.middleware import make_executor, use_package_profile
from gap_tracking.nodes.common.qos import STREAM_QOS


def run(role: str, seconds: float) -> None:
    """One side of the messaging floor: ``pub`` sends a PointStamped every ms from a
    timer, ``sub`` takes them (raw), each on the nodes' executor; prints its CPU share
    (all of its threads, of one core) and the messages taken, as its last line; on the
    nodes' executor and DDS profile."""
    use_package_profile()
    rclpy.init()
    node = rclpy.create_node(f"floor_{role}")
    executor = make_executor()
    executor.add_node(node)
    taken = [0]
    if role == "sub":
        node.create_subscription(PointStamped, "/floor", lambda raw: taken.__setitem__(
            0, taken[0] + 1), STREAM_QOS, raw=True)
    else:
        pub = node.create_publisher(PointStamped, "/floor", STREAM_QOS)
        msg = wire.point_stamped(1, "floor", 0.0)
        node.create_timer(0.001, lambda: pub.publish(msg))
    cpu0, t0 = time.process_time(), time.monotonic()
    while time.monotonic() < t0 + seconds:
        executor.spin_once(timeout_sec=0.1)
    share = (time.process_time() - cpu0) / (time.monotonic() - t0)
    print(f"{role} {share:.4f} {taken[0]}", flush=True)
    rclpy.try_shutdown()


if __name__ == "__main__":
    run(sys.argv[1], float(sys.argv[2]))
