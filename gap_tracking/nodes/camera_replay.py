"""camera_replay: a rosbag2 bag (or a scenario rendered in closed loop) -> /camera/ir/image_raw.

Modes:

* ``replay`` (open loop): the bag's image and ground-truth messages are
  published as they are stored (serialized CDR, never decoded), paced by
  their stamps at ``rate`` (0 = as fast as possible), ``loop_count`` times
  (stamps shifted so they keep increasing), from ``start_offset_s``.
* ``closed_loop``: each frame is rendered from the scenario's seam minus the
  head position *at the frame's stamp* (the stamped /welding_head/position
  feedback, interpolated, or extrapolated over at most 20 ms), so the
  tracking really steers the head; /gap/ground_truth carries the true
  deviation of each frame. Without lock-step the world runs on the system
  clock, as a cell does: frame k is exposed at start + k frame periods
  (its stamp, on the system clock the servo simulation also runs on) and
  rendered as soon as that time has come; ``rate`` must then be 1. Like a
  camera driver, it holds at most ``buffer_frames`` frames for a tracker that
  is behind and drops the older ones, so a stall leaves no backlog. A frame
  sent more than 4 ms after its stamp is counted late, and the final log
  line says whether the replay kept real time and how many frames it dropped.

When each frame goes out is decided by ``camera.schedule.ReplaySchedule``,
what goes out by a source of ``camera.sources`` (``BagFrames``, or
``WeldFrames`` over ``camera.world.WeldWorld``, the world the ROS-free
``closed_loop`` steps too), all ROS-free and unit-tested; this node holds the
publishers, timers and readiness.

``lockstep`` sends frame k+1 only after /gap/estimate of frame k has come
back (and, in closed loop, the head position of frame k), with a timeout:
regression runs are then deterministic. Before the first frame the node
waits until every topic in ``wait_topics`` ("topic:count") has that many
subscribers in the ROS graph, its own writers are matched in DDS with the
readers the launcher expects, and every node named in ``wait_ready`` has
said the same of its endpoints (common.readiness.Readiness), so no frame is lost to
discovery. ``~/pause`` (SetBool) and
``~/step`` (Trigger) pause, resume and single-step. Optional /clock.
"""

from __future__ import annotations

import time
from typing import Any, Iterator

from geometry_msgs.msg import PointStamped, PoseWithCovarianceStamped
from rclpy.context import Context
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Image, TimeReference
from std_msgs.msg import Header
from std_srvs.srv import SetBool, Trigger

from gap_tracking import topics, wire
from gap_tracking.graph import ReplayModes
from gap_tracking.camera.scenarios import get_scenario
from gap_tracking.camera.schedule import BUFFER_FRAMES, LATE_NS, replay_line
from gap_tracking.camera.sources import BagFrames, ReplayOptions, WeldFrames
from gap_tracking.camera.world import WeldWorld
from gap_tracking.config import CameraGeometry, FrameIds, RendererParams
from gap_tracking.errors import GapTrackingError
from gap_tracking.evaluation import CLOSED_LOOP_SETTLE_S
from gap_tracking.nodes.common.diagnostics import Diagnostics
from gap_tracking.nodes.common.head import HeadFeed
from gap_tracking.nodes.common.local_bus import LocalBus
from gap_tracking.nodes.common.params import declare_read_only, declare_section
from gap_tracking.nodes.common.process import GapTrackingNode, run_nodes
from gap_tracking.nodes.common.qos import CAMERA_QOS, END_QOS, STATE_QOS, STREAM_QOS
from gap_tracking.nodes.common.readiness import Readiness, StartGate, topic_counts
from gap_tracking.units import NS


SETTLE_S = 0.2  # after everything is matched, before the first frame
WALL_TICK_LEAD_NS = 100_000  # on the wall clock, a frame's exposure precedes its tick by this


