"""A camera driver publishing with the sensor-data profile (argv: height, width): the
measurements it gets."""

import sys
import time

import rclpy
from geometry_msgs.msg import PointStamped
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import Image

from probe_lib import await_ready

rclpy.init()
node = rclpy.create_node("sensor_data_camera")
got = []
node.create_subscription(PointStamped, "/gap/measurement", lambda m: got.append(m), 100)
pub = node.create_publisher(Image, "/camera/ir/image_raw", qos_profile_sensor_data)
await_ready(node, ["gap_measurement"], pub)
img = Image(height=int(sys.argv[1]), width=int(sys.argv[2]), encoding="mono8",
            step=int(sys.argv[2]))
img.data = bytes(img.height * img.width)
for k in range(200):
    img.header.stamp.sec, img.header.stamp.nanosec = 1, k * 1_000_000
    pub.publish(img)
    rclpy.spin_once(node, timeout_sec=0.005)
end = time.monotonic() + 3.0
while time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.05)
print(len(got), flush=True)
node.destroy_node()
rclpy.try_shutdown()
