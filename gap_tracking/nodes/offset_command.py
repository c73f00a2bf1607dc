"""offset_command: the gap's estimate -> /welding_head/cmd_offset and/or /welding_head/cmd_twist.

Thin adapter over the law (``command.controller.OffsetController``) and the
safety states (``command.supervisor``: may the robot move, one transition
table, the clock the frames are stamped on, ``frame_clock``). With
``command.source`` = path it
steers by /gap/path_position (the gap's position in the path frame at each
frame's stamp, from an estimator that uses the head feedback); with
deviation by /gap/estimate and the head's stamped positions
(/welding_head/position, interpolated at each frame's stamp). Either way
the setpoint leads by the frame's age when the command leaves (system
clock minus the frame's stamp; 0 when the stamps are frame time, as in a
replayed bag or lock-step) plus ``command.lead_dead_time_s``.

Commands carry the frame's stamp; after each, /welding_head/cmd_sent
(TimeReference) says when it left, for the frame-to-command latency.

A managed (lifecycle) node: unconfigured -> inactive -> active through the
standard lifecycle_msgs services (``~/change_state``, ``~/get_state``); only
an active node commands motion. Deactivation sends one zero-velocity
command at the held setpoint, then nothing until it is active again.
With ``autostart`` (the launcher sets it) it configures and activates
itself at start; ``~/enable`` (std_srvs/SetBool) activates (true) or
deactivates (false) it. The node says it is ready (for the replay to
start) only while active. A frame older
than ``command.watchdog_s`` when its command would leave (frames stamped on
the system clock) is not steered by: the node has fallen behind the camera.
A watchdog (wall clock) stops motion when estimates stop, stay invalid or
stay stale longer than ``command.watchdog_s``, counted from the exposure of
the newest valid frame. Frames in frame time (``frame_clock`` frame: a
replayed bag, lock-step) are judged in frame time, as offline: an invalid
one brakes and holds at its stamp, and the watchdog counts from the receipt
of the newest frame, valid or not, so it acts only when they stop coming:
the setpoint brakes inside
the acceleration limit and holds; diagnostics say "watchdog"; tracking
resumes with the next valid estimate. When the camera says its stream has ended
(/gap_tracking/end_of_stream) and the last frame is commanded, the node
stops the same way but calls it "end of stream", not a fault. When the node
is stopped (SIGINT, SIGTERM), its zero-velocity command at the held setpoint
is its last: estimates still drained after it are counted
(``frames_after_stop``), not steered by, and the watchdog moves nothing more.
"""

from __future__ import annotations

import time
from typing import Any, Callable


from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PointStamped, PoseWithCovarianceStamped, TwistStamped
from rclpy.context import Context
from rclpy.lifecycle import LifecycleNode, State, TransitionCallbackReturn
from rclpy.timer import Timer
from sensor_msgs.msg import TimeReference
from std_msgs.msg import Header
from std_srvs.srv import SetBool

from gap_tracking import topics, wire
from gap_tracking.graph import CommandModes
from gap_tracking.command.ages import CommandAges
from gap_tracking.command.controller import Command, OffsetController, twist_mm_s
from gap_tracking.command.supervisor import Event, Motion, StampClock, Supervisor
from gap_tracking.config import CommandParams
from gap_tracking.wire import wire_stamp_ns
from gap_tracking.nodes.common.diagnostics import Diagnostics
from gap_tracking.nodes.common.head import HeadFeed
from gap_tracking.nodes.common.local_bus import LocalBus
from gap_tracking.nodes.common.params import (declare_read_only, declare_section,
                                              take_live_parameters)
from gap_tracking.nodes.common.process import GapTrackingNode, run_nodes
from gap_tracking.nodes.common.qos import END_QOS, STATE_QOS, STREAM_QOS, command_qos
from gap_tracking.nodes.common.readiness import Readiness
from gap_tracking.units import MM

WATCHDOG_CHECK_HZ = 200.0
# On stop: how long the last (rest) command may take to be acknowledged, on both command
# topics together. Every reliable reader counts, the recorder too: at nice 19 and behind
# on a run's images it took up to 2.2 s (a lock-step replay, recorded), while the robot
# side takes a few ms.
REST_ACK_S = 3.0


