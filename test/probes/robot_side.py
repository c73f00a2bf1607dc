"""The robot side of a run in which a node is killed (argv: how long at most, s; its
SCHED_FIFO priority): the offsets commanded, when each was written."""

import os
import sys

import rclpy
from geometry_msgs.msg import PointStamped
from rclpy.qos import QoSProfile

from probe_lib import spin_until_quiet

# A cell's robot interface runs real-time above the tracker (the axis' setpoints come
# first). At priority 30, below the graph's SCHED_FIFO processes on 2 cores, this side
# heard 94 and 183 of the ~1 400 estimates written before the kill (two CI runs): what a
# starved reader has not received when its writer is killed or stopped is lost.
try:
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(sys.argv[2])))
except OSError:
    pass  # not allowed here: normal scheduling
rclpy.init()
node = rclpy.create_node("robot_side")
offsets = []
# When each command was written (its DDS source timestamp, system clock, s): what the
# tracker did when, whatever the delivery delays on a loaded machine. A command carries
# its frame's stamp (the exposure, on the same clock): the newest frame the command node
# had acted on.
node.create_subscription(PointStamped, "/welding_head/cmd_offset",
                         lambda m, info: offsets.append((
                             info["source_timestamp"] * 1e-9,
                             m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, m.point.y)),
                         QoSProfile(depth=5000))
print("listening", flush=True)
spin_until_quiet(node, offsets, float(sys.argv[1]), 2.0, 0.01)  # until they stop
# The newest frame acted on, not the last estimate a reader heard: a process killed with
# -9 takes with it what it had written but not yet delivered to every reader.
t_frame = max(s for _, s, _ in offsets)
# The robot moves while its setpoint changes: the last command that moved it.
moves = [t for (t, _, y), (_, _, y0) in zip(offsets[1:], offsets) if y != y0]
moved_for = max(max(moves, default=0.0) - t_frame, 0.0)
held = offsets[-1][2] == offsets[-2][2]
print(len(offsets), int(held), moved_for, len(moves), flush=True)
# The first 40 commands written after that frame's exposure: ms after it, offset (um).
print(" ".join(f"{(t - t_frame) * 1e3:.1f}:{y * 1e6:.1f}"
               for t, y in [(t, y) for t, _, y in offsets if t > t_frame][:40]), flush=True)
node.destroy_node()
rclpy.try_shutdown()
