"""gap_measurement: /camera/ir/image_raw -> /gap/measurement (deviation in m, NaN if none)
and /gap/width (the gap's width in m, NaN where the frame shows no gap's ridge).

Thin adapter over ``gap_tracking.measurement.robust.GapMeasurer``. A bad
image (encoding, size) is logged, counted in /diagnostics and published as
NaN, so the pipeline (and a lock-step replay) keeps going. Images come in as
CDR bytes and the pixels are read in place (gap_tracking.wire), no message
object is built.

Every frame taken is counted against the camera's exposures at
``camera.frame_rate_hz`` by its stamp: ``exposures`` (the frames taken and
the missed ones since the first) and ``frames_missed`` (never taken: dropped before they
came, or replaced by a newer frame while the node was busy; a closed loop on
the wall clock reads the newest frame only, ``camera_qos: newest``).
``max_frame_age_s`` (0: off; ``common.FrameAgeGuard``) is for a live camera:
a frame older than that when the node takes it is skipped (``stale_frames``).
``camera_qos``: ``sensor_data`` (default: BEST_EFFORT, so any camera driver
matches), ``reliable`` (no frame lost; what ``gap-tracking launch`` asks for
when it runs the replay itself) or ``newest`` (a one-deep queue: what the
launcher asks for in a closed loop on the wall clock, where a queued frame is
dead time in the loop).
A driver's /camera/ir/camera_info (sensor_msgs/CameraInfo), if it sends one,
is checked once a second: its size and frame are in /diagnostics
(``camera_info``), a size other than the config camera's is an error
(``camera_info_mismatch``: the geometry is in the config's pixels).
"""

from __future__ import annotations

import math
import time

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PointStamped
from rclpy.context import Context
from rclpy.lifecycle import LifecycleNode
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.subscription import Subscription
from sensor_msgs.msg import CameraInfo, Image

from gap_tracking import topics, wire
from gap_tracking.config import CameraGeometry, FrameIds, MeasurementParams
from gap_tracking.errors import GapTrackingError
from gap_tracking.measurement.frames import image_to_array
from gap_tracking.measurement.robust import GapMeasurer
from gap_tracking.warm_up import warm_measurer
from gap_tracking.nodes.common.diagnostics import Diagnostics
from gap_tracking.nodes.common.frame_age import ExposureCount, FrameAgeGuard
from gap_tracking.nodes.common.lifecycle import ManagedWork
from gap_tracking.nodes.common.local_bus import LocalBus
from gap_tracking.nodes.common.params import declare_section
from gap_tracking.nodes.common.process import GapTrackingNode, run_nodes
from gap_tracking.nodes.common.qos import STREAM_QOS, camera_qos
from gap_tracking.nodes.common.readiness import Readiness
from gap_tracking.units import MM, NS

INFO_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                      reliability=ReliabilityPolicy.BEST_EFFORT)  # any driver's, the newest
INFO_CHECK_S = 1.0