class OffsetCommandNode(GapTrackingNode, LifecycleNode):
    """Turns estimates into robot correction commands, while active: an adapter over the
    law (``OffsetController``) and the safety states (``command.supervisor``)."""

    def __init__(self, bus: LocalBus | None = None, context: Context | None = None) -> None:
        super().__init__("offset_command", context=context)
        self.params = p = declare_section(self, "command", CommandParams)
        self.controller = OffsetController(self.params)
        self.diag = Diagnostics(self, "offset command", self.params.hardware_id)
        clock = StampClock.named(declare_read_only(
            self, "frame_clock", "auto", "the clock the frames are stamped on: node (a live "
            "camera), frame (a replayed bag, lock-step) or auto (node when at most 1 s old)"
            ).value)
        self.supervisor = Supervisor(p.watchdog_s, clock)
        self.ready = Readiness(self, "offset_command", CommandModes(
            p.source, p.publish_twist, p.publish_offset, p.twist_position_gain_per_s), bus)
        self.head_feed = HeadFeed(self.diag)
        self.head = self.head_feed.history
        self.ages = CommandAges()  # each command's frame age, for the run's figures
        # Commands leave for the robot before anything else of the frame is done.
        qos = command_qos(p.deadline_s)
        missed = (lambda _: self.diag.count("deadline_missed")) if p.deadline_s > 0 else None
        self.pub_twist = self.ready.publisher(TwistStamped, topics.CMD_TWIST, qos,
                                              out_first=True, deadline_missed=missed)
        self.pub_offset = self.ready.publisher(PointStamped, topics.CMD_OFFSET, qos,
                                               out_first=True, deadline_missed=missed)
        self.pub_sent = self.ready.publisher(TimeReference, topics.CMD_SENT, STREAM_QOS)
        self.ready.subscription(PointStamped, topics.PATH_POSITION, self.on_path, STREAM_QOS)
        self.ready.subscription(PoseWithCovarianceStamped, topics.ESTIMATE, self.on_estimate,
                                STREAM_QOS)
        self.ready.subscription(PointStamped, topics.HEAD_POSITION, self.on_head, STATE_QOS)
        self.create_subscription(Header, topics.relative(topics.END_OF_STREAM),
                                 self.on_end_of_stream, END_QOS)
        self.create_service(SetBool, "~/enable", self.on_enable)
        take_live_parameters(self, "command", lambda: self.params, self._retune)
        self.create_timer(1.0 / WATCHDOG_CHECK_HZ, self.on_watchdog)
        self._deadline: Timer | None = None  # one check at the watchdog's exact deadline
        self.ready.gate = lambda: self.supervisor.moving
        if declare_read_only(self, "autostart", False, "configure and activate at start "
                             "(else a lifecycle manager does)").value:
            self.trigger_configure()
            self.trigger_activate()

    @property
    def lifecycle_state(self) -> str:
        """unconfigured, inactive, active (watchdog and end of stream too), stopped (the
        process is stopping: nothing moves again) or finalized."""
        return "active" if self.supervisor.moving else self.supervisor.state.value

    # ------------------------------------------------------------ lifecycle
    def on_configure(self, state: State) -> TransitionCallbackReturn:
        """Parameters and endpoints are in place from construction: nothing to load."""
        self.supervisor.step(Event.CONFIGURE)
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: State) -> TransitionCallbackReturn:
        """Command motion from the next estimate on, from the held setpoint."""
        self.controller.reset(self.controller.offset_mm)
        self.supervisor.step(Event.ACTIVATE)
        self.get_logger().info("active: commanding motion")
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: State) -> TransitionCallbackReturn:
        """Leave the robot at rest: one zero-velocity command at the held setpoint."""
        self._rest("inactive")
        self.supervisor.step(Event.DEACTIVATE)
        self.get_logger().info("inactive: no motion commanded")
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: State) -> TransitionCallbackReturn:
        """Back to unconfigured; the setpoint stays where it was held."""
        self.supervisor.step(Event.CLEANUP)
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: State) -> TransitionCallbackReturn:
        """Finalized: at rest if it was moving."""
        if self.supervisor.moving:
            self._rest("stopped")
        self.supervisor.step(Event.SHUTDOWN)
        return TransitionCallbackReturn.SUCCESS

    def _rest(self, why: str) -> None:
        if self.supervisor.last_good_s is not None:
            self._publish(Command(0.0, self.controller.offset_mm, why),
                          self.supervisor.last_stamp_ns)

    def _retune(self, params: CommandParams) -> None:
        """New gains and limits (set through the parameter services), from the next frame."""
        self.controller.retune(params)
        self.params = params
        self.supervisor.watchdog_s = params.watchdog_s

    def on_head(self, raw: bytes) -> None:
        """Stamped position feedback (m)."""
        self.head_feed.take(raw)

    def on_path(self, raw: bytes) -> None:
        """Command from the gap's path-frame position of one frame."""
        self._command(raw, wire.read_point_stamped,
                      lambda y_mm, stamp, age: self.controller.update_path(y_mm, stamp, age))

    def on_estimate(self, raw: bytes) -> None:
        """Command from the deviation estimate of one frame."""
        self._command(raw, wire.read_pose_y, lambda y_mm, stamp, age: self.controller.update(
            y_mm, stamp, self.head, age))

    def _command(self, raw: bytes, reader: Callable[[bytes], tuple[int, str, float]],
                 law: Callable[[float, int, float], Command]) -> None:
        """Read one frame's value (m), run the law on it (mm), publish the command."""
        t0 = time.perf_counter()
        msg = self.diag.read(reader, raw)
        if msg is None:
            return
        sup = self.supervisor
        refused = sup.refused()
        if refused is not None:
            self.diag.count(refused)  # not commanded: stopped, or not active
            return
        stamp, _, value = msg
        now_ns = self.now_ns()
        age_s = sup.age_s(stamp, now_ns)
        cmd = law(value / MM, stamp, age_s)
        if cmd.state == "stale":
            self.diag.count("stale_frames")
        for said in sup.commanded(cmd, value, stamp, now_ns, age_s, self.steady_s()):
            self._say(said, age_s)
        self.diag.stage(time.perf_counter() - t0)
        self._publish(cmd, stamp)
        self.pub_sent.publish(wire.time_reference(stamp, self.params.command_frame_id,
                                                  time.time_ns(), "offset_command"))
        if sup.frames_on_clock:  # the frame's age as its command leaves (0 is one on
            # bag time: the /clock of its own stamp)
            self.diag.latency(age_s)
            self.ages.add(age_s, stamp)

    def _say(self, what: str, age_s: float) -> None:
        """Log (and count) what the supervisor saw change at a frame."""
        if what == "stale":
            self.diag.say("stale", "warning",
                          f"frame {age_s * 1e3:.0f} ms old (> command.watchdog_s): the "
                          "tracker is behind the camera; braking and holding until "
                          "frames are fresh again")
        elif what == "resumed":
            self.get_logger().info("estimates are back: tracking resumed")
        else:  # the law's watchdog, on frame time
            self.diag.count("watchdog_trips")
            self.get_logger().warning(
                f"no valid estimate for more than {self.params.watchdog_s:.3f} s of frame "
                "time: motion stopped, offset held")

    def report(self) -> dict[str, Any]:
        """The run report: the node's counters and the frames' exposure-to-command ages."""
        return {**super().report(), "latency": self.ages.figures()}

    def on_stop(self) -> None:
        """Stopped: leave the robot at rest (a last command of zero velocity at the held
        setpoint, waited for until every reader has it, at most REST_ACK_S), and say
        how old the frames were when their commands left. Nothing is commanded after
        it: not the estimates still drained, not the watchdog's braking (which would
        move the setpoint on from where the rest command held it)."""
        moving = self.supervisor.moving
        self.supervisor.step(Event.STOP)  # from here on only the rest command below
        if moving:
            self._rest("stopped")
            deadline = time.monotonic() + REST_ACK_S
            for pub in (self.pub_offset, self.pub_twist):
                if pub is not None and not pub.delivered(max(deadline - time.monotonic(), 1e-3)):
                    self.get_logger().warning(
                        f"the rest command on {pub.topic} was not acknowledged by every "
                        f"reader within {REST_ACK_S:g} s: the robot side may not have it")
        self.get_logger().info(self.ages.line())

    def on_end_of_stream(self, msg: Header) -> None:
        """The camera's stream ended cleanly after the frame stamped msg.stamp."""
        self.supervisor.end_of_stream_ns = wire_stamp_ns(msg.stamp)

    def _check_at_deadline(self) -> None:
        assert self._deadline is not None
        self._deadline.cancel()
        self.on_watchdog()

    def on_watchdog(self) -> None:
        """Stop motion when valid estimates have stopped for longer than watchdog_s: from
        the periodic check, or, once the deadline is nearer than one check period, from a
        one-off timer set to it (so the stop comes at watchdog_s, not up to a period later;
        a timer re-armed by every estimate instead had left the watchdog silent)."""
        sup = self.supervisor
        if sup.state is Motion.STOPPED:
            return
        look = sup.look(self.steady_s())
        if look is None:
            if not sup.moving:
                self.diag.values["state"] = self.lifecycle_state
                self.diag.level, self.diag.message = DiagnosticStatus.OK, self.lifecycle_state
            return
        if sup.state is Motion.ACTIVE and 0.0 < look.remaining_s <= 1.0 / WATCHDOG_CHECK_HZ:
            if self._deadline is not None:
                self.destroy_timer(self._deadline)
            self._deadline = self.create_timer(look.remaining_s + 1e-4, self._check_at_deadline)
        self.diag.values["since_last_estimate_s"] = f"{look.quiet_s:.3f}"
        if look.event is not None:
            if sup.step(look.event) is Motion.ACTIVE:
                if sup.state is Motion.ENDED:
                    self.get_logger().info("end of stream: motion stopped, offset held")
                else:
                    self.diag.count("watchdog_trips")
                    self.get_logger().warning(f"no valid estimate for {look.quiet_s:.3f} s: "
                                              "motion stopped, offset held")
            cmd = self.controller.tick(sup.tick_s(look.quiet_s, self.controller.braking_s()))
            if sup.state is Motion.ENDED:
                cmd = Command(cmd.velocity_mm_s, cmd.offset_mm, sup.state.value)
            self._publish(cmd, sup.last_stamp_ns)
        state = sup.label(self.controller.state)  # "watchdog" too when frame time says so
        self.diag.values["state"] = state
        fault = state == "watchdog"
        self.diag.level = DiagnosticStatus.ERROR if fault else DiagnosticStatus.OK
        self.diag.message = ("watchdog: no valid estimates, motion stopped" if fault else
                             "end of stream" if sup.state is Motion.ENDED else "ok")

    def _publish(self, cmd: Command, stamp: int) -> None:
        frame_id = self.params.command_frame_id
        if self.pub_twist is not None:
            newest = self.head.newest_ns  # the head's newest feedback, if any
            head_mm = None if newest is None else self.head.at(newest).position_mm
            self.pub_twist.publish(wire.twist_stamped(
                stamp, frame_id, twist_mm_s(cmd, head_mm, self.params) * MM))
        if self.pub_offset is not None:
            self.pub_offset.publish(wire.point_stamped(stamp, frame_id, cmd.offset_mm * MM))
        self.diag.count("commands")

    def on_enable(self, request: SetBool.Request, response: SetBool.Response
                  ) -> SetBool.Response:
        """Activate (true) or deactivate (false): the lifecycle transitions, by one call."""
        if request.data:
            if self.lifecycle_state == "unconfigured":
                self.trigger_configure()
            if self.lifecycle_state == "inactive":
                self.trigger_activate()
        elif self.lifecycle_state == "active":
            self.trigger_deactivate()
        response.success = self.lifecycle_state == ("active" if request.data else "inactive") \
            or (not request.data and self.lifecycle_state == "unconfigured")
        response.message = f"offset_command is {self.lifecycle_state}"
        return response


def main(args: list[str] | None = None) -> int:
    """Run the node."""
    return run_nodes([OffsetCommandNode], args)


if __name__ == "__main__":
    raise SystemExit(main())
