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

When each frame goes out is decided by ``camera.schedule.ReplaySchedule``
(ROS-free, unit-tested); this node holds the publishers, timers and sources.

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

import math
import time
from typing import Any, Iterator

import numpy as np
from geometry_msgs.msg import PointStamped, PoseWithCovarianceStamped
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Image, TimeReference
from std_msgs.msg import Header
from std_srvs.srv import SetBool, Trigger

from gap_tracking import topics, wire
from gap_tracking.bagio import BagReader
from gap_tracking.camera.renderer import IrCameraRenderer
from gap_tracking.camera.replay import paired_messages
from gap_tracking.camera.scenarios import get_scenario
from gap_tracking.camera.schedule import BUFFER_FRAMES, ReplaySchedule, replay_line
from gap_tracking.camera.synth import frame_stamp_ns
from gap_tracking.config import CameraGeometry, FrameIds, RendererParams
from gap_tracking.errors import ConfigError, GapTrackingError
from gap_tracking.evaluation import CLOSED_LOOP_SETTLE_S, closed_loop_figures
from gap_tracking.nodes.common.diagnostics import Diagnostics
from gap_tracking.nodes.common.head import HeadFeed
from gap_tracking.nodes.common.local_bus import LocalBus
from gap_tracking.nodes.common.params import declare_read_only, declare_section
from gap_tracking.nodes.common.process import GapTrackingNode, run_nodes
from gap_tracking.nodes.common.qos import CAMERA_QOS, END_QOS, STATE_QOS, STREAM_QOS
from gap_tracking.nodes.common.readiness import Readiness, topic_counts
from gap_tracking.units import MM, NS


SETTLE_S = 0.2  # after everything is matched, before the first frame
WALL_TICK_LEAD_NS = 100_000  # on the wall clock, a frame's exposure precedes its tick by this
HEAD_WAIT_NS = 20_000_000  # a frame waits this long at most for the head position at its stamp
HEAD_FRESH_NS = 2_000_000  # ... unless the newest head position is at most this much older
LATE_NS = 2 * HEAD_FRESH_NS  # a frame sent later than this after its exposure is late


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