# The replay's own parameters (name: default, description); the camera, frames and
# renderer sections come from the config.
PARAMETERS: dict[str, tuple[Any, str]] = {
    "mode": ("replay", "replay (a bag, open loop) or closed_loop (a scenario rendered where "
                       "the simulated head is)"),
    "bag": ("", "replay: the rosbag2 folder (MCAP or sqlite3) of frames"),
    "scenario": ("", "closed_loop: the scenario to render (gap-tracking scenarios)"),
    "seed": (-1, "closed_loop: the scenario's noise seed (-1: its own)"),
    "rate": (1.0, "replay speed (1: the stamps' pace; 0: as fast as the graph takes it)"),
    "lockstep": (False, "frame k + 1 only after estimate k (frame time: regression runs)"),
    "lockstep_timeout_s": (1.0, "lock-step: go on after this long without the estimate (s)"),
    "loop_count": (1, "replay the frames this many times, each lap's stamps shifted on"),
    "start_offset_s": (0.0, "start this far into the bag (s)"),
    "publish_clock": (False, "publish /clock at each frame's stamp, before the frame "
                             "(for use_sim_time)"),
    "wait_topics": ([f"{topics.IMAGE}:1"], "before the first frame: TOPIC:N subscribers"),
    "wait_ready": ([""], "before the first frame: the nodes whose endpoints must be matched"),
    "wait_timeout_s": (30.0, "give up waiting for readers after this long (s)"),
    "exit_when_done": (True, "end the process once the stream has ended"),
    "preload_mb": (2048.0, "replay: hold the bag's frames in memory up to this size (MB)"),
    "buffer_frames": (BUFFER_FRAMES, "closed loop on the wall clock: frames the camera holds "
                                     "for a reader that is behind; older ones are dropped"),
}


class FrameOut:
    """What goes on the wire for each frame of a source (a ``camera.sources.FrameSink``):
    /clock (with ``publish_clock``), the image, its send time and its ground truth."""

    def __init__(self, node: CameraReplayNode, publish_clock: bool) -> None:
        self.node, ready = node, node.ready
        self.bus = ready.bus  # the frame's time for the nodes of this process
        self.image = ready.publisher(Image, topics.IMAGE, CAMERA_QOS)
        self.truth = ready.publisher(PointStamped, topics.GROUND_TRUTH, STREAM_QOS)
        self.sent = ready.publisher(TimeReference, topics.FRAME_SENT, STREAM_QOS)
        self.clock = node.create_publisher(Clock, topics.CLOCK, 10) if publish_clock else None

    def send(self, stamp_ns: int, image: bytes, due_ns: int | None) -> None:
        """A frame (image CDR) out, due at ``due_ns`` (None: no due time): /clock first, so
        a node on ``use_sim_time`` takes each frame at or after its own time; then the
        image; the schedule told, the send-time probe (taken before the image and, in
        this process, the tracking of it), the count."""
        node = self.node
        if self.clock is not None:
            c = Clock()
            c.clock.sec, c.clock.nanosec = stamp_ns // NS, stamp_ns % NS
            self.clock.publish(c)
            self.bus.tick_clock(stamp_ns)  # the nodes of this process hear the frame at once
        sent_ns = time.time_ns()
        self.image.publish(image)
        node.schedule.sent_frame(stamp_ns, time.monotonic_ns(), sent_ns, due_ns)
        if not node.wall_clock:  # on the wall clock the stamp is the exposure time itself
            self.sent.publish(wire.time_reference(stamp_ns, node.camera.frame_id, sent_ns,
                                                  "camera_replay"))
        node.diag.count("frames")

    def send_truth(self, truth: bytes) -> None:
        """The frame's ground truth (PointStamped CDR) out."""
        self.truth.publish(truth)


