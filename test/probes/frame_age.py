"""Fresh, late and old frames and measurements fed to the measurement and the estimator
(argv: the late age, ns): which are taken, which counted stale."""

import sys
import time

import rclpy
from geometry_msgs.msg import PointStamped, PoseWithCovarianceStamped
from sensor_msgs.msg import Image

from gap_tracking.camera.renderer import IrCameraRenderer
from gap_tracking.config import load_config
from probe_lib import await_ready, feed

rclpy.init()
node = rclpy.create_node("probe")


def key(m):
    return m.header.stamp.sec * 10**9 + m.header.stamp.nanosec


measured, estimated = set(), set()
node.create_subscription(PointStamped, "/gap/measurement", lambda m: measured.add(key(m)), 100)
node.create_subscription(PoseWithCovarianceStamped, "/gap/estimate",
                         lambda m: estimated.add(key(m)), 100)
LATE_NS = int(sys.argv[1])
counts, images, meas = feed(node)
await_ready(node, ["gap_measurement", "gap_estimator"], images, meas)
cfg = load_config()
frame = IrCameraRenderer(cfg.camera, cfg.renderer, 5).render(0.1)
H, W = frame.shape


def stamped(msg, ns):
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 10**9)
    return msg


def image(ns):
    return stamped(Image(height=H, width=W, encoding="mono8", is_bigendian=0, step=W,
                         data=frame.tobytes()), ns)

# One fresh frame first, a second before the timed ones: whatever a node's first frame
# costs beyond its (warmed-up) measurement, such as its first writes, is paid then.


images.publish(image(time.time_ns()))
end = time.monotonic() + 1.0
while time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.05)

fresh, stale = [], []
for k in range(20):  # fresh, late, 10 s old (a camera on another clock), in turn
    now = time.time_ns()
    for age_ns, kept in ((0, fresh), (LATE_NS, stale), (10 * 10**9, stale)):
        ns = now - age_ns + k  # unique stamps
        images.publish(image(ns))
        kept.append(ns)
    time.sleep(0.01)
# The estimator on its own: measurements the probe sends, fresh and old, stamps increasing.
# An old one is skipped before its stamp is compared with the last one taken.
est_fresh, est_stale = [], []
for k in range(20):
    old = k % 2 == 1
    ns = time.time_ns() - (LATE_NS if old else 0)
    (est_stale if old else est_fresh).append(ns)
    m = stamped(PointStamped(), ns)
    m.point.y = 0.0
    meas.publish(m)
    time.sleep(0.01)
end = time.monotonic() + 5  # until the next diagnostics have the counts
while time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.05)
print(len(set(fresh) & measured), len(set(stale) & measured),
      counts.get(("gap_measurement", "stale_frames"), "0"),
      len(set(est_fresh) & estimated), len(set(est_stale) & estimated),
      counts.get(("gap_estimator", "stale_measurements"), "0"), flush=True)
node.destroy_node()
rclpy.try_shutdown()