class CameraReplayNode(GapTrackingNode, Node):
    """Feeds frames into the graph: publishers, timers and callbacks around a
    ``ReplaySchedule``, which decides when each frame goes out."""

    _finished_s = 0.0  # when the stream ended (monotonic s)
    _started_unix_s = _finished_unix_s = 0.0  # ... and when it started and ended (Unix s)

    def __init__(self, bus: LocalBus | None = None) -> None:
        super().__init__("camera_replay")
        self.camera = declare_section(self, "camera", CameraGeometry)
        self.seam_frame = declare_section(self, "frames", FrameIds).seam  # the truth's
        self.renderer_params = declare_section(self, "renderer", RendererParams)
        p = {name: declare_read_only(self, name, default, doc).value
             for name, (default, doc) in PARAMETERS.items()}
        self.bag, self.mode, self.scenario_name = p["bag"], p["mode"], p["scenario"]
        self.seed, self.lockstep, self.loop_count = p["seed"], p["lockstep"], p["loop_count"]
        rate, lockstep_timeout_s = float(p["rate"]), float(p["lockstep_timeout_s"])
        self.start_offset_s = float(p["start_offset_s"])
        self.publish_clock = p["publish_clock"]
        self.wait_topics = topic_counts(p["wait_topics"])
        self.wait_timeout_s = float(p["wait_timeout_s"])
        self.exit_when_done = p["exit_when_done"]
        self.preload_mb = float(p["preload_mb"])
        buffer_frames = p["buffer_frames"]
        self.wait_ready = [n for n in p["wait_ready"] if n]
        self._ready_nodes: set[str] = set()
        if self.mode not in ("replay", "closed_loop"):
            raise ConfigError(f"mode must be replay or closed_loop, got {self.mode!r}")
        if self.mode == "replay" and not self.bag:
            raise ConfigError("replay mode needs the parameter bag (a rosbag2 folder)")
        if self.mode == "closed_loop":
            get_scenario(self.scenario_name)
        # Closed loop without lock-step: the simulated world runs on the system clock.
        self.wall_clock = self.mode == "closed_loop" and not self.lockstep
        if self.wall_clock and rate != 1.0:
            raise ConfigError(f"closed loop on the wall clock runs at rate 1 (got {rate}); "
                              "use lockstep for any other rate")
        if rate < 0 or self.loop_count < 1 or not math.isfinite(rate):
            raise ConfigError(f"rate must be >= 0 and loop_count >= 1 (got {rate}, "
                              f"{self.loop_count})")
        if buffer_frames < 1:
            raise ConfigError(f"buffer_frames must be >= 1, got {buffer_frames}")
        self.schedule = ReplaySchedule(
            self._period_ns, rate=rate, lockstep=self.lockstep, wall_clock=self.wall_clock,
            closed_loop=self.mode == "closed_loop",
            lockstep_timeout_ns=int(lockstep_timeout_s * NS), buffer_frames=buffer_frames,
            head_fresh_ns=HEAD_FRESH_NS, head_wait_ns=HEAD_WAIT_NS, late_ns=LATE_NS)
        if self.mode == "replay":
            BagReader(self.bag).close()  # fail now, naming the problem, not mid-run
        else:
            self._prepare_closed_loop()

        self.diag = Diagnostics(self, "frame source", self.camera.hardware_id)
        self.ready = Readiness(self, "camera_replay",
                               {"mode": self.mode, "lockstep": self.lockstep}, bus)
        self.bus = self.ready.bus  # the frame's time for the nodes of this process
        self.pub_image = self.ready.publisher(Image, topics.IMAGE, CAMERA_QOS)
        self.pub_truth = self.ready.publisher(PointStamped, topics.GROUND_TRUTH, STREAM_QOS)
        self.pub_sent = self.ready.publisher(TimeReference, topics.FRAME_SENT, STREAM_QOS)
        self.pub_clock = self.create_publisher(Clock, topics.CLOCK, 10) \
            if self.publish_clock else None
        self.head = HeadFeed(self.diag)
        self._truths: list[float] = []  # closed loop: the true deviation at every exposure (mm)
        self._last_stamp = 0
        self._frames: Iterator[int] | None = None  # each step publishes a frame: its stamp
        self._lap_ns = 0  # a loop's length: the shift of each further loop's stamps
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
        self.create_subscription(Header, topics.relative(topics.GRAPH_READY), self.on_ready, 10)
        self.pub_end = self.create_publisher(Header, topics.relative(topics.END_OF_STREAM),
                                             END_QOS)
        self.create_service(SetBool, "~/pause", self.on_pause)
        self.create_service(Trigger, "~/step", self.on_step)
        # Everything runs in executor callbacks (no thread): a start-up timer waits for
        # the graph, then a frame-period timer paces the replay, or each estimate's
        # arrival releases the next frame (lock-step).
        self._deadline = time.monotonic() + self.wait_timeout_s
        self._startup = self.create_timer(0.05, self.on_startup)
        self._ticker = None
        self._progress = None

    # ----------------------------------------------------------- callbacks
    def on_startup(self) -> None:
        """Wait until the graph is matched (wait_topics, wait_ready, own writers), then start."""
        def subscribers(t: str) -> int:  # in the ROS graph, or served in this process
            return self.count_subscribers(topics.relative(t)) + self.ready.local_readers.get(t, 0)
        missing = [f"{t} subscribers ({subscribers(t)}/{n})"
                   for t, n in self.wait_topics.items() if subscribers(t) < n]
        missing += self.ready.missing()
        missing += [f"{name} not ready" for name in self.wait_ready
                    if name not in self._ready_nodes]
        if missing and time.monotonic() < self._deadline:
            return
        self._startup.cancel()
        if missing:
            self.get_logger().error(f"graph never matched: {', '.join(missing)}")
            self._finish(1)
            return
        self._startup = self.create_timer(SETTLE_S, self._begin)

    def on_ready(self, msg: Header) -> None:
        """A node says its DDS endpoints are matched (common.readiness.Readiness)."""
        self._ready_nodes.add(msg.frame_id)

    def _begin(self) -> None:
        self._startup.cancel()
        try:
            self._total = self._count()
            if self.mode == "closed_loop":
                self._frames = self._closed_loop_frames()
            else:
                self._frames = self._publish_bag_frames()
                next(self._frames)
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
        really was: the history then extrapolates over at most HEAD_FRESH_NS, 0.5 a t^2,
        10 um at the command's 5000 mm/s^2; a frame waits at most HEAD_WAIT_NS for it)."""
        if self._frames is None:
            return
        due = self.schedule.wall_clock_due(time.time_ns())
        for _ in range(due.drop):
            if not self._drop():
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
        if self._truths:
            cl = closed_loop_figures(np.array(self._truths),
                                     np.arange(len(self._truths)) * self.camera.period_s)
            out.update(beam_on_gap=float(cl["beam_on_gap_fraction"]),
                       max_abs_deviation_mm=float(cl["max_abs_deviation_mm"]))
        return out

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

    # ------------------------------------------------------------- sources
    def _preload(self, bag: BagReader) -> list[tuple[int, bytes, bytes | None]] | None:
        """The bag's frames in memory when it is at most ``preload_mb`` (no frame then
        waits for the disk or the MCAP decoder), else None: read as it plays."""
        if bag.size_bytes > self.preload_mb * 1e6:
            self.get_logger().info(f"bag larger than preload_mb ({self.preload_mb:g} MB): "
                                   "read as it plays")
            return None
        t0 = time.monotonic()
        frames = list(self._bag_pass(bag))
        self.get_logger().info(f"{len(frames)} frames read into memory in "
                               f"{time.monotonic() - t0:.1f} s")
        return frames

    def _laps(self, bag: BagReader, frames: list[tuple[int, bytes, bytes | None]] | None
              ) -> Iterator[tuple[int, bytes, bytes | None]]:
        """(stamp, image CDR, truth CDR or None), loop_count times, from start_offset_s;
        each further loop's stamps shifted by the loop's length, so they keep increasing."""
        for lap in range(self.loop_count):
            first = None
            for ps, raw, truth in frames if frames is not None else self._bag_pass(bag):
                first = ps if first is None else first
                if ps - first < self.start_offset_s * NS:
                    continue
                if lap == 0:
                    yield ps, raw, truth
                    continue
                s = ps + lap * self._lap_ns
                yield s, wire.with_stamp(raw, s), wire.with_stamp(truth, s) if truth else None
            if lap == 0:
                self._lap_ns = (ps - first + self._period_ns) if first is not None else 0

    @staticmethod
    def _bag_pass(bag: BagReader) -> Iterator[tuple[int, bytes, bytes | None]]:
        """One pass over the bag: (stamp, image CDR, its ground truth's CDR or None)."""
        for stamp, image, truth in paired_messages(bag):
            yield stamp, image.raw, truth.raw if truth is not None else None

    @property
    def _period_ns(self) -> int:
        return int(round(NS / self.camera.frame_rate_hz))

    def _count(self) -> int:
        if self.mode == "closed_loop":
            return get_scenario(self.scenario_name).n_frames
        with BagReader(self.bag) as bag:
            return bag.count(topics.IMAGE) * self.loop_count

    def _sent(self, stamp: int, sent_ns: int, due_ns: int | None) -> None:
        """After a frame due at due_ns (None: no due time) went out at sent_ns: the
        schedule told, the send-time probe, the count."""
        self.schedule.sent_frame(stamp, time.monotonic_ns(), sent_ns, due_ns)
        if not self.wall_clock:  # on the wall clock the stamp is the exposure time itself
            self.pub_sent.publish(wire.time_reference(stamp, self.camera.frame_id,
                                                      sent_ns, "camera_replay"))
        self.diag.count("frames")

    def _tick_clock(self, stamp: int) -> None:
        """With ``publish_clock``: /clock at the frame's stamp, before the frame goes out,
        so a node on ``use_sim_time`` takes each frame at or after its own time."""
        if self.pub_clock is not None:
            c = Clock()
            c.clock.sec, c.clock.nanosec = stamp // NS, stamp % NS
            self.pub_clock.publish(c)
            self.bus.tick_clock(stamp)  # the nodes of this process hear the frame at once

    def _publish_bag_frames(self) -> Iterator[int]:
        """The first step opens the bag (and reads it into memory): -1; each further one
        publishes a frame (image, probe, truth) and gives its stamp."""
        with BagReader(self.bag) as bag:
            bag.require(topics.IMAGE, topics.IMAGE_TYPE)
            frames = self._preload(bag)
            yield -1
            for stamp, raw, truth in self._laps(bag, frames):
                due = self.schedule.due_ns()
                self._tick_clock(stamp)
                sent = time.time_ns()  # the probe's time: before the image (and, in this
                self.pub_image.publish(raw)  # process, the tracking of it) goes out
                self._sent(stamp, sent, due)
                if truth is not None:
                    self.pub_truth.publish(truth)
                yield stamp

    def _prepare_closed_loop(self) -> None:
        """Everything the closed loop needs before the first frame: the scenario, the
        seam and robot error series, a renderer whose pixel kernels are compiled and warm."""
        scenario = get_scenario(self.scenario_name)
        seed = scenario.seed if self.seed < 0 else self.seed
        warm = IrCameraRenderer(self.camera, self.renderer_params, seed)
        for _ in range(20):
            draws, base = warm.prepare()
            warm.finish_background(draws, base, 0.0)
        renderer = IrCameraRenderer(self.camera, self.renderer_params, seed)
        # What does not depend on the head is rendered now, before the first frame:
        # per frame only the rows the ridge and the keyhole reach remain.
        t0 = time.monotonic()
        rate = self.camera.frame_rate_hz
        ahead = [renderer.prepare(scenario.occlusion_at(k), scenario.weld_at(k, rate))
                 for k in range(scenario.n_frames)]
        self.get_logger().info(f"closed loop: {len(ahead)} frame backgrounds rendered ahead "
                               f"in {time.monotonic() - t0:.1f} s")
        self._world = (scenario, renderer, ahead, scenario.seam_mm(rate),
                       scenario.robot_error_mm(rate, seed))

    def _truth_at(self, k: int, stamp: int) -> float:
        """Closed loop: the true deviation (mm) at frame k's exposure: seam - head - robot."""
        _, _, _, seam, robot = self._world
        return float(seam[k] - self.head.at(stamp, 0.0) - robot[k])

    def _drop(self) -> bool:
        """Wall clock: the camera's buffer lost the next frame; the beam's deviation at its
        exposure still counts (beam on gap is over every exposure). False: none was left."""
        k = self.schedule.handled
        if k >= len(self._world[2]):
            return False
        self._truths.append(self._truth_at(k, self.schedule.dropped_frame()))
        self._world[2][k] = None
        self.diag.count("dropped_frames")
        return True

    def _closed_loop_frames(self) -> Iterator[int]:
        scenario, renderer, ahead, _, _ = self._world
        rate = self.camera.frame_rate_hz
        cam = self.camera
        while (k := self.schedule.handled) < scenario.n_frames:
            due = self.schedule.due_ns()
            stamp = due if due is not None and self.wall_clock else frame_stamp_ns(k, rate)
            truth = self._truth_at(k, stamp)
            draws, base = ahead[k]
            ahead[k] = None  # type: ignore[call-overload]  # free it as it is used
            frame = renderer.finish_background(draws, base, truth)
            self._tick_clock(stamp)
            sent = time.time_ns()
            self.pub_image.publish(wire.image(stamp, cam.frame_id, "mono8", frame))
            self._truths.append(truth)
            self._sent(stamp, sent, due)
            self.pub_truth.publish(wire.point_stamped(stamp, self.seam_frame, truth * MM))
            yield stamp


def main(args: list[str] | None = None) -> int:
    """Run the node; exits when the replay is done."""
    return run_nodes([CameraReplayNode], args)


if __name__ == "__main__":
    raise SystemExit(main())
