"""A camera driver's camera_info of another size (argv: width, height): what the
measurement says of it."""

import sys
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo

rclpy.init()
node = rclpy.create_node("camera_driver")
values = {}
node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: values.update(
    {(kv.key): kv.value for s in m.status if s.name.startswith("gap_measurement")
     for kv in s.values}), 100)
pub = node.create_publisher(CameraInfo, "/camera/ir/camera_info", qos_profile_sensor_data)
info = CameraInfo(width=int(sys.argv[1]), height=int(sys.argv[2]))
info.header.frame_id = "ir_camera_optical_frame"
end = time.monotonic() + 20
while "camera_info" not in values and time.monotonic() < end:  # a driver sends it on and on
    pub.publish(info)
    rclpy.spin_once(node, timeout_sec=0.05)
print(values.get("camera_info"), values.get("camera_info_mismatch", "0"), flush=True)
