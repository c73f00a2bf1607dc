"""Every /diagnostics status heard until SIGINT, or for at most argv[1] s."""

import sys
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import ExternalShutdownException

rclpy.init()
node = rclpy.create_node("diagnostics_probe")
got = []
node.create_subscription(DiagnosticArray, "/diagnostics",
                         lambda m: got.extend((s.name, s.level, s.hardware_id, s.message)
                                              for s in m.status), 100)
print("listening", flush=True)
end = time.monotonic() + float(sys.argv[1])
try:
    while rclpy.ok() and time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
except (ExternalShutdownException, KeyboardInterrupt):  # SIGINT: the run is over
    pass
for name, level, hw, message in got:
    print(repr((name, level, hw, message)), flush=True)
node.destroy_node()
rclpy.try_shutdown()
