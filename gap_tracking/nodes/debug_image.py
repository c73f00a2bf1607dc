"""debug_image: what the measurement found, on ROS topics, for RViz and foxglove_bridge.

``rate_hz`` times a second (30 at most) takes the newest camera frame and the
latest measured, estimated and true deviations (``FrameTap``: BEST_EFFORT,
shallow, on a helper node no executor spins, so it never holds the graph
back), measures the frame again with the same core and config as
``gap_measurement`` and publishes

- /gap/debug_image (sensor_msgs/Image, bgr8): the frame in the weld's
  orientation (advancing down), with the P1 row, the ridge, the keyhole front,
  and ticks at the measured (orange), estimated (green) and true (yellow) gap;
- /gap/markers (visualization_msgs/MarkerArray, frame ``frames.seam``): the
  measured, estimated and true gap as spheres at P1, y across the seam (m).

Frames it does not draw cost it nothing. It runs in a process of its own at nice
19: ``gap-tracking launch`` starts it beside the cell's part of the graph that
measures (``--nodes`` with ``gap_measurement``; on a robot PC without it, every frame
would cross the network) unless ``--no-debug-image``; ``ros2 run gap_tracking debug_image``
beside the ``tracker``. ``enabled: false`` turns it off.
"""

from __future__ import annotations

import math
import time

import numpy as np
from rclpy.context import Context
from rclpy.node import Node
from sensor_msgs.msg import Image
from visualization_msgs.msg import Marker, MarkerArray

from gap_tracking import topics, view, wire
from gap_tracking.config import CameraGeometry, FrameIds, MeasurementParams
from gap_tracking.errors import ConfigError, GapTrackingError
from gap_tracking.measurement.frames import image_to_array
from gap_tracking.measurement.robust import GapMeasurer
from gap_tracking.wire import set_stamp
from gap_tracking.nodes.common.diagnostics import Diagnostics
from gap_tracking.nodes.common.local_bus import LocalBus
from gap_tracking.nodes.common.params import declare_read_only, declare_section
from gap_tracking.nodes.common.process import GapTrackingNode, run_nodes
from gap_tracking.nodes.frame_tap import FrameTap
from gap_tracking.units import MM

MAX_RATE_HZ = 30.0
MARKER_DIAMETER_M = 0.05 * MM  # 0.05 mm spheres
MARKERS = ((topics.MEASUREMENT, "measured", view.MEASURED),
           (topics.ESTIMATE, "estimate", view.ESTIMATE),
           (topics.GROUND_TRUTH, "truth", view.TRUTH))


class DebugImageNode(GapTrackingNode, Node):
    """Publishes the annotated newest frame and the gap's markers."""

    def __init__(self, bus: LocalBus | None = None, context: Context | None = None) -> None:
        """``bus``: the process's in-process delivery; this node reads over DDS only (its
        frames come off the critical path), so it takes none."""
        del bus
        super().__init__("debug_image", context=context)
        self.camera = declare_section(self, "camera", CameraGeometry)
        self.seam_frame = declare_section(self, "frames", FrameIds).seam
        self.measurer = GapMeasurer(self.camera, declare_section(self, "measurement",
                                                                 MeasurementParams))
        rate_hz = float(declare_read_only(self, "rate_hz", MAX_RATE_HZ,
                                          "annotated frames per second (at most 30)").value)
        if not 0.0 < rate_hz <= MAX_RATE_HZ:
            raise ConfigError(f"rate_hz must be in (0, {MAX_RATE_HZ:g}], got {rate_hz}")
        self.enabled = bool(declare_read_only(self, "enabled", True,
                                              "publish the debug image and markers").value)
        self.diag = Diagnostics(self, "debug image", self.camera.hardware_id)
        self.p1_ahead_m = self.camera.p1_ahead_px * self.camera.mm_per_px * MM
        self.pub_image = self.create_publisher(Image, topics.relative(topics.DEBUG_IMAGE), 2)
        self.pub_markers = self.create_publisher(MarkerArray, topics.relative(topics.MARKERS),
                                                 2)
        self.tap = FrameTap(self, "debug_image_frames")
        self.pending: bytes | None = None
        self.frames = 0
        self.timer = None
        self.stopped = False
        if self.enabled:
            self.measurer.measure(np.zeros((self.camera.height_px, self.camera.width_px),
                                           np.uint8))  # the kernels compiled now
            self.timer = self.create_timer(1.0 / rate_hz, self.draw)
        self.get_logger().info(f"debug image {'on' if self.enabled else 'off'}: "
                               f"{topics.DEBUG_IMAGE}, {topics.MARKERS} at {rate_hz:g} Hz")

    def draw(self) -> None:
        """Annotate the frame taken at the last call (its values have arrived since)."""
        if self.stopped:
            return
        raw, self.pending = self.pending, self.tap.take_newest()
        self.tap.take_values()
        if raw is None:
            return
        self.diag.received()
        t0 = time.perf_counter()
        try:
            image = wire.read_image(raw)
            frame = image_to_array(image, self.camera)
            m = self.measurer.measure(frame)
        except GapTrackingError as exc:
            self.diag.count("bad_frames")
            self.diag.values["last_error"] = str(exc)
            return
        got = self.tap.at(image.stamp_ns)
        shown = view.ViewFrame(self.frames, image.stamp_ns, self.measurer.mounting.to_weld(frame),
                               m, got[topics.MEASUREMENT], got[topics.ESTIMATE],
                               got[topics.GROUND_TRUTH])
        bgr = np.ascontiguousarray(view.annotate(shown, self.camera, scale=1))
        self.pub_image.publish(wire.image(image.stamp_ns, self.camera.frame_id, "bgr8", bgr))
        self.pub_markers.publish(self._markers(image.stamp_ns, got))
        self.frames += 1
        self.diag.count("frames_drawn")
        self.diag.latency(time.perf_counter() - t0)

    def _markers(self, stamp_ns: int, got: dict[str, float]) -> MarkerArray:
        """A sphere per known value at P1 in the seam frame; an unknown one deleted."""
        out = MarkerArray()
        for k, (topic, ns, bgr) in enumerate(MARKERS):
            marker = Marker(ns=ns, id=k, type=Marker.SPHERE)
            set_stamp(marker.header, stamp_ns, self.seam_frame)
            value = got[topic]
            if not math.isfinite(value):
                marker.action = Marker.DELETE
            else:
                marker.action = Marker.ADD
                marker.pose.position.x = self.p1_ahead_m
                marker.pose.position.y = value * MM
                marker.pose.orientation.w = 1.0
                marker.scale.x = marker.scale.y = marker.scale.z = MARKER_DIAMETER_M
                marker.color.b, marker.color.g, marker.color.r = (c / 255.0 for c in bgr)
                marker.color.a = 1.0
            out.markers.append(marker)
        return out

    def on_stop(self) -> None:
        """Destroy the helper node."""
        self.stopped = True
        if self.timer is not None:
            self.timer.cancel()
        self.tap.destroy()


def main(args: list[str] | None = None) -> int:
    """Run the node."""
    return run_nodes([DebugImageNode], args)


if __name__ == "__main__":
    raise SystemExit(main())
