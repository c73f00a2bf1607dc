"""``gap-tracking launch``: start the node graph, run to the end, shut down cleanly.

The project's own launcher (there is no ``ros2 launch`` here). It writes one
parameter file (the config plus this run's settings), starts the nodes in
the processes of a deployment (``cell``, the default: the tracker in one,
the simulated camera and servo in another; ``single``; ``per-node``; or a
layout of your own), with its own ``ROS_DOMAIN_ID`` on localhost-only
discovery, optionally a recorder, then:

* prints the replay's progress lines;
* when the replay ends, lets the pipeline drain and stops the nodes
  downstream-last (SIGINT), the recorder last, so the bag is complete;
* on SIGINT/SIGTERM to the launcher, the same orderly shutdown;
* if any node dies, stops the rest and exits non-zero naming it and showing
  its last log lines;
* never leaves a process behind (SIGKILL after a grace period; if the
  launcher itself is killed, the kernel sends its nodes SIGINT);
* prints a summary: frames, drops, frame-to-command latency p50/p99, and the
  evaluation table when recording.
"""

from __future__ import annotations

import collections
import ctypes
import math
import os
import random
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import yaml

from gap_tracking import graph, topics
from gap_tracking.config import (SECTIONS, Config, ConfigPaths, load_config, merged_layers,
                                 resolve_beside)
from gap_tracking.errors import GapTrackingError
from gap_tracking.realtime import SCHED_ENV

# The node that writes each topic of the graph.
# The graph's nodes in start order: downstream first, so every reader is up before
# the frames come (stop_all stops them in the reverse order).
NODES = ["servo_sim", "offset_command", "gap_estimator", "gap_measurement", "camera_replay"]
MANAGED = ["gap_measurement", "gap_estimator", "offset_command"]  # lifecycle nodes, upstream first
# Deployment modes: the processes of a run, each a group of nodes.
DEPLOYMENTS = {
    "per-node": [[n] for n in NODES],
    # The tracker in one process, the simulated world (camera, axis) in another: in a
    # cell, the camera driver and the robot interface are processes of their own.
    "cell": [["servo_sim", "camera_replay"],
             ["gap_measurement", "gap_estimator", "offset_command"]],
    "single": [list(NODES)],
}


