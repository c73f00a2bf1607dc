"""The newest frame and the latest values of the running graph, for the views.

A ``FrameTap`` reads the camera image and the measured, estimated and true
deviations on a helper node that no executor spins (BEST_EFFORT, shallow):
DDS keeps the newest frame (one deep) and the last values of each topic, and
the view takes them when it draws. It never holds the graph back, and the
frames it does not show cost no callback. ``live_view`` (Foxglove) and
``debug_image`` (ROS topics) draw what it takes.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from typing import Any

from geometry_msgs.msg import PointStamped, PoseWithCovarianceStamped
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image

from gap_tracking import topics, wire
from gap_tracking.errors import GapTrackingError
from gap_tracking.units import MM

# The newest frame only, and never a reason for the camera to wait.
VIEW_IMAGE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                            reliability=ReliabilityPolicy.BEST_EFFORT)
# The newest values of each topic; a shown frame's own value is among them.
VIEW_VALUES_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=64,
                             reliability=ReliabilityPolicy.BEST_EFFORT)
KEEP_STAMPS = 256  # values kept per topic between takes
VALUE_TOPICS = ((topics.MEASUREMENT, PointStamped), (topics.ESTIMATE, PoseWithCovarianceStamped),
                (topics.GROUND_TRUTH, PointStamped))


class FrameTap:
    """The newest camera frame (CDR) and, by frame stamp, the deviations (mm) of the
    measurement, the estimate and the ground truth; ``malformed`` counts values that
    could not be read."""

    def __init__(self, owner: Node, name: str) -> None:
        import rclpy
        self.node = rclpy.create_node(name, namespace=owner.get_namespace(),
                                      context=owner.context)
        sub = self.node.create_subscription
        self.frame_sub = sub(Image, topics.relative(topics.IMAGE), lambda _: None,
                             VIEW_IMAGE_QOS, raw=True)
        self.value_subs = {t: sub(kind, topics.relative(t), lambda _: None, VIEW_VALUES_QOS,
                                  raw=True) for t, kind in VALUE_TOPICS}
        self.values: dict[str, OrderedDict[int, float]] = {t: OrderedDict()
                                                           for t in self.value_subs}
        self.malformed = 0

    def camera_seen(self) -> bool:
        """Whether the camera's publisher has been matched."""
        return self.frame_sub.get_publisher_count() > 0

    def take_values(self) -> None:
        """Every value DDS holds for us since the last take."""
        for topic, sub in self.value_subs.items():
            read = wire.read_pose_y if topic == topics.ESTIMATE else wire.read_point_stamped
            kept = self.values[topic]
            while True:
                with sub.handle:
                    taken = sub.handle.take_message(sub.msg_type, True)
                if taken is None:
                    break
                try:
                    stamp, _, y = read(taken[0])
                except GapTrackingError:
                    self.malformed += 1
                    continue
                kept[stamp] = y / MM
            while len(kept) > KEEP_STAMPS:
                kept.popitem(last=False)

    def take_newest(self) -> Any:
        """The newest frame DDS holds for us (CDR), None if none came since the last take."""
        sub = self.frame_sub
        with sub.handle:
            taken = sub.handle.take_message(sub.msg_type, True)
        return None if taken is None else taken[0]

    def at(self, stamp_ns: int) -> dict[str, float]:
        """The values of the frame stamped ``stamp_ns`` (NaN where none came)."""
        return {t: kept.get(stamp_ns, math.nan) for t, kept in self.values.items()}

    def destroy(self) -> None:
        """Destroy the helper node."""
        self.node.destroy_node()
