"""A cell's lifecycle manager beside the tracker's three managed nodes (argv: namespace):
their states, the estimator deactivated while frames come."""

import json
import sys
import time

import rclpy
from geometry_msgs.msg import PoseWithCovarianceStamped
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import Image

from gap_tracking.camera.renderer import IrCameraRenderer
from gap_tracking.config import load_config
from probe_lib import await_ready

ns = sys.argv[1]
rclpy.init()
node = rclpy.create_node("lifecycle_manager_probe")  # as a cell's lifecycle manager
stamps = []
node.create_subscription(PoseWithCovarianceStamped, f"/{ns}/gap/estimate",
                         lambda m: stamps.append(m.header.stamp.sec * 10**9
                                                 + m.header.stamp.nanosec), 1000)
pub = node.create_publisher(Image, f"/{ns}/camera/ir/image_raw", qos_profile_sensor_data)


def call(client, request):
    future = client.call_async(request)
    rclpy.spin_until_future_complete(node, future, timeout_sec=10.0)
    return future.result()


names = ["gap_measurement", "gap_estimator", "offset_command"]
get = {n: node.create_client(GetState, f"/{ns}/{n}/get_state") for n in names}
end = time.monotonic() + 60
while not all(c.service_is_ready() for c in get.values()) and time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.1)
await_ready(node, ["gap_measurement"], pub, topic=f"/{ns}/gap_tracking/ready")
states = {n: call(c, GetState.Request()).current_state.label for n, c in get.items()}
cfg = load_config()
renderer = IrCameraRenderer(cfg.camera, cfg.renderer, 9)


def feed(n):
    sent = []
    for _ in range(n):
        frame = renderer.render(0.05)
        img = Image(height=frame.shape[0], width=frame.shape[1], encoding="mono8",
                    step=frame.shape[1], data=frame.tobytes())
        ns_now = time.time_ns()
        img.header.stamp.sec, img.header.stamp.nanosec = divmod(ns_now, 10**9)
        pub.publish(img)
        sent.append(ns_now)
        rclpy.spin_once(node, timeout_sec=0.002)
    end = time.monotonic() + 1.0
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
    return sent


before = set(feed(300))
change = node.create_client(ChangeState, f"/{ns}/gap_estimator/change_state")
ok = call(change, ChangeState.Request(transition=Transition(id=Transition.TRANSITION_DEACTIVATE)))
after_state = call(get["gap_estimator"], GetState.Request()).current_state.label
after = set(feed(300))
estimated = set(stamps)
print(json.dumps({"states": states, "deactivated": bool(ok.success), "after": after_state,
                  "before": len(before & estimated), "while_inactive": len(after & estimated)}),
      flush=True)
node.destroy_node()
rclpy.try_shutdown()