def _stop_with_parent() -> None:
    """In the child, before exec: SIGINT when the launcher dies, even by kill -9, so no
    node outlives it and the recorder still closes its bag (Linux prctl PR_SET_PDEATHSIG;
    elsewhere a no-op)."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGINT)
    except (OSError, AttributeError):
        pass


def deployment_groups(deployment: str) -> list[list[str]]:
    """The processes of a run: a named mode (``DEPLOYMENTS``) or a layout of your own,
    processes separated by commas and the nodes of one process by ``+``, e.g.
    ``servo_sim+camera_replay,gap_measurement+gap_estimator,offset_command``; every node
    exactly once."""
    if deployment in DEPLOYMENTS:
        return DEPLOYMENTS[deployment]
    groups = [[n.strip() for n in g.split("+")] for g in deployment.split(",")]
    named = [n for g in groups for n in g]
    if sorted(named) != sorted(NODES):
        raise GapTrackingError(
            f"--deployment {deployment!r}: one of {', '.join(DEPLOYMENTS)}, or a layout "
            f"naming each of {', '.join(NODES)} exactly once (processes split by ',', "
            "nodes of one process joined by '+')")
    return groups


def select_nodes(nodes: str | None) -> list[str]:
    """The nodes ``--nodes`` names (comma-separated; all for None), in NODES order."""
    if nodes is None:
        return list(NODES)
    picked = [n.strip() for n in nodes.split(",") if n.strip()]
    unknown = sorted(set(picked) - set(NODES))
    if unknown or not picked or len(set(picked)) != len(picked):
        raise GapTrackingError(f"--nodes {nodes!r}: a comma-separated list of distinct "
                               f"nodes from {', '.join(NODES)}")
    return [n for n in NODES if n in picked]


def check_namespace(namespace: str | None) -> str:
    """The namespace without slashes at its ends ('' for none); GapTrackingError if it is
    not a valid ROS 2 name."""
    ns = (namespace or "").strip("/")
    if ns and not NAMESPACE_RE.fullmatch(ns):
        raise GapTrackingError(f"--namespace {namespace!r}: letters, digits and '_' in "
                               "tokens separated by '/', none starting with a digit")
    return ns


DEFAULT_TIMEOUT_S = 600.0  # a whole graph's run; a part of a cell's graph runs until stopped
STOP_GRACE_S = 15.0  # > the nodes' own drain limit (common.DRAIN_MAX_S)
DRAIN_S = 0.5
RECORDER_DRAIN_S = 0.5
RECORDER_GRACE_S = 20.0
MAX_DOMAIN_ID = 101  # the ROS 2 domain ids whose DDS ports are valid on Linux
# On the wall clock (and with a live camera) the measurement skips a frame older than
# this when it takes it, so a tracker that is behind never works off a queue of old frames.
# The estimator's limit is twice that: a frame the measurement took is not thrown away
# after it was measured (in one process the measurement's output is as old as the frame
# plus the measuring); only a queue of the estimator's own is cut.
LIVE_MAX_FRAME_AGE_S = 0.01
LOCKSTEP_WATCHDOG_S = 2.0  # the command watchdog in lock-step: > the camera's lockstep_timeout_s
PR_SET_PDEATHSIG = 1  # linux/prctl.h
NAMESPACE_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*")
DISCOVERY = {"localhost": "LOCALHOST", "subnet": "SUBNET", "off": "OFF"}
RT_PRIORITY = 40  # --realtime: SCHED_FIFO priority of the critical path (world: one below)


@dataclass
class Child:
    """A started process and the tail of its output."""

    name: str
    proc: subprocess.Popen
    tail: collections.deque = field(default_factory=lambda: collections.deque(maxlen=40))
    transient: bool = False  # it ends on its own when done (the lifecycle manager)


def _nest(flat: dict[str, Any]) -> dict[str, Any]:
    tree: dict[str, Any] = {}
    for key, value in flat.items():
        node = tree
        parts = key.split(".")
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = value
    return tree


def node_params(cfg: Config, node: str, run: dict[str, Any]) -> dict[str, Any]:
    """The parameter values ``node`` gets in this run (flat dotted names): its config
    sections, then the run's own settings."""
    flat: dict[str, Any] = {}
    for attr, (where, prefix) in SECTIONS.items():
        if where == f"/{node}":
            flat.update({f"{prefix}.{k}": v for k, v in vars(getattr(cfg, attr)).items()})
    return {**flat, **run}


def write_params(config_path: ConfigPaths, extra: dict[str, dict[str, Any]], out: Path,
                 namespace: str = "") -> Path:
    """Merge the default config, the user's overlay and this run's settings into one file
    (node sections under ``namespace``, so they still match the nodes' full names)."""
    merged = merged_layers(config_path, extra)

    def full(node: str) -> str:
        return node if not namespace or node.startswith("/**") else f"/{namespace}{node}"
    doc = {full(node): {"ros__parameters": _nest(params)} for node, params in merged.items()}
    out.write_text(yaml.safe_dump(doc, sort_keys=False))
    return out


