"""The frame source's ROS side, shared by ``camera_replay`` and ``weld_sim``.

A frame source sends /camera/ir/image_raw (and /gap/ground_truth, and the
send-time probe /camera/ir/frame_sent): ``camera_replay`` a bag's frames,
open loop; ``weld_sim`` a weld rendered where the simulated head is, closed
loop. What both do alike lives here: the start gate, the lock-step, pause
and single step, progress, the end-of-stream marker and the run report.
When each frame goes out is decided by ``camera.schedule.ReplaySchedule``,
what goes out by a source of ``camera.sources``; both are ROS-free and
unit-tested.

Before the first frame the node waits until every topic in ``wait_topics``
("topic:count") has that many subscribers in the ROS graph, its own writers
are matched in DDS with the readers the launcher expects, and every node
named in ``wait_ready`` has said the same of its endpoints
(common.readiness.Readiness), so no frame is lost to discovery.
``lockstep`` sends frame k+1 only after /gap/estimate of frame k has come
back (and, in closed loop, the head position of frame k), with a timeout:
regression runs are then deterministic. ``~/pause`` (SetBool) and
``~/step`` (Trigger) pause, resume and single-step. Optional /clock.
"""

from __future__ import annotations

import dataclasses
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
from gap_tracking.camera.schedule import LATE_NS, replay_line
from gap_tracking.camera.sources import BagFrames, ReplayOptions, WeldFrames
from gap_tracking.config import CameraGeometry
from gap_tracking.errors import GapTrackingError
from gap_tracking.evaluation import CLOSED_LOOP_SETTLE_S
from gap_tracking.graph import Modes
from gap_tracking.nodes.common.diagnostics import Diagnostics
from gap_tracking.nodes.common.local_bus import LocalBus
from gap_tracking.nodes.common.params import declare_read_only, declare_section
from gap_tracking.nodes.common.process import GapTrackingNode
from gap_tracking.nodes.common.qos import CAMERA_QOS, END_QOS, STREAM_QOS
from gap_tracking.nodes.common.readiness import Readiness, StartGate, topic_counts
from gap_tracking.units import NS


# After everything is matched, before the first frame: the graph's processes are about
# a second old when their DDS matches are made, and the stream does not begin in what is
# left of their start (its first second).
SETTLE_S = 1.0

Parameters = dict[str, tuple[Any, str]]  # name: (default, description)

# The parameters both frame sources declare; each adds its own, and the camera (and the
# weld simulation's renderer and frames) sections come from the config.
PARAMETERS: Parameters = {
    "rate": (1.0, "replay speed (1: the stamps' pace; 0: as fast as the graph takes it)"),
    "lockstep": (False, "frame k + 1 only after estimate k (frame time: regression runs)"),
    "lockstep_timeout_s": (1.0, "lock-step: go on after this long without the estimate (s)"),
    "publish_clock": (False, "publish /clock at each frame's stamp, before the frame "
                             "(for use_sim_time)"),
    "wait_topics": ([f"{topics.IMAGE}:1"], "before the first frame: TOPIC:N subscribers"),
    "wait_ready": ([""], "before the first frame: the nodes whose endpoints must be matched"),
    "wait_timeout_s": (30.0, "give up waiting for readers after this long (s)"),
    "exit_when_done": (True, "end the process once the stream has ended"),
}
_FLOATS = ("rate", "lockstep_timeout_s", "start_offset_s")


class FrameOut:
    """What goes on the wire for each frame of a source (a ``camera.sources.FrameSink``):
    /clock (with ``publish_clock``), the image, its send time and its ground truth."""

    def __init__(self, node: FrameSourceNode, publish_clock: bool) -> None:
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
                                                  node.NAME))
        node.diag.count("frames")

    def send_truth(self, truth: bytes) -> None:
        """The frame's ground truth (PointStamped CDR) out."""
        self.truth.publish(truth)


