"""gap_measurement: /camera/ir/image_raw -> /gap/measurement (deviation in m, NaN if none).

Thin adapter over ``gap_tracking.measurement.robust.GapMeasurer``. A bad
image (encoding, size) is logged, counted in /diagnostics and published as
NaN, so the pipeline (and a lock-step replay) keeps going.
"""

from __future__ import annotations

import math
import time

import numpy as np
from geometry_msgs.msg import PointStamped
from rclpy.node import Node
from sensor_msgs.msg import Image

from gap_tracking import topics
from gap_tracking.config import CameraGeometry, MeasurementParams
from gap_tracking.errors import GapTrackingError
from gap_tracking.measurement.frames import image_to_array
from gap_tracking.measurement.robust import GapMeasurer
from gap_tracking.nodes.common import (CAMERA_QOS, MM, STREAM_QOS, Diagnostics, declare_section,
                                       run_nodes)


class GapMeasurementNode(Node):
    """Measures the gap in every frame."""

    def __init__(self) -> None:
        super().__init__("gap_measurement")
        self.camera = declare_section(self, "camera", CameraGeometry)
        params = declare_section(self, "measurement", MeasurementParams)
        self.measurer = GapMeasurer(self.camera, params)
        self.measurer.measure(np.zeros((self.camera.height_px, self.camera.width_px),
                                       np.uint8))  # compile the kernels before the first frame
        self.diag = Diagnostics(self)
        self.pub = self.create_publisher(PointStamped, topics.MEASUREMENT, STREAM_QOS)
        self.create_subscription(Image, topics.IMAGE, self.on_image, CAMERA_QOS)

    def on_image(self, msg: Image) -> None:
        """Measure one frame and publish its deviation with the frame's header."""
        t0 = time.perf_counter()
        out = PointStamped()
        out.header = msg.header
        try:
            m = self.measurer.measure(image_to_array(msg, self.camera))
            out.point.y = m.deviation_mm * MM if m.valid else math.nan
            self.diag.count("frames")
            if not m.valid:
                self.diag.count("no_valid_gap")
                self.diag.values["last_invalid_reason"] = m.reason
        except GapTrackingError as exc:
            out.point.y = math.nan
            self.diag.count("bad_frames")
            self.diag.values["last_error"] = str(exc)
            self.get_logger().error(f"bad frame: {exc}", throttle_duration_sec=1.0)
        self.pub.publish(out)
        self.diag.latency(time.perf_counter() - t0)


def main(args: list[str] | None = None) -> int:
    """Run the node."""
    return run_nodes([GapMeasurementNode], args)


if __name__ == "__main__":
    raise SystemExit(main())