class Launcher:
    """Starts, watches and stops the graph of one run."""

    def __init__(self, args: Any) -> None:
        self.args = args
        self.children: list[Child] = []
        self.stop_requested = False
        self.failed: str | None = None
        self.nodes = select_nodes(args.nodes)
        # The annotated frame and markers on ROS topics: by default beside the cell's part
        # of the graph (RViz, foxglove_bridge), not beside a whole simulated graph (one
        # more reader of every frame: the benches' figures are without it).
        debug = getattr(args, "debug_image", None)
        self.debug_image = ("camera_replay" not in self.nodes) if debug is None else debug
        self.lifecycle_managed = "camera_replay" not in self.nodes
        self.namespace = check_namespace(args.namespace)
        whole = self.nodes == NODES
        # The whole graph is self-contained: a domain of its own, on this host only. A part
        # of a cell's graph joins the cell: its domain and discovery, as ROS 2 defaults them.
        if args.domain_id is not None:
            domain = args.domain_id
        elif whole:
            domain = random.randint(1, 100)
        else:
            domain = int(os.environ.get("ROS_DOMAIN_ID", "0") or 0)
        discovery = args.discovery or ("localhost" if whole else "subnet")
        self.env = dict(os.environ, ROS_DOMAIN_ID=str(domain),
                        ROS_AUTOMATIC_DISCOVERY_RANGE=DISCOVERY[discovery],
                        PYTHONUNBUFFERED="1")
        if args.static_peers:
            self.env["ROS_STATIC_PEERS"] = args.static_peers
        self.domain = domain
        self.discovery = discovery

    # ----------------------------------------------------------- process ops
    def start(self, name: str, module: str, params: Path, argv: Sequence[str] = (),
              transient: bool = False) -> Child:
        """Start ``python -m module ARGV --ros-args --params-file params`` on its
        scheduling class (``scheduling``)."""
        cmd = [sys.executable, "-m", module, *argv, "--ros-args", "--params-file",
               str(params)]
        if self.namespace:
            cmd += ["-r", f"__ns:=/{self.namespace}"]
        env = dict(self.env, **{SCHED_ENV: scheduling(name, self.args.realtime)})
        proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True, bufsize=1,
                                start_new_session=True, preexec_fn=_stop_with_parent)
        child = Child(name, proc, transient=transient)
        threading.Thread(target=self._pump, args=(child,), daemon=True).start()
        self.children.append(child)
        return child

    def _pump(self, child: Child) -> None:
        assert child.proc.stdout is not None
        for line in child.proc.stdout:
            line = line.rstrip()
            child.tail.append(line)
            shown = self.args.verbose or child.transient  # the lifecycle manager's one line
            if shown or ("progress " in line or "replay " in line
                         or "live view on" in line
                         or "latency" in line or "vibration mode" in line
                         or "stage time" in line or "tail causes" in line
                         or "older than max_frame_age_s" in line
                         or "error" in line.lower() or "warn" in line.lower()):
                print(f"[{child.name}] {line}", flush=True)
            if "did NOT keep real time" in line and self.args.deployment == "per-node":
                print("launch: one process per node did not keep real time here; "
                      "--deployment cell runs measurement, estimator and command in one "
                      "process", flush=True)

    def stop(self, child: Child, grace_s: float = STOP_GRACE_S) -> None:
        """SIGINT, then SIGKILL after a grace period."""
        if child.proc.poll() is None:
            try:
                os.killpg(child.proc.pid, signal.SIGINT)
            except ProcessLookupError:
                return
            try:
                child.proc.wait(grace_s)
            except subprocess.TimeoutExpired:
                os.killpg(child.proc.pid, signal.SIGKILL)
                child.proc.wait()

    def stop_all(self) -> None:
        """Upstream first (the camera), the recorder last."""
        def upstream_first(c: Child) -> tuple[bool, int]:
            nodes = [n for n in c.name.split("+") if n in NODES]
            return c.name == "recorder", -max(map(NODES.index, nodes), default=len(NODES))
        order = sorted(self.children, key=upstream_first)
        for child in order:
            if child.name == "recorder":
                time.sleep(RECORDER_DRAIN_S)  # messages still in flight reach the bag
                self.stop(child, RECORDER_GRACE_S)  # it records what is queued, then closes
            else:
                self.stop(child)

    # ------------------------------------------------------------------ run
    def run(self) -> int:
        """Run the graph; the exit code of the run."""
        a = self.args
        with tempfile.TemporaryDirectory(prefix="gap_tracking_launch_") as tmp:
            params = write_params(a.config, self._run_params(), Path(tmp) / "params.yaml",
                                  self.namespace)
            previous = {s: signal.signal(s, self._on_signal) for s in (signal.SIGINT,
                                                                       signal.SIGTERM)}
            try:
                if a.record:
                    self.start("recorder", "gap_tracking.nodes.recorder", params)
                if a.view is not None:
                    self.start("live_view", "gap_tracking.nodes.live_view", params)
                if self.debug_image:
                    self.start("debug_image", "gap_tracking.nodes.debug_image", params)
                camera = None
                for group in deployment_groups(a.deployment):
                    group = [n for n in group if n in self.nodes]
                    if not group:
                        continue
                    name = "+".join(group)
                    if len(group) == 1:
                        child = self.start(name, f"gap_tracking.nodes.{name}", params)
                    else:
                        child = self.start(name, "gap_tracking.nodes.group", params, group)
                    if "camera_replay" in group:
                        camera = child
                managed = [n for n in MANAGED if n in self.nodes]
                if self.lifecycle_managed and managed:  # as a cell's lifecycle manager would
                    self.start("lifecycle_manager", "gap_tracking.nodes.lifecycle_manager",
                               params, managed, transient=True)
                where = f" in namespace /{self.namespace}" if self.namespace else ""
                print(f"launch: {len(self.children)} processes on ROS_DOMAIN_ID={self.domain}"
                      f" ({self.discovery} discovery){where}", flush=True)
                if camera is None:
                    print(f"launch: {', '.join(self.nodes)} running until SIGINT / SIGTERM",
                          flush=True)
                code = self._watch(camera)
            finally:
                self.stop_all()
                for s, h in previous.items():
                    signal.signal(s, h)
        if self.failed:
            what = "node" if "+" not in self.failed else "process of nodes"
            print(f"launch: {what} {self.failed} died; its last lines:", file=sys.stderr)
            for child in self.children:
                if child.name == self.failed:
                    for line in list(child.tail)[-15:]:
                        print(f"  {line}", file=sys.stderr)
            return 1
        if a.record and code == 0:
            from gap_tracking.evaluation import run_summary
            print(run_summary(Path(a.record)), flush=True)
        return code

    def _on_signal(self, signum: int, frame: object) -> None:
        self.stop_requested = True

    def _watch(self, camera: Child | None) -> int:
        """Until the replay ends (0), a node dies (1), a signal (130; 0 for a part of a
        cell's graph, whose normal end it is) or the timeout (1)."""
        timeout = self.args.timeout if self.args.timeout is not None else \
            (DEFAULT_TIMEOUT_S if camera is not None else math.inf)
        deadline = time.monotonic() + timeout
        while True:
            time.sleep(0.05)
            if self.stop_requested:
                print("launch: interrupted, shutting the graph down", flush=True)
                return 130 if camera is not None else 0
            for child in self.children:
                rc = child.proc.poll()
                if rc is None or child is camera or (child.transient and rc == 0):
                    continue
                self.failed = child.name
                return 1
            if camera is None:
                if time.monotonic() > deadline:
                    print(f"launch: timeout after {timeout:.0f} s", file=sys.stderr)
                    return 1
                continue
            rc = camera.proc.poll()
            if rc is not None:
                if rc != 0:
                    self.failed = camera.name
                    return 1
                time.sleep(DRAIN_S)  # let the last frames pass through
                return 0
            if time.monotonic() > deadline:
                print(f"launch: timeout after {timeout:.0f} s", file=sys.stderr)
                self.failed = camera.name
                return 1

    def _run_params(self) -> dict[str, dict[str, Any]]:
        a = self.args
        cam: dict[str, Any] = {"rate": float(a.rate), "lockstep": bool(a.lockstep),
                               "loop_count": int(a.loop)}
        if a.bag is not None:
            cam["bag"] = str(Path(a.bag).resolve())
            cam["mode"] = "replay"
        if a.scenario is not None:
            cam["scenario"] = a.scenario
            cam["mode"] = "closed_loop"
        if a.mode is not None:
            cam["mode"] = a.mode.replace("-", "_")
        elif "camera_replay" not in self.nodes:
            cam["mode"] = "closed_loop"  # a real camera rides on the head
        closed = cam.get("mode") == "closed_loop"
        cfg = load_config(a.config)
        # The command steers by the gap's path-frame position. Closed loop: the
        # estimator filters at the head position of each frame's stamp; without
        # lock-step the simulated axis runs on the system clock, the clock of the
        # frames. Open-loop replay: the head's motion does not change the recorded
        # frames, so the head is held at 0 (path position = estimate), as offline.
        # The PF / KF estimates only where they are evaluated: lock-step regression runs,
        # or on request (each costs a message a frame on the critical path).
        filters = bool(a.lockstep or a.filter_topics)
        # The command node is a managed one; this launcher has it activate itself.
        # The managed nodes activate themselves (autostart), except beside a cell's graph
        # (--nodes without the replay): there the launcher's lifecycle manager brings them
        # up through their lifecycle services, as the cell's own would.
        autostart = {"autostart": not self.lifecycle_managed}
        command: dict[str, Any] = {"command.source": "path", **autostart}
        if a.lockstep:
            # Lock-step keeps frames, axis and commands in frame time, and the camera waits
            # up to lockstep_timeout_s for each estimate: a pause on the wall clock (a busy
            # machine) is no fault there, and a watchdog stop would make the run depend on it.
            command["command.watchdog_s"] = max(cfg.command.watchdog_s, LOCKSTEP_WATCHDOG_S)
        if closed:  # the simulated axis obeys one command; the other is not sent
            command["command.publish_twist"] = cfg.servo.input == "twist"
            command["command.publish_offset"] = cfg.servo.input == "offset"
        max_age_s = LIVE_MAX_FRAME_AGE_S if closed and not a.lockstep else 0.0
        estimator: dict[str, Any] = {"use_head_position": closed, "publish_filters": filters,
                                     "max_frame_age_s": 2 * max_age_s, **autostart}
        if a.no_bp:
            estimator["compensator.enabled"] = False
        elif a.weights is not None:
            estimator["compensator.weights"] = str(Path(a.weights).resolve())
            estimator["compensator.fallback_to_pf"] = False
        else:  # the node has no config file to look beside: the path the config means
            estimator["compensator.weights"] = str(resolve_beside(cfg, cfg.compensator.weights))
        # The replay's frames reach the measurement (and the recorder) losslessly when this
        # launcher runs it, or in lock-step; a cell's own camera driver is met with the
        # sensor-data profile, whatever its reliability.
        lossless = "camera_replay" in self.nodes or a.lockstep
        image_qos = {"camera_qos": "reliable" if lossless else "sensor_data"}
        out: dict[str, dict[str, Any]] = {
            "/camera_replay": cam,
            "/gap_measurement": {"max_frame_age_s": max_age_s, **image_qos, **autostart},
            "/gap_estimator": estimator,
            "/offset_command": command,
            "/servo_sim": {"servo.clock": "system" if closed and not a.lockstep else "stamps"}}
        # Who reads and who writes what in this run: the graph's table, evaluated on the
        # parameter values each node gets (config sections, then this run's settings).
        # What nobody sends is silent, in the whole graph (a part of a cell's graph still
        # records what the other part sends); readiness is among the nodes started here.
        cam.setdefault("mode", "replay")
        modes = {n: node_params(cfg, n, out.get(f"/{n}", {})) for n in NODES}
        silent = set(topics.TYPES) - set(graph.writers(modes))
        here = {n: modes[n] for n in self.nodes}
        readers, writers = graph.readers(here), graph.writers(here)
        if a.record:
            from gap_tracking.nodes.recorder import DEFAULT_TOPICS
            wanted = [t for t in DEFAULT_TOPICS if t not in silent and
                      (closed or t not in (topics.HEAD_POSITION, topics.PATH_POSITION))]
            out["/recorder"] = {"output": str(Path(a.record).resolve()), "topics": wanted,
                                **image_qos}
            for t in wanted:
                readers.setdefault(t, []).append("recorder")
        # The views measure the frame they show again: with the measurement node's own
        # section (a calibrated camera's keyhole level, ...), so the overlay is its result.
        measuring = {k: v for k, v in modes["gap_measurement"].items()
                     if k.startswith("measurement.")}
        if a.view is not None:
            host, port = parse_view(a.view)
            out["/live_view"] = {"host": host, "port": port, **measuring,
                                 "mcap": str(Path(a.view_mcap).resolve()) if a.view_mcap else ""}
        if self.debug_image:
            out["/debug_image"] = dict(measuring)
        external = collections.Counter()
        for item in a.wait_for:  # e.g. a robot cell's subscribers
            topic, n = parse_wait_for(item)
            external[topic] += n
        # Before the first frame every writer must have matched all its readers and
        # every reader its writer, in DDS (common.Readiness): no frame, estimate or
        # command is lost to discovery.
        if a.view is not None:
            readers.setdefault(topics.IMAGE, []).append("live_view")
        for topic in set(readers) | set(external):
            writer = writers.get(topic)
            if writer is None:
                continue
            n = len(readers.get(topic, [])) + external[topic]
            out.setdefault(f"/{writer}", {}).setdefault("expect_readers", []).append(
                f"{topic}:{n}")
            for reader in readers.get(topic, []):
                if reader == "live_view":  # it says it is ready once it sees the camera
                    continue
                out.setdefault(f"/{reader}", {}).setdefault("expect_writers", []).append(
                    f"{topic}:1")
        cam["wait_ready"] = sorted({name.strip("/") for name, p in out.items()
                                    if name != "/camera_replay" and
                                    ("expect_readers" in p or "expect_writers" in p)}
                                   | ({"live_view"} if a.view is not None else set()))
        cam["wait_topics"] = [f"{topics.IMAGE}:{len(readers.get(topics.IMAGE, []))}"]
        if getattr(a, "use_sim_time", False):
            # Bag time for the whole graph: the replay is the clock (/clock at each frame's
            # stamp, before the frame); every other node reads it (use_sim_time).
            cam["publish_clock"] = True
            views = [n for n, on in (("recorder", a.record), ("live_view", a.view is not None),
                                     ("debug_image", self.debug_image)) if on]
            for node in [n for n in NODES if n != "camera_replay"] + views:
                out.setdefault(f"/{node}", {})["use_sim_time"] = True
        return out