class FrameSourceNode(GapTrackingNode, Node):
    """Feeds frames into the graph: publishers, timers and callbacks around a
    ``ReplaySchedule``, which decides when each frame goes out. A subclass names the
    node (``NAME``, also its role in ``gap_tracking.graph``), its source's ``MODE``, its
    own parameters (``OWN``), builds its source (``make_source``) and its modes, and
    starts its free-running ticker (``start_ticker``); lock-step is common to both."""

    NAME = ""
    MODE = ""  # camera.sources.ReplayOptions.mode
    OWN: Parameters = {}
    _finished_s = 0.0  # when the stream ended (monotonic s)
    _started_unix_s = _finished_unix_s = 0.0  # ... and when it started and ended (Unix s)

    def __init__(self, bus: LocalBus | None = None, context: Context | None = None) -> None:
        super().__init__(self.NAME, context=context)
        self.camera = declare_section(self, "camera", CameraGeometry)
        p = {name: declare_read_only(self, name, default, doc).value
             for name, (default, doc) in self.parameters().items()}
        known = {f.name for f in dataclasses.fields(ReplayOptions)}
        self.options = ReplayOptions(mode=self.MODE, **{
            k: float(v) if k in _FLOATS else v for k, v in p.items() if k in known}).check()
        self.lockstep, self.wall_clock = self.options.lockstep, self.options.wall_clock
        self.exit_when_done = p["exit_when_done"]
        self.schedule = self.options.schedule(self._period_ns)
        self.diag = Diagnostics(self, "frame source", self.camera.hardware_id)
        self.source = self.make_source(p)
        self.ready = Readiness(self, self.NAME, self.modes(), bus)
        self.out = FrameOut(self, p["publish_clock"])
        self._last_stamp = 0
        self._frames: Iterator[int] | None = None  # each step publishes a frame: its stamp
        self._total = 0
        self._t0 = 0.0
        self._stop_timer = None
        self.exit_code = 0
        # Only what this mode needs (gap_tracking.graph): each costs a delivery per frame.
        # Always through DDS and the executor, even beside the tracker in one process:
        # the source paces itself on its timers, never inside another node's callback.
        self.ready.subscription(PoseWithCovarianceStamped, topics.ESTIMATE, self.on_estimate,
                                STREAM_QOS, local=False)
        self.gate = StartGate(self.ready, topic_counts(p["wait_topics"]), p["wait_ready"])
        self.pub_end = self.create_publisher(Header, topics.relative(topics.END_OF_STREAM),
                                             END_QOS)
        self.create_service(SetBool, "~/pause", self.on_pause)
        self.create_service(Trigger, "~/step", self.on_step)
        # Everything runs in executor callbacks (no thread): a start-up timer waits for
        # the graph, then a frame-period timer paces the frames, or each estimate's
        # arrival releases the next frame (lock-step).
        self._deadline = time.monotonic() + float(p["wait_timeout_s"])
        self._startup = self.create_timer(0.05, self.on_startup)
        self._opened: Iterator[int] | None = None  # the frames, before the first is sent
        self._ticker: Any = None
        self._progress: Any = None

    @classmethod
    def parameters(cls) -> Parameters:
        """The node's own parameters: both sources' and its own (name: default, doc)."""
        return {**PARAMETERS, **cls.OWN}

    # ------------------------------------------------------------ a subclass's
    def make_source(self, p: dict[str, Any]) -> BagFrames | WeldFrames:
        """The frames' source, from the node's parameter values."""
        raise NotImplementedError

    def modes(self) -> Modes:
        """The node's modes (``gap_tracking.graph``): which endpoints it creates."""
        raise NotImplementedError

    def start_ticker(self) -> None:
        """Start sending without lock-step: set ``self._ticker``."""
        raise NotImplementedError

    def open_source(self, frames: Iterator[int]) -> None:
        """Called with the frames to send before the graph is matched, inside the start's
        error handling (a GapTrackingError ends the node with code 2)."""

    # ----------------------------------------------------------- callbacks
    def on_startup(self) -> None:
        """Open the source (a bag read into memory while the graph matches), wait until
        the graph is matched (wait_topics, wait_ready, own writers), then start."""
        if self._opened is None and not self._open():
            return
        missing = self.gate.missing()
        if missing and time.monotonic() < self._deadline:
            return
        self._startup.cancel()
        if missing:
            self.get_logger().error(f"graph never matched: {', '.join(missing)}")
            self._finish(1)
            return
        self._startup = self.create_timer(SETTLE_S, self._begin)

    def _open(self) -> bool:
        """The frames made ready to send; False (and the end, code 2) if they cannot be."""
        try:
            self._total = self.source.count()
            self._opened = self.source.frames(self.schedule, self.out)
            self.open_source(self._opened)
        except GapTrackingError as exc:
            self._startup.cancel()
            self.get_logger().error(f"replay stopped: {exc}")
            self._finish(2)
            return False
        return True

    def _begin(self) -> None:
        self._startup.cancel()
        self._frames = self._opened
        self.get_logger().info(f"replay started: {self._total} frames, {self.NAME}, "
                               f"rate {self.schedule.rate:g}, lockstep {self.lockstep}")
        self._t0, self._started_unix_s = time.monotonic(), time.time()
        self._progress = self.create_timer(1.0, self.on_progress)
        if self.lockstep:
            self._ticker = self.create_timer(
                max(self.schedule.lockstep_timeout_ns / NS / 4, 0.01), self.on_lockstep_timeout)
            self._next()
        else:
            self.start_ticker()

    def on_estimate(self, raw: bytes) -> None:
        """Lock-step: the estimate of a frame came back."""
        self.schedule.estimate(wire.stamp_of(raw))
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
        """The stream's figures: the schedule's (frames sent, how late, dropped), their
        rate, the wall-clock times (Unix s) the stream started and finished, and the
        source's own (in closed loop beam on gap over every exposure)."""
        elapsed = (self._finished_s or time.monotonic()) - self._t0 if self._t0 else 0.0
        out = {**self.schedule.figures(), "elapsed_s": elapsed,
               "frames_per_s": self.schedule.sent / max(elapsed, 1e-9),
               "started_unix_s": self._started_unix_s, "finished_unix_s": self._finished_unix_s}
        return {**out, **self.source.figures()}

    def report(self) -> dict[str, Any]:
        """The run report: the node's counters and the stream's figures."""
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
