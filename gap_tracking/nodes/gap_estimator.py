"""gap_estimator: /gap/measurement + /welding_head/position -> /gap/estimate, /gap/path_position.

Thin adapter over ``GapEstimator`` (PF + BP, KF optional on /gap/estimate_kf,
the PF alone on /gap/estimate_pf). The time step of Eq. 14 comes from the
measurement stamps. With ``use_head_position`` the head's position *at each
frame's stamp* is the model's known input: the stamped feedback is kept
(``HeadHistory``) and interpolated at the stamp, or extrapolated over at most
20 ms when the feedback lags behind the frame. On the wall clock a measurement
whose stamp the feedback has not reached yet waits for it, ``head_wait_s`` at
most (0: never; the launcher sets 0 in lock-step, whose axis moves only on the
commands): the head's motion is the loop's own, and an extrapolated head
position fed back through the path position and the model's input rings up
the loop (the robot's correction swinging the head further each time). The
waits are counted (``head_waits``). The node also publishes the
gap's position in the path frame (/gap/path_position: that head position +
the estimate, less the robot's vibration while a mode is modelled, since it
moves the beam and not the gap; without ``use_head_position``, as in an
open-loop replay, the head is held at 0), which the command law steers by.
``~/reset``
(std_srvs/Trigger) starts the filter over. ``max_frame_age_s`` (0: off;
``common.FrameAgeGuard``) is for live frames: a measurement older than that
when the node takes it is skipped (``stale_measurements``).
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PointStamped, PoseWithCovarianceStamped
from rclpy.context import Context
from rclpy.lifecycle import LifecycleNode
from std_srvs.srv import Trigger

from gap_tracking import topics, wire
from gap_tracking.graph import EstimatorModes
from gap_tracking.config import (CameraGeometry, CompensatorParams, FilterParams, FrameIds,
                                 resolve_beside)
from gap_tracking.errors import GapTrackingError
from gap_tracking.estimation.estimator import GapEstimator, load_compensator_file
from gap_tracking.nodes.common.diagnostics import Diagnostics
from gap_tracking.nodes.common.frame_age import FrameAgeGuard
from gap_tracking.nodes.common.lifecycle import ManagedWork
from gap_tracking.nodes.common.head import HeadFeed, HeadWait
from gap_tracking.servo.feedback import HEAD_WAIT_S
from gap_tracking.nodes.common.local_bus import LocalBus
from gap_tracking.nodes.common.params import declare_read_only, declare_section
from gap_tracking.nodes.common.process import GapTrackingNode, run_nodes
from gap_tracking.nodes.common.qos import STATE_QOS, STREAM_QOS
from gap_tracking.nodes.common.readiness import Readiness
from gap_tracking.units import MM
from gap_tracking.warm_up import warm_estimator

# A refined vibration mode is logged again once its frequency moved this share (1 %).
REFINED_LOG_SHARE = 0.01
WAIT_FOR_LOOKS = ("a frame waits for the vibration looks' worker when it is behind (the "
                  "estimates are then offline's bit for bit: lock-step, replays); false: "
                  "their answers are applied when they come, no frame waits for them")


def _pose(stamp: int, frame_id: str, y_mm: float, var_mm2: float) -> bytes:
    """An estimate on the wire: position.y (m), covariance[7] (m^2); no estimate (nothing
    observed for longer than the coast time) is NaN with an infinite variance."""
    return wire.pose_with_covariance_stamped(stamp, frame_id, y_mm * MM, var_mm2 * MM * MM)


class GapEstimatorNode(GapTrackingNode, ManagedWork, LifecycleNode):
    """Filters the measurements (a managed node: while active)."""

    def __init__(self, bus: LocalBus | None = None, context: Context | None = None) -> None:
        super().__init__("gap_estimator", context=context)
        camera = declare_section(self, "camera", CameraGeometry)
        params = declare_section(self, "filter", FilterParams)
        comp_params = declare_section(self, "compensator", CompensatorParams)
        path = resolve_beside(None, comp_params.weights)
        self.diag = Diagnostics(self, "gap estimation", camera.hardware_id)
        compensator = self._load_compensator(comp_params, path)
        # The PF alone and the KF baseline are for evaluation, not for the cell: two
        # messages a frame on the critical path, so they are opt-in.
        self.publish_filters = declare_read_only(
            self, "publish_filters", False,
            "also publish /gap/estimate_pf and /gap/estimate_kf (evaluation; costs latency)"
        ).value
        # Open-loop replay: the head's motion does not change the recorded frames,
        # so it must not enter the model (the launcher sets this false there).
        self.use_head = declare_read_only(
            self, "use_head_position", True,
            "use /welding_head/position as the known input").value
        self.age = FrameAgeGuard(self, self.diag, "measurements")
        self.ready = Readiness(self, "gap_estimator", EstimatorModes(
            self.use_head, self.publish_filters, params.run_kf), bus)
        params = replace(params, run_kf=params.run_kf and self.publish_filters)
        # Every code path once before the first frame (kernels load on first use):
        # tracking, a jump, frames without a measurement, a track loss and its recovery.
        warm_estimator(params, camera.period_s, compensator, comp_params)
        # The vibration looks in a worker process, off the frame path: their answers are
        # applied filter.vibration_delay_frames later, as offline, if the frames wait for a
        # worker that is behind (wait_for_looks); else when they come.
        self.estimator = GapEstimator(params, camera.period_s, compensator, comp_params,
                                      looks_apart=True, looks_wait=declare_read_only(
                                          self, "wait_for_looks", False, WAIT_FOR_LOOKS).value)
        self.head = HeadFeed(self.diag)
        wait_s = declare_read_only(
            self, "head_wait_s", HEAD_WAIT_S, "with use_head_position: wait at most this long "
            "(s) for the head's feedback to reach a measurement's stamp (0: never)").value
        self.waits = HeadWait(self.head, self._filter, wait_s if self.use_head else 0.0)
        self.head_mm = 0.0  # the last head position used (the fallback before any feedback)
        self.path_frame_id = declare_section(self, "frames", FrameIds).base
        # Without head feedback the path position is the estimate itself: the head held
        # where it was when the frames were recorded.
        self.pub_path = self.ready.publisher(PointStamped, topics.PATH_POSITION, STREAM_QOS)
        self.pub = self.ready.publisher(PoseWithCovarianceStamped, topics.ESTIMATE, STREAM_QOS)
        self.pub_pf = self.ready.publisher(PoseWithCovarianceStamped, topics.ESTIMATE_PF,
                                           STREAM_QOS)
        self.pub_kf = self.ready.publisher(PoseWithCovarianceStamped, topics.ESTIMATE_KF,
                                           STREAM_QOS)
        self.ready.subscription(PointStamped, topics.HEAD_POSITION, self.on_head, STATE_QOS)
        self.ready.subscription(PointStamped, topics.MEASUREMENT, self.on_measurement,
                                STREAM_QOS)
        self.create_service(Trigger, "~/reset", self.on_reset)
        if self.waits.wait_s > 0:  # none waits longer, whatever else comes
            self.create_timer(self.waits.wait_s / 2, self.waits.release)
        self.vibration_said = None  # the vibration mode last reported in diagnostics
        self.vibration_logged_hz = math.nan  # ... and the frequency last logged
        self.vibration_events: list[dict[str, Any]] = []  # what was logged, for the report
        self.diag.values["vibration_hz"] = f"{params.vibration_hz:g} (configured)" \
            if params.vibration_hz > 0 else "none found"
        self.ready.gate = lambda: self.active
        self.manage("estimating")

    def _load_compensator(self, comp_params: CompensatorParams, path: Any) -> Any:
        """The BP network (None: disabled or missing, PF only), said in diagnostics."""
        compensator, warning = load_compensator_file(comp_params, path)
        if warning:
            self.get_logger().warning(warning)
            self.diag.values["compensator"] = "fallback: PF only"
            self.diag.level = DiagnosticStatus.WARN
            self.diag.message = "BP weights missing, PF only"
        else:
            self.diag.values["compensator"] = str(path) if compensator else "disabled"
        return compensator

    def _say_vibration(self) -> None:
        """Report a vibration mode the estimator found, refined or dropped: always in
        diagnostics; in the log when found, dropped or refined by more than
        ``REFINED_LOG_SHARE`` of its frequency since last logged (the longer looks retune
        it a few times a second)."""
        before = self.vibration_said
        mode = self.vibration_said = self.estimator.vibration
        self.diag.values["vibrations_lost"] = self.estimator.vibrations_lost
        if mode is None:
            self.vibration_logged_hz = math.nan
            self.diag.values["vibration_hz"] = "none found"
            self.diag.values.pop("vibration_amplitude_mm", None)
            if before is not None and self.estimator.vibrations_lost:
                self.vibration_events.append({"change": "lost", "hz": before.hz})
                self.get_logger().info(
                    f"vibration mode lost: {before.hz:.2f} Hz is no longer seen; the filter "
                    "goes on without it")
            return
        self.diag.values["vibration_hz"] = f"{mode.hz:.2f}"
        self.diag.values["vibration_amplitude_mm"] = f"{mode.amplitude_mm:.4f}"
        if before is not None \
                and abs(mode.hz - self.vibration_logged_hz) <= REFINED_LOG_SHARE * mode.hz:
            return
        self.vibration_logged_hz = mode.hz
        what = "found" if before is None else "refined"
        self.vibration_events.append({"change": what, "hz": mode.hz,
                                      "amplitude_mm": mode.amplitude_mm})
        self.get_logger().info(
            f"vibration mode {what}: {mode.hz:.2f} Hz, amplitude {mode.amplitude_mm:.4f} mm "
            f"(standing {mode.snr:.0f}x out of the noise); the filter models it")

    def on_head(self, raw: bytes) -> None:
        """The head's stamped lateral position (m): the model's known input; the
        measurements it was awaited for are filtered."""
        self.head.take(raw)
        self.waits.release()

    def _head_at(self, stamp: int) -> float:
        """The head position (mm) at a frame's stamp (the last one used while none is known)."""
        self.head_mm = self.head.at(stamp, self.head_mm)
        return self.head_mm

    def on_measurement(self, raw: bytes) -> None:
        """Filter one measurement (once the head's feedback reaches its stamp, or
        ``head_wait_s`` has passed) and publish the estimates with its header."""
        self.diag.received()
        if self.inactive(self.diag) or self.age.stale(raw):
            return
        self.waits.offer(raw)

    def _filter(self, raw: bytes) -> None:
        """Filter one measurement and publish the estimates with its header."""
        if not self.active:  # deactivated while it waited
            return
        t0 = time.perf_counter()
        try:
            stamp, frame_id, y = wire.read_point_stamped(raw)
            e = self.estimator.update(stamp, y / MM,
                                      self._head_at(stamp) if self.use_head else 0.0)
        except GapTrackingError as exc:
            self.diag.count("rejected")
            self.diag.values["last_error"] = str(exc)
            self.diag.say("rejected", "error", f"measurement rejected: {exc}")
            return
        self.diag.stage(time.perf_counter() - t0)
        self.pub.publish(_pose(stamp, frame_id, e.estimate_mm, e.estimate_var_mm2))
        self.pub_path.publish(wire.point_stamped(stamp, self.path_frame_id, e.path_mm * MM))
        if self.pub_pf is not None:
            self.pub_pf.publish(_pose(stamp, frame_id, e.pf_mm, e.pf_var_mm2))
        if self.pub_kf is not None:
            self.pub_kf.publish(_pose(stamp, frame_id, e.kf_mm, e.kf_var_mm2))
        self.diag.count("estimates")
        if not math.isfinite(e.measured_mm):
            self.diag.count("predict_only")
        if not math.isfinite(e.estimate_mm):
            self.diag.count("unobserved")
        self.diag.values["pf_recoveries"] = self.estimator.pf.recoveries
        self.diag.values["outliers_dropped"] = self.estimator.outliers
        if self.estimator.gate is not None:
            self.diag.values["bp_share"] = f"{e.bp_share:.2f}"
        if self.estimator.vibration is not self.vibration_said:
            self._say_vibration()
        if self.estimator.looks is not None:
            self.diag.values["vibration_waits"] = self.estimator.looks.waits
        self.diag.latency(time.perf_counter() - t0)

    def on_reset(self, request: Trigger.Request, response: Trigger.Response
                 ) -> Trigger.Response:
        """Start the filter over."""
        self.waits.clear()
        self.estimator.reset()
        self.diag.count("resets")
        response.success, response.message = True, "filter reset"
        return response

    def report(self) -> dict[str, Any]:
        """The run report: the node's counters, and the vibration modes it said it found,
        refined (by more than REFINED_LOG_SHARE) and lost, in order."""
        return {**super().report(), "vibration": self.vibration_events}

    def on_drained(self) -> None:
        """The inputs skipped as too old, if any; the looks' worker ended."""
        self.age.report()
        if self.estimator.looks is not None:
            waits = self.diag.values["vibration_waits"] = self.estimator.looks.waits
            what = "waited for them" if self.estimator.looks.wait else \
                "found them behind (their answers applied when they came)"
            self.get_logger().info(f"vibration mode looks (their worker process): {waits} "
                                   f"frames {what}")
        self.estimator.close()


def main(args: list[str] | None = None) -> int:
    """Run the node."""
    return run_nodes([GapEstimatorNode], args)


if __name__ == "__main__":
    raise SystemExit(main())