class CameraReplayNode(GapTrackingNode, Node):
    """Feeds frames into the graph: publishers, timers and callbacks around a
    ``ReplaySchedule``, which decides when each frame goes out."""

    _finished_s = 0.0  # when the stream ended (monotonic s)
    _started_unix_s = _finished_unix_s = 0.0  # ... and when it started and ended (Unix s)

    def __init__(self, bus: LocalBus | None = None, context: Context | None = None) -> None:
        super().__init__("camera_replay", context=context)
        self.camera = declare_section(self, "camera", CameraGeometry)
        seam_frame = declare_section(self, "frames", FrameIds).seam  # the truth's
        renderer_params = declare_section(self, "renderer", RendererParams)
        p = {name: declare_read_only(self, name, default, doc).value
             for name, (default, doc) in PARAMETERS.items()}
        self.options = o = ReplayOptions(
            p["mode"], p["bag"], p["scenario"], p["seed"], float(p["rate"]), p["lockstep"],
            float(p["lockstep_timeout_s"]), p["loop_count"], float(p["start_offset_s"]),
            p["buffer_frames"]).check()
        self.mode, self.lockstep = self.options.mode, self.options.lockstep
        self.wall_clock = self.options.wall_clock
        self.exit_when_done = p["exit_when_done"]
        self.schedule = o.schedule(self._period_ns)
        self.diag = Diagnostics(self, "frame source", self.camera.hardware_id)
        self.head = HeadFeed(self.diag)
        log = self.get_logger().info
        if o.mode == "replay":
            self.source: BagFrames | WeldFrames = BagFrames(o, self._period_ns,
                                                            float(p["preload_mb"]), log)
        else:
            world = WeldWorld(get_scenario(o.scenario), self.camera, renderer_params, o.seed)
            log(f"closed loop: {world.n_frames} frame backgrounds rendered ahead in "
                f"{world.render_ahead():.1f} s")
            self.source = WeldFrames(world, o.wall_clock, self.head.at,
                                     (self.camera.frame_id, seam_frame))

        self.ready = Readiness(self, "camera_replay", ReplayModes(self.mode, self.lockstep),
                               bus)
        self.out = FrameOut(self, p["publish_clock"])
        self._last_stamp = 0
        self._frames: Iterator[int] | None = None  # each step publishes a frame: its stamp
        self._total = 0
        self._t0 = 0.0
        self._stop_timer = None
        self.exit_code = 0
        # Only what this mode needs (gap_tracking.graph): each costs a delivery per frame.
        # Always through DDS and the executor, even beside the tracker in one process:
        # the replay paces itself on its timers, never inside another node's callback.
        self.ready.subscription(PoseWithCovarianceStamped, topics.ESTIMATE, self.on_estimate,
                                STREAM_QOS, local=False)
        self.ready.subscription(PointStamped, topics.HEAD_POSITION, self.on_head, STATE_QOS,
                                local=False)
        self.gate = StartGate(self.ready, topic_counts(p["wait_topics"]), p["wait_ready"])
        self.pub_end = self.create_publisher(Header, topics.relative(topics.END_OF_STREAM),
                                             END_QOS)
        self.create_service(SetBool, "~/pause", self.on_pause)
        self.create_service(Trigger, "~/step", self.on_step)
        # Everything runs in executor callbacks (no thread): a start-up timer waits for
        # the graph, then a frame-period timer paces the replay, or each estimate's
        # arrival releases the next frame (lock-step).
        self._deadline = time.monotonic() + float(p["wait_timeout_s"])
        self._startup = self.create_timer(0.05, self.on_startup)
        self._ticker = None
        self._progress = None

    # ----------------------------------------------------------- callbacks
    def on_startup(self) -> None:
        """Wait until the graph is matched (wait_topics, wait_ready, own writers), then start."""
        missing = self.gate.missing()
        if missing and time.monotonic() < self._deadline:
            return
        self._startup.cancel()
        if missing:
            self.get_logger().error(f"graph never matched: {', '.join(missing)}")
            self._finish(1)
            return
        self._startup = self.create_timer(SETTLE_S, self._begin)

    def _begin(self) -> None:
        self._startup.cancel()
        try:
            self._total = self.source.count()
            self._frames = self.source.frames(self.schedule, self.out)
            if self.mode == "replay":
                next(self._frames)  # opens the bag (and reads it into memory)
        except GapTrackingError as exc:
            self.get_logger().error(f"replay stopped: {exc}")
            self._finish(2)
            return
        self.get_logger().info(f"replay started: {self._total} frames, mode {self.mode}, "
                               f"rate {self.schedule.rate:g}, lockstep {self.lockstep}")
        self._t0, self._started_unix_s = time.monotonic(), time.time()
        self._progress = self.create_timer(1.0, self.on_progress)
        if self.lockstep:
            self._ticker = self.create_timer(
                max(self.schedule.lockstep_timeout_ns / NS / 4, 0.01), self.on_lockstep_timeout)
            self._next()
        elif self.wall_clock:
            # The first exposure just before the first tick: each tick then comes
            # just after a frame's exposure time.
            self.schedule.start_wall_clock(time.time_ns() + self._period_ns - WALL_TICK_LEAD_NS)
            self._ticker = self.create_timer(self.camera.period_s, self.on_wall_tick)
        else:
            rate = self.schedule.rate
            period = 0.0 if rate <= 0 else 1.0 / (self.camera.frame_rate_hz * rate)
            self._ticker = self.create_timer(max(period, 1e-4), self.on_tick)

    def on_tick(self) -> None:
        """Paced (or unpaced) replay: publish every frame whose time has come."""
        late = self.schedule.late
        n = self.schedule.paced_due(time.monotonic_ns(), time.time_ns())
        if self.schedule.late > late:
            self.diag.count("late_frames", self.schedule.late - late)
        for _ in range(n):
            if not self._next():
                return

    def on_wall_tick(self) -> None:
        """Closed loop on the system clock: drop the frames the camera's buffer lost, send
        those exposed whose head position is known (the camera sees the head where it
        really was; ``camera.schedule``: how long a frame waits for it)."""
        if self._frames is None:
            return
        due = self.schedule.wall_clock_due(time.time_ns())
        for _ in range(due.drop):
            if not self._drop_frame():
                self._next()  # every frame is exposed: the end
                return
        for _ in range(due.send):
            if not self._next():
                return

    def on_estimate(self, raw: bytes) -> None:
        """Lock-step: the estimate of a frame came back."""
        self.schedule.estimate(wire.stamp_of(raw))
        self._maybe_release()

    def on_head(self, raw: bytes) -> None:
        """Closed loop: the head's stamped lateral position (m)."""
        stamp = self.head.take(raw)
        if stamp is None:
            return
        self.schedule.head(stamp)
        if self.wall_clock and self._ticker is not None:
            self.on_wall_tick()  # a frame may have been waiting for this position
        self._maybe_release()

    def _maybe_release(self) -> None:
        if self.schedule.released():
            self._next()

    def on_lockstep_timeout(self) -> None:
        """Lock-step: an estimate that never came back does not stall the replay."""
        if self.schedule.timed_out(time.monotonic_ns()):
            self.diag.count("lockstep_timeouts")
            self._next()

    def on_progress(self) -> None:
        """A progress line a second."""
        elapsed = time.monotonic() - self._t0
        sent = self.schedule.sent
        line = (f"progress {sent}/{self._total} frames, {sent / max(elapsed, 1e-9):.0f} "
                f"frames/s, lockstep timeouts {self.diag.counts.get('lockstep_timeouts', 0)}")
        if self.schedule.dropped:
            line += f", dropped {self.schedule.dropped}"
        self.get_logger().info(line)

    def on_pause(self, request: SetBool.Request, response: SetBool.Response
                 ) -> SetBool.Response:
        """Pause (true) or resume (false)."""
        self.schedule.paused = bool(request.data)
        self._maybe_release()
        response.success, response.message = True, "paused" if request.data else "playing"
        return response

    def on_step(self, request: Trigger.Request, response: Trigger.Response
                ) -> Trigger.Response:
        """While paused, send one frame."""
        if self.schedule.paused and self._frames is not None:
            self._next()
        response.success, response.message = True, "one frame"
        return response

    def _next(self) -> bool:
        """Publish the next frame; False (and finish) at the end."""
        if self._frames is None:
            return False
        try:
            stamp = next(self._frames)
        except StopIteration:
            self._frames = None
            self._finished_s, self._finished_unix_s = time.monotonic(), time.time()
            self.get_logger().info(replay_line(self.replay_figures(), LATE_NS / 1e6,
                                               CLOSED_LOOP_SETTLE_S * 1e3))
            self._finish(0)
            return False
        except GapTrackingError as exc:
            self._frames = None
            self.get_logger().error(f"replay stopped: {exc}")
            self._finish(2)
            return False
        self._last_stamp = stamp
        return True

    def replay_figures(self) -> dict[str, Any]:
        """The replay's figures: the schedule's (frames sent, how late, dropped), their
        rate, the wall-clock times (Unix s) the stream started and finished, and in
        closed loop beam on gap over every exposure."""
        elapsed = (self._finished_s or time.monotonic()) - self._t0 if self._t0 else 0.0
        out = {**self.schedule.figures(), "elapsed_s": elapsed,
               "frames_per_s": self.schedule.sent / max(elapsed, 1e-9),
               "started_unix_s": self._started_unix_s, "finished_unix_s": self._finished_unix_s}
        return {**out, **self.source.figures()}

    def report(self) -> dict[str, Any]:
        """The run report: the node's counters and the replay's figures."""
        return {**super().report(), "replay": self.replay_figures()}

    def _finish(self, code: int) -> None:
        self.exit_code = code
        end = Header(frame_id=self.camera.frame_id)
        end.stamp.sec, end.stamp.nanosec = self._last_stamp // NS, self._last_stamp % NS
        self.pub_end.publish(end)  # a clean end, not a fault downstream
        for t in (self._ticker, self._progress):
            if t is not None:
                t.cancel()
        if self.exit_when_done:
            self._stop_timer = self.create_timer(0.2, self._shutdown)

    def _shutdown(self) -> None:
        self._stop_timer.cancel()
        self.request_stop()  # this process's nodes work off their queues, then exit

    def on_stop(self) -> None:
        """Stopped (SIGINT, or the end): send nothing more."""
        for t in (self._startup, self._ticker, self._progress):
            if t is not None:
                t.cancel()
        self._frames = None

    @property
    def _period_ns(self) -> int:
        return int(round(NS / self.camera.frame_rate_hz))

    def _drop_frame(self) -> bool:
        """Wall clock: the camera's buffer lost the next frame. False: none was left."""
        assert isinstance(self.source, WeldFrames)
        if not self.source.drop(self.schedule):
            return False
        self.diag.count("dropped_frames")
        return True


def main(args: list[str] | None = None) -> int:
    """Run the node; exits when the replay is done."""
    return run_nodes([CameraReplayNode], args)


if __name__ == "__main__":
    raise SystemExit(main())
