"""A live tracker skips inputs too old to act on (``max_frame_age_s``): real node
processes over DDS, fed by a probe that stamps on the system clock."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from conftest import AWAIT_READY, PROBE_FEED, expect_writers, fresh_domain, probe_beside_nodes
from gap_tracking.nodes.common.frame_age import CLOCK_OFF_NS
from gap_tracking.units import NS

pytestmark = pytest.mark.graph

# The nodes' limit here: far above any delivery delay on a loaded machine (0.2 s was
# exceeded once by a fresh frame in CI). A late frame is older than it but not so old
# that its stamp is taken for another clock.
MAX_AGE_S = 0.6
LATE_NS = int(0.9 * CLOCK_OFF_NS)
assert MAX_AGE_S * NS < LATE_NS < CLOCK_OFF_NS

PROBE = AWAIT_READY + """
import time, rclpy
from geometry_msgs.msg import PointStamped, PoseWithCovarianceStamped
from sensor_msgs.msg import Image
from diagnostic_msgs.msg import DiagnosticArray
from gap_tracking.camera.renderer import IrCameraRenderer
from gap_tracking.config import load_config
rclpy.init()
node = rclpy.create_node("probe")
measured, estimated = set(), set()
key = lambda m: m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
node.create_subscription(PointStamped, "/gap/measurement", lambda m: measured.add(key(m)), 100)
node.create_subscription(PoseWithCovarianceStamped, "/gap/estimate",
                         lambda m: estimated.add(key(m)), 100)
LATE_NS = """ + str(LATE_NS) + """
""" + PROBE_FEED + """await_ready(node, ["gap_measurement", "gap_estimator"], images, meas)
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
"""


def test_a_live_tracker_skips_frames_older_than_max_frame_age() -> None:
    """Frames stamped now are measured; frames 0.9 s old are skipped and counted; frames
    10 s old too, with an error line that names the cause (a camera stamping on another
    clock). The estimator skips old measurements the same way."""
    params = ["-p", f"max_frame_age_s:={MAX_AGE_S}",
              "-p", "camera_qos:=reliable",  # every frame counted: none may be lost
              *expect_writers("gap_measurement", "/camera/ir/image_raw:1"),
              *expect_writers("gap_estimator", "/gap/measurement:2")]
    probe, alive, logs = probe_beside_nodes(["gap_measurement", "gap_estimator"], params,
                                            PROBE)
    assert probe.returncode == 0, probe.stderr[-2000:]
    assert all(alive), logs
    fresh, stale, stale_count, est_fresh, est_stale, est_count = map(int, probe.stdout.split())
    assert (fresh, stale, stale_count) == (20, 0, 40), logs[0]
    assert (est_fresh, est_stale, est_count) == (10, 0, 10), logs[1]
    assert "the camera does not stamp on this clock" in logs[0]
    assert "skipped 40 of 61 frames, older than max_frame_age_s (600 ms)" in logs[0]
    assert "skipped 10 of 41 measurements" in logs[1]  # 20 from the probe, 21 measured


def test_max_frame_age_must_not_be_negative() -> None:
    env = dict(os.environ, ROS_DOMAIN_ID=str(fresh_domain()),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    proc = subprocess.run([sys.executable, "-m", "gap_tracking.nodes.gap_measurement",
                           "--ros-args", "-p", "max_frame_age_s:=-1.0"], env=env,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "max_frame_age_s must be >= 0, got -1.0" in proc.stderr
    assert "Traceback" not in proc.stderr
