"""gap_estimator: /gap/measurement + /welding_head/position -> /gap/estimate, /gap/estimate_pf.

Thin adapter over ``GapEstimator`` (PF + BP, KF optional on /gap/estimate_kf).
The time step of Eq. 14 comes from the measurement stamps; the latest head
position is the model's known input. ``~/reset`` (std_srvs/Trigger) starts
the filter over.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from pathlib import Path

from geometry_msgs.msg import PointStamped, PoseWithCovarianceStamped
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from std_srvs.srv import Trigger

from gap_tracking import topics, wire
from gap_tracking.config import (CameraGeometry, CompensatorParams, FilterParams,
                                 default_config_path)
from gap_tracking.errors import GapTrackingError
from gap_tracking.estimation.estimator import GapEstimator, load_compensator_file
from gap_tracking.nodes.common import (MM, STATE_QOS, STREAM_QOS, Diagnostics, Readiness,
                                       declare_section, run_nodes)


def _pose(stamp: int, frame_id: str, y_mm: float, var_mm2: float) -> bytes:
    """An estimate on the wire: position.y (m), covariance[7] (m^2; NaN if unknown)."""
    return wire.pose_with_covariance_stamped(
        stamp, frame_id, y_mm * MM, var_mm2 * MM * MM if math.isfinite(var_mm2) else math.nan)


class GapEstimatorNode(Node):
    """Filters the measurements."""

    def __init__(self) -> None:
        super().__init__("gap_estimator")
        camera = declare_section(self, "camera", CameraGeometry)
        params = declare_section(self, "filter", FilterParams)
        comp_params = declare_section(self, "compensator", CompensatorParams)
        path = Path(comp_params.weights)
        if not path.is_absolute():
            path = default_config_path().parent / path
        self.diag = Diagnostics(self)
        self.ready = Readiness(self)
        compensator, warning = load_compensator_file(comp_params, path)
        if warning:
            self.get_logger().warning(warning)
            self.diag.values["compensator"] = "fallback: PF only"
            self.diag.level = 1
            self.diag.message = "BP weights missing, PF only"
        else:
            self.diag.values["compensator"] = str(path) if compensator else "disabled"
        GapEstimator(replace(params, n_particles=16), camera.period_s, compensator).update(
            1, 0.0)  # compile the kernels before the first frame
        self.estimator = GapEstimator(params, camera.period_s, compensator)
        # Open-loop replay: the head's motion does not change the recorded frames,
        # so it must not enter the model (the launcher sets this false there).
        self.use_head = self.declare_parameter(
            "use_head_position", True,
            ParameterDescriptor(description="use /welding_head/position as the known input")
        ).value
        self.head_mm = 0.0
        self.pub = self.ready.publisher(PoseWithCovarianceStamped, topics.ESTIMATE, STREAM_QOS)
        self.pub_pf = self.ready.publisher(PoseWithCovarianceStamped, topics.ESTIMATE_PF,
                                           STREAM_QOS)
        self.pub_kf = self.ready.publisher(PoseWithCovarianceStamped, topics.ESTIMATE_KF,
                                           STREAM_QOS) if params.run_kf else None
        if self.use_head:
            self.ready.subscription(PointStamped, topics.HEAD_POSITION, self.on_head, STATE_QOS)
        self.ready.subscription(PointStamped, topics.MEASUREMENT, self.on_measurement,
                                STREAM_QOS)
        self.create_service(Trigger, "~/reset", self.on_reset)

    def on_head(self, raw: bytes) -> None:
        """The head's lateral position (m): the model's known input."""
        self.head_mm = self.diag.head_mm(raw, self.head_mm)

    def on_measurement(self, raw: bytes) -> None:
        """Filter one measurement and publish the estimates with its header."""
        t0 = time.perf_counter()
        self.diag.received()
        try:
            stamp, frame_id, y = wire.read_point_stamped(raw)
            e = self.estimator.update(stamp, y / MM, self.head_mm)
        except GapTrackingError as exc:
            self.diag.count("rejected")
            self.diag.values["last_error"] = str(exc)
            self.get_logger().error(f"measurement rejected: {exc}", throttle_duration_sec=1.0)
            return
        self.pub.publish(_pose(stamp, frame_id, e.estimate_mm, e.estimate_var_mm2))
        self.pub_pf.publish(_pose(stamp, frame_id, e.pf_mm, e.pf_var_mm2))
        if self.pub_kf is not None:
            self.pub_kf.publish(_pose(stamp, frame_id, e.kf_mm, e.kf_var_mm2))
        self.diag.count("estimates")
        if not math.isfinite(e.measured_mm):
            self.diag.count("predict_only")
        self.diag.values["pf_recoveries"] = self.estimator.pf.recoveries
        self.diag.latency(time.perf_counter() - t0)

    def on_reset(self, request: Trigger.Request, response: Trigger.Response
                 ) -> Trigger.Response:
        """Start the filter over."""
        self.estimator.reset()
        self.diag.count("resets")
        response.success, response.message = True, "filter reset"
        return response


def main(args: list[str] | None = None) -> int:
    """Run the node."""
    return run_nodes([GapEstimatorNode], args)


if __name__ == "__main__":
    raise SystemExit(main())
