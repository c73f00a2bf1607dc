"""The QoS of every topic of the graph, chosen on purpose (each profile says why)."""

from __future__ import annotations

from typing import Any

from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.qos_overriding_options import QoSOverridingOptions

from gap_tracking.errors import ConfigError
from gap_tracking.nodes.common.params import declare_read_only

# - The camera stream is RELIABLE with a 1000-deep queue (1 s of frames): replays
#   and regression runs must not lose frames to a stall of tens of milliseconds
#   (best-effort would drop them), and on one host reliability costs no
#   retransmissions. A camera driver that publishes BEST_EFFORT is met through the
#   QoS override parameters.
CAMERA_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
# - A live camera's stream (``camera_qos: sensor_data``, the measurement's default when
#   it is started on its own or beside a cell's driver): BEST_EFFORT, as REP 2003 asks of
#   a sensor's consumers, so it matches a driver that publishes either way; 100 deep
#   (0.1 s at 1000 frames/s), what a stall may leave behind (frames older than
#   max_frame_age_s are skipped anyway). The launcher asks for CAMERA_QOS when it runs
#   the replay itself (its lossless path: lock-step, regressions).
SENSOR_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                        reliability=ReliabilityPolicy.BEST_EFFORT,
                        durability=DurabilityPolicy.VOLATILE)
# - A closed loop on the wall clock (``camera_qos: newest``, what the launcher sets when
#   its camera renders the frames where the head is): the frame a busy tracker takes
#   next is the newest one. A camera exposes 1000 frames/s whatever the tracker does;
#   a tracker that takes fewer (a slow or loaded machine) working through a queue of
#   them adds each queued frame's period to the loop's dead time, up to the frame-age
#   limit. On a 2-core VM, the cell deployment on sine, 2224-2477 of 3000 frames
#   taken: with the lossless queue p50 exposure-to-command latency 5.5-9.5 ms (the
#   queue at max_frame_age_s); see docs/deployment.md for the figures with this one.
#   RELIABLE, so it matches the replay's publisher; one deep, so a frame the tracker
#   did not take in time is replaced by the next.
NEWEST_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
CAMERA_QOS_CHOICES = {"sensor_data": SENSOR_QOS, "reliable": CAMERA_QOS, "newest": NEWEST_QOS}


def camera_qos(node: Any) -> QoSProfile:
    """The camera subscription's profile, by the node's ``camera_qos`` parameter."""
    choice = declare_read_only(
        node, "camera_qos", "sensor_data", "the camera subscription: sensor_data "
        "(BEST_EFFORT, matches any driver), reliable (lossless, a replay's) or newest (a "
        "closed loop on the wall clock: the newest frame, never a queue)").value
    if choice not in CAMERA_QOS_CHOICES:
        raise ConfigError(f"camera_qos must be one of {', '.join(CAMERA_QOS_CHOICES)}, "
                          f"got {choice!r}")
    return CAMERA_QOS_CHOICES[choice]


# - Measurements and estimates: RELIABLE and 5000 deep (5 s of frames; a few
#   hundred bytes each), so the recorder and a lagging consumer see every
#   frame's value even when the 2 cores are busy for a while. VOLATILE, so a
#   robot cell's own (default-QoS) endpoints stay compatible.
STREAM_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5000,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
# - Commands: RELIABLE. The writer keeps the last 5000 (5 s at 1000 frames/s, as the
#   streams above) to re-send to a reader that missed some: the recorder, at nice 19
#   and behind on a run's images, lost up to 280 of 2000 commands of a lock-step replay
#   with only 10 kept, and 472 with 1000 kept on a machine that ran two other tests'
#   graphs beside it. How far behind a reader may fall is the reader's own depth: the
#   robot side reads with ROBOT_QOS (below), the latest 10 (10 ms), so a robot interface
#   that falls behind gets the newest setpoints, never a backlog of old ones. An optional
#   deadline (command.deadline_s) lets the robot side detect a silent command node (a
#   requested-deadline-missed event).
COMMAND_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5000,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)


def command_qos(deadline_s: float) -> QoSProfile:
    """COMMAND_QOS, with a deadline of ``deadline_s`` (none for 0)."""
    if deadline_s <= 0:
        return COMMAND_QOS
    qos = QoSProfile(history=COMMAND_QOS.history, depth=COMMAND_QOS.depth,
                     reliability=COMMAND_QOS.reliability, durability=COMMAND_QOS.durability)
    qos.deadline = Duration(seconds=deadline_s)
    return qos


# - The head position: only the latest matters.
STATE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
ROBOT_QOS = STATE_QOS  # the robot side's command reader: the latest 10, as above
# - The end-of-stream notice: latched (TRANSIENT_LOCAL), so a late joiner still hears it.
END_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


# Every data endpoint's QoS can be changed at start by the standard ROS 2 parameters
# qos_overrides.<topic>.<publisher|subscription>.<reliability|history|depth|durability>
# (e.g. a camera driver that publishes BEST_EFFORT: the measurement's subscription to it).
QOS_OVERRIDES = QoSOverridingOptions.with_default_policies()
