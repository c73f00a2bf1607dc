"""Malformed frames, non-finite and backward measurements and head positions fed to the
measurement and the estimator: what they answer and count."""

import math
import time

import rclpy
from geometry_msgs.msg import PointStamped
from sensor_msgs.msg import Image

from gap_tracking.camera.renderer import IrCameraRenderer
from gap_tracking.config import load_config
from probe_lib import await_ready, feed

rclpy.init()
node = rclpy.create_node("garbage")
got = {}
node.create_subscription(PointStamped, "/gap/measurement",
                         lambda m: got.setdefault(m.header.stamp.nanosec, m.point.y), 100)
counts, images, meas = feed(node)
head = node.create_publisher(PointStamped, "/welding_head/position", 100)
# Every link matched at both ends (the estimator's measurements come from this probe and
# the measurement node): a message sent before is lost, and nothing would be counted.
await_ready(node, ["gap_measurement", "gap_estimator"], images, meas, head)
cfg = load_config()
good = IrCameraRenderer(cfg.camera, cfg.renderer, 5).render(0.1)
H, W = good.shape


def image(k, enc="mono8", h=H, w=W, step=None, data=None):
    m = Image(height=h, width=w, encoding=enc, is_bigendian=0,
              step=w if step is None else step)
    m.header.stamp.sec, m.header.stamp.nanosec = 1, k * 1_000_000
    m.data = (good.tobytes() if data is None else data)
    return m


def point(pub, k, y):
    m = PointStamped()
    m.header.stamp.sec, m.header.stamp.nanosec = 1, k * 1_000_000
    m.point.y = y
    pub.publish(m)


images.publish(image(1))
bad = [image(2, enc="rgb16"), image(3, h=10, w=10, data=bytes(100)),
       image(4, step=100), image(5, data=b""),
       image(6, h=2160, w=3840, data=bytes(2160 * 3840))]
for m in bad:
    images.publish(m)
for y in (math.nan, math.inf, -math.inf, 1e300):
    point(meas, 7, y)
point(meas, 3, 0.0)  # backwards
point(head, 8, math.nan)
point(head, 8, math.inf)
images.publish(image(9))
end = time.monotonic() + 5
while 9_000_000 not in got and time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.05)
end = time.monotonic() + 3  # the next diagnostics after the garbage
while time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.05)
print(got.get(1_000_000), got.get(9_000_000),
      counts.get(("gap_measurement", "bad_frames"), "0"),
      counts.get(("gap_estimator", "rejected"), "0"),
      counts.get(("gap_measurement", "edge_step_dn"), "missing"), flush=True)
node.destroy_node()
rclpy.try_shutdown()