def scheduling(process: str, realtime: bool) -> str:
    """The scheduling class of one of the run's processes (``common.apply_scheduling``).

    The recorder and the live view always run at nice 19: the recorder has deep
    reliable queues and catches up, the view shows the newest frame only, while the
    loop has no time to give. With ``--realtime`` the processes of the
    critical path (measurement, estimator, command; all five nodes in the one-process
    mode) run SCHED_FIFO with their memory locked; the camera replay and the servo
    simulation, the world around the tracker, run SCHED_FIFO one step below, so the
    recorder and everything else on the machine come after them.
    """
    if process in ("recorder", "live_view", "debug_image", "lifecycle_manager"):  # never critical
        return "nice:19"
    if not realtime:
        return ""
    world = set(process.split("+")) <= {"camera_replay", "servo_sim"}  # the simulated world
    return f"fifo:{RT_PRIORITY - 1 if world else RT_PRIORITY}"


def parse_view(item: str) -> tuple[str, int]:
    """'[HOST:]PORT' of --view; GapTrackingError if malformed."""
    host, _, port = item.rpartition(":")
    if not port.isdigit() or not 0 <= int(port) <= 65535:
        raise GapTrackingError(f"--view {item!r}: [HOST:]PORT, e.g. 8765 or 0.0.0.0:8765")
    return host or "127.0.0.1", int(port)


