"""The command node's parameters set while it runs: a limit taken at once, a bad value
and a read-only one refused."""

import json
import time

import numpy as np
import rclpy
from geometry_msgs.msg import PointStamped
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter

from probe_lib import wait_for_command_node

rclpy.init()
node = rclpy.create_node("tuning_probe")
setpoints = []
node.create_subscription(PointStamped, "/welding_head/cmd_offset", lambda m: setpoints.append(
    (m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, m.point.y * 1e3)), 5000)
pub = node.create_publisher(PointStamped, "/gap/path_position", 5000)
client = node.create_client(SetParameters, "/offset_command/set_parameters")
wait_for_command_node(node, pub, client)


def set_param(name, value):
    req = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
    future = client.call_async(req)
    rclpy.spin_until_future_complete(node, future, timeout_sec=10.0)
    r = future.result().results[0]
    return {"ok": r.successful, "reason": r.reason}


def feed(first, last):  # the gap runs away at 2 mm/s, one frame a millisecond (frame time)
    for k in range(first, last):
        msg = PointStamped()
        msg.header.stamp.sec, msg.header.stamp.nanosec = 1, k * 1_000_000
        msg.point.y = 2e-3 * k * 1e-3
        pub.publish(msg)
        if k % 20 == 0:
            rclpy.spin_once(node, timeout_sec=0.001)


feed(0, 400)
answers = {"slow": set_param("command.max_velocity_mm_s", 1.0),
           "negative": set_param("command.max_velocity_mm_s", -1.0),
           "read_only": set_param("command.source", "deviation"),
           "jump": set_param("command.max_offset_mm", 0.0)}
feed(400, 900)
end = time.monotonic() + 2.0
while time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.05)
t, y = np.array(setpoints).T


def rate(lo, hi):
    sel = (t >= 1 + lo * 1e-3) & (t < 1 + hi * 1e-3)
    return float(np.polyfit(t[sel], y[sel], 1)[0]) if sel.sum() > 10 else None


print(json.dumps({"answers": answers, "before_mm_s": rate(200, 400),
                  "after_mm_s": rate(500, 900), "n": len(setpoints)}), flush=True)
node.destroy_node()
rclpy.try_shutdown()
