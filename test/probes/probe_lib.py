"""What the probes share: waiting for the nodes under test instead of sleeping, and the
diagnostics counters and the feeds of frames and measurements.

A probe is a plain rclpy script beside the graph's processes (its folder is on its
``sys.path``, so ``from probe_lib import ...``).
"""

from __future__ import annotations

import time
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped
from sensor_msgs.msg import Image
from std_msgs.msg import Header


def await_ready(node: Any, names: list[str], *pubs: Any, timeout_s: float = 30.0,
                topic: str = "/gap_tracking/ready") -> None:
    """Return once each node named has said on ``topic`` that its endpoints are matched
    with what it was told to expect (``-p [NODE:]expect_writers:=['/topic:n']``, the
    probe's writers among them) and each of the probe's publishers ``pubs`` has matched a
    reader: both ends of each link then know each other, and no message is lost to
    discovery."""
    ready: set[str] = set()
    sub = node.create_subscription(Header, topic, lambda m: ready.add(m.frame_id), 10)
    end = time.monotonic() + timeout_s
    while not set(names) <= ready or any(p.get_subscription_count() < 1 for p in pubs):
        if time.monotonic() > end:
            raise SystemExit(f"never ready: {sorted(set(names) - ready)}")
        rclpy.spin_once(node, timeout_sec=0.05)
    node.destroy_subscription(sub)


def wait_for_command_node(node: Any, pub: Any, *clients: Any, active: bool = True) -> None:
    """Wait until the command node's services ``clients`` are ready and, ``active``, its
    path-position link from ``pub`` is matched at both ends (the node started with
    expect_writers /gap/path_position:1 says so once active)."""
    end = time.monotonic() + 30.0
    while not all(c.service_is_ready() for c in clients) and time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
    if active:
        await_ready(node, ["offset_command"], pub)


def feed(node: Any) -> tuple[dict[tuple[str, str], str], Any, Any]:
    """The /diagnostics counters of every node as they come, counts[(node, key)], and
    publishers of frames and of measurements."""
    counts: dict[tuple[str, str], str] = {}

    def on_diag(msg: DiagnosticArray) -> None:
        for st in msg.status:
            for kv in st.values:
                counts[(st.name.split(":")[0], kv.key)] = kv.value
    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 100)
    images = node.create_publisher(Image, "/camera/ir/image_raw", 100)
    meas = node.create_publisher(PointStamped, "/gap/measurement", 100)
    return counts, images, meas


def spin_until_quiet(node: Any, got: Any, max_s: float, quiet_s: float,
                     period_s: float = 0.05) -> None:
    """Spin ``node`` until ``got`` (what its callbacks fill) has not grown for ``quiet_s``
    after it first grew, ``max_s`` at most."""
    end = time.monotonic() + max_s
    last = None
    while time.monotonic() < end:
        n = len(got)
        rclpy.spin_once(node, timeout_sec=period_s)
        if len(got) > n:
            last = time.monotonic()
        if last is not None and time.monotonic() - last > quiet_s:
            break