def parse_wait_for(item: str) -> tuple[str, int]:
    """'TOPIC:N' (or 'TOPIC', N = 1) of --wait-for; GapTrackingError if malformed."""
    topic, sep, count = item.rpartition(":")
    if not sep:
        topic, count = item, "1"
    if not topic.startswith("/") or not count.isdigit() or int(count) < 1:
        raise GapTrackingError(f"--wait-for {item!r}: expected /topic:N with N >= 1")
    return topic, int(count)


def launch_main(args: Any) -> int:
    """Check the arguments, then run the graph."""
    for item in args.wait_for:
        parse_wait_for(item)
    nodes = select_nodes(args.nodes)
    check_namespace(args.namespace)
    if "camera_replay" not in nodes:
        if args.bag is not None or args.scenario is not None or args.lockstep:
            raise GapTrackingError("--bag, --scenario and --lockstep need camera_replay "
                                   "in --nodes")
    elif (args.bag is None) == (args.scenario is None):
        raise GapTrackingError("give exactly one of --bag BAG or --scenario NAME")
    if args.bag is not None:
        from gap_tracking.bagio import BagReader
        with BagReader(args.bag) as bag:
            bag.require(topics.IMAGE, topics.IMAGE_TYPE)
    if args.scenario is not None:
        from gap_tracking.camera.scenarios import get_scenario
        get_scenario(args.scenario)
    if args.record is not None and Path(args.record).exists():
        raise GapTrackingError(f"{args.record}: output bag already exists")
    if not args.rate >= 0:
        raise GapTrackingError(f"--rate must be >= 0, got {args.rate}")
    if args.loop < 1:
        raise GapTrackingError(f"--loop must be >= 1, got {args.loop}")
    if args.view_mcap is not None:
        if args.view is None:
            args.view = "8765"
        if Path(args.view_mcap).suffix.lower() != ".mcap" or Path(args.view_mcap).exists():
            raise GapTrackingError(f"--view-mcap {args.view_mcap}: a new .mcap file")
    if args.view is not None:
        parse_view(args.view)
    if args.weights is not None:
        if args.no_bp:
            raise GapTrackingError("give --weights or --no-bp, not both")
        from gap_tracking.estimation.compensator import BpCompensator
        BpCompensator.load(args.weights)  # refuse bad weights before starting anything
    if args.domain_id is not None and not 0 <= args.domain_id <= MAX_DOMAIN_ID:
        raise GapTrackingError(f"--domain-id must be 0-{MAX_DOMAIN_ID} (ROS 2 on Linux), "
                               f"got {args.domain_id}")
    if args.timeout is not None and not args.timeout > 0:
        raise GapTrackingError(f"--timeout must be > 0 s, got {args.timeout}")
    if args.scenario is not None and not args.lockstep and args.rate != 1.0 and \
            (args.mode or "closed-loop") == "closed-loop":
        raise GapTrackingError(f"--rate {args.rate:g}: the closed loop on the wall clock runs "
                               "at rate 1; add --lockstep for another rate")
    deployment_groups(args.deployment)
    load_config(args.config)  # refuse a bad config before starting anything
    print(realtime_line(args), flush=True)
    return Launcher(args).run()


def realtime_line(args: Any) -> str:
    """Settle ``args.realtime`` (None: off) and say how the run is scheduled, one line:
    with ``--realtime``, whether this process may use SCHED_FIFO; without, whether it
    could."""
    from gap_tracking.realtime import realtime_refused
    refused = realtime_refused(RT_PRIORITY)
    asked = bool(args.realtime)
    args.realtime = asked
    if not asked:
        could = "not allowed here" if refused else "allowed here"
        return f"launch: normal scheduling (--realtime: SCHED_FIFO {RT_PRIORITY}, {could})"
    if refused:
        return f"launch: --realtime asked, but {refused}; the nodes say what they could apply"
    return f"launch: real-time scheduling (SCHED_FIFO {RT_PRIORITY}, memory locked)"
