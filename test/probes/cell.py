"""A cell's camera driver and robot interface beside the tracker under a namespace:
frames published, what the tracker answers counted (argv: namespace, deviation mm,
driver QoS best_effort | reliable)."""

import json
import math
import sys
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, PoseWithCovarianceStamped
from rclpy.qos import QoSProfile, qos_profile_sensor_data
from sensor_msgs.msg import Image
from visualization_msgs.msg import MarkerArray

from gap_tracking.camera.renderer import IrCameraRenderer
from gap_tracking.config import load_config
from probe_lib import await_ready

ns, deviation_mm, driver = sys.argv[1], float(sys.argv[2]), sys.argv[3]
FRAMES = 1500
rclpy.init()
node = rclpy.create_node("cell_probe")  # the camera driver and the robot interface
cmds, root_cmds, names, measured = [], [], set(), []
node.create_subscription(PointStamped, f"/{ns}/gap/measurement",
                         lambda m: measured.append(not math.isnan(m.point.y)), 1000)
frames, covariances, debug, markers = set(), [], [], []
node.create_subscription(PointStamped, f"/{ns}/gap/measurement",
                         lambda m: frames.add(m.header.frame_id), 1000)
node.create_subscription(PoseWithCovarianceStamped, f"/{ns}/gap/estimate",
                         lambda m: covariances.append(list(m.pose.covariance)), 1000)
node.create_subscription(Image, f"/{ns}/gap/debug_image",
                         lambda m: debug.append((time.monotonic(), m.encoding, m.width)), 10)
node.create_subscription(MarkerArray, f"/{ns}/gap/markers",
                         lambda m: markers.append(sorted(k.ns for k in m.markers
                                                         if k.action == k.ADD)), 10)
node.create_subscription(PointStamped, f"/{ns}/welding_head/cmd_offset",
                         lambda m: cmds.append(m.point.y), 1000)
node.create_subscription(PointStamped, "/welding_head/cmd_offset",
                         lambda m: root_cmds.append(m.point.y), 1000)
node.create_subscription(DiagnosticArray, "/diagnostics",
                         lambda m: names.update(s.name for s in m.status), 10)
# A driver's publisher as it comes: the sensor-data profile (BEST_EFFORT, 5 deep), or
# RELIABLE with a deep queue.
qos = qos_profile_sensor_data if driver == "best_effort" else QoSProfile(depth=1000)
pub = node.create_publisher(Image, f"/{ns}/camera/ir/image_raw", qos)
# The launcher tells the measurement to expect a camera's writer: it says when it has it.
await_ready(node, ["gap_measurement"], pub, topic=f"/{ns}/gap_tracking/ready")
cfg = load_config()
renderer = IrCameraRenderer(cfg.camera, cfg.renderer, 7)
# A driver only publishes: the frames rendered before, sent one every 2 ms (500 frames/s).
rendered = [renderer.render(deviation_mm).tobytes() for _ in range(FRAMES)]
H, W = cfg.camera.height_px, cfg.camera.width_px
start = time.monotonic()
for k, data in enumerate(rendered):
    while time.monotonic() < start + 0.002 * k:
        rclpy.spin_once(node, timeout_sec=0.0005)
    img = Image(height=H, width=W, encoding="mono8", step=W, data=data)
    ns_now = time.time_ns()  # a live camera stamps each frame at its exposure
    img.header.stamp.sec, img.header.stamp.nanosec = divmod(ns_now, 1_000_000_000)
    img.header.frame_id = "ir_camera_optical_frame"
    pub.publish(img)
fed_s = time.monotonic() - start
end = time.monotonic() + 2.0
while time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.05)
# The debug images a second while the frames came (they come only with frames).
debug_hz = sum(1 for t, _, _ in debug if t <= start + fed_s + 0.1) / (fed_s + 0.1)
print(json.dumps({"cmds": len(cmds), "last_mm": cmds[-1] * 1e3 if cmds else None,
                  "root": len(root_cmds), "names": sorted(names),
                  "measured": sum(measured), "frames": sorted(frames),
                  "covariance": covariances[-1] if covariances else None,
                  "debug": len(debug), "debug_hz": debug_hz,
                  "debug_encoding": debug[-1][1] if debug else None,
                  "markers": markers[-1] if markers else None}), flush=True)
node.destroy_node()
rclpy.try_shutdown()