class GapMeasurementNode(GapTrackingNode, ManagedWork, LifecycleNode):
    """Measures the gap in every frame (a managed node: while active)."""

    def __init__(self, bus: LocalBus | None = None, context: Context | None = None) -> None:
        super().__init__("gap_measurement", context=context)
        self.camera = declare_section(self, "camera", CameraGeometry)
        self.seam_frame = declare_section(self, "frames", FrameIds).seam
        params = declare_section(self, "measurement", MeasurementParams)
        self.measurer = GapMeasurer(self.camera, params)
        warm_measurer(self.measurer, self.camera)
        self.diag = Diagnostics(self, "gap measurement", self.camera.hardware_id)
        self.age = FrameAgeGuard(self, self.diag, "frames")
        self.exposures = ExposureCount(round(NS / self.camera.frame_rate_hz))
        self.ready = Readiness(self, "gap_measurement", bus=bus)
        self.pub = self.ready.publisher(PointStamped, topics.MEASUREMENT, STREAM_QOS)
        self.width_pub = self.ready.publisher(PointStamped, topics.GAP_WIDTH, STREAM_QOS)
        self.ready.subscription(Image, topics.IMAGE, self.on_image, camera_qos(self))
        # A driver's camera_info, checked against the config once a second, off the frame
        # path: a helper node no executor spins keeps the newest (a driver sends one a frame).
        import rclpy
        self.info_node = rclpy.create_node("gap_measurement_camera_info",
                                           namespace=self.get_namespace(),
                                           context=self.context)
        self.info_sub: Subscription | None = self.info_node.create_subscription(
            CameraInfo, topics.relative(topics.CAMERA_INFO), lambda _: None, INFO_QOS)
        self.info_seen: tuple[int, int, str] | None = None
        self.info_timer = self.create_timer(INFO_CHECK_S, self.check_camera_info)
        self.ready.gate = lambda: self.active
        self.manage("measuring frames")

    def on_image(self, raw: bytes) -> None:
        """Measure one frame and publish its deviation and the gap's width with the
        frame's header."""
        t0 = time.perf_counter()
        self.diag.received()
        if self.inactive(self.diag):
            return
        if len(raw) >= 12:
            self.diag.count("frames_missed", self.exposures.take(wire.stamp_of(raw)))
            self.diag.values["exposures"] = self.exposures.span
        if self.age.stale(raw):
            return
        y = width = math.nan
        stamp = None
        try:
            image = wire.read_image(raw)
            stamp = image.stamp_ns
            m = self.measurer.measure(image_to_array(image, self.camera))
            self.diag.count("frames")
            if self.measurer.edge_step.frames:
                self.diag.values["edge_step_dn"] = self.measurer.edge_step.height
            width = m.width_mm * MM
            if m.valid:
                y = m.deviation_mm * MM
            else:
                self.diag.count("no_valid_gap")
                self.diag.values["last_invalid_reason"] = m.reason
        except GapTrackingError as exc:
            self.diag.count("bad_frames")
            self.diag.values["last_error"] = str(exc)
            self.diag.say("bad_frame", "error", f"bad frame: {exc}")
            if stamp is None and len(raw) >= 12:
                stamp = wire.stamp_of(raw)
        self.diag.stage(time.perf_counter() - t0)
        if stamp is not None:  # NaN for a bad frame, so lock-step and the filter go on
            self.pub.publish(wire.point_stamped(stamp, self.seam_frame, y))
            self.width_pub.publish(wire.point_stamped(stamp, self.seam_frame, width))
        self.diag.latency(time.perf_counter() - t0)

    def check_camera_info(self) -> None:
        """The newest camera_info, if one came: its size must be the config's (the
        geometry is in the config's pixels); a frame_id other than camera.frame_id is said."""
        sub = self.info_sub
        if sub is None:  # stopped
            return
        with sub.handle:
            taken = sub.handle.take_message(sub.msg_type, False)
        if taken is None:
            return
        info = taken[0]
        seen = (int(info.width), int(info.height), str(info.header.frame_id))
        if seen == self.info_seen:
            return
        self.info_seen = seen
        width, height, frame_id = seen
        self.diag.values["camera_info"] = f"{width}x{height} in {frame_id!r}"
        want = (self.camera.width_px, self.camera.height_px)
        if (width, height) != want:
            self.diag.count("camera_info_mismatch")
            self.diag.level = DiagnosticStatus.ERROR
            self.diag.message = "camera_info does not match the config"
            self.get_logger().error(
                f"camera_info says {width}x{height}, the config's camera is {want[0]}x{want[1]}"
                ": its frames will be refused; set camera.width_px / height_px and the beam "
                "pixel for this camera (gap-tracking calibrate)")
        elif frame_id != self.camera.frame_id:
            self.get_logger().warning(
                f"camera_info's frame {frame_id!r} is not camera.frame_id "
                f"{self.camera.frame_id!r}: set camera.frame_id to the driver's")

    def on_drained(self) -> None:
        """The inputs skipped as too old, if any."""
        self.age.report()

    def on_stop(self) -> None:
        """Destroy the camera_info helper node."""
        self.info_timer.cancel()
        self.info_sub = None
        self.info_node.destroy_node()


def main(args: list[str] | None = None) -> int:
    """Run the node."""
    return run_nodes([GapMeasurementNode], args)


if __name__ == "__main__":
    raise SystemExit(main())
