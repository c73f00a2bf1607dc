"""``gap-tracking launch``: start the node graph, run to the end, shut down cleanly.

The project's own launcher (there is no ``ros2 launch`` here). It writes one
parameter file (the config plus this run's settings), starts the nodes in
the processes of a deployment (``cell``, the default: the tracker in one,
the simulated camera and servo in another; ``single``; ``per-node``; or a
layout of your own), with its own ``ROS_DOMAIN_ID`` on localhost-only
discovery, optionally a recorder, then:

* prints the frame source's progress lines;
* when its stream ends, lets the pipeline drain and stops the nodes
  downstream-last (SIGINT), the recorder last, so the bag is complete;
* on SIGINT/SIGTERM to the launcher, the same orderly shutdown;
* if any node dies, stops the rest and exits non-zero naming it and showing
  its last log lines;
* never leaves a process behind (SIGKILL after a grace period; if the
  launcher itself is killed, the kernel sends its nodes SIGINT);
* prints a summary: frames, drops, frame-to-command latency p50/p99, and the
  evaluation table when recording.

What it starts, and with which parameters, is decided beforehand and without starting
anything by ``gap_tracking.run_plan`` (``RunSpec`` in, ``RunPlan`` out); this module
carries the plan out.
"""

from __future__ import annotations

import collections
import ctypes
import json
import math
import os
import random
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from gap_tracking import topics
from gap_tracking.config import ConfigPaths, load_config, merged_layers
from gap_tracking.errors import GapTrackingError
from gap_tracking.realtime import SCHED_ENV, realtime_by_default, realtime_line
from gap_tracking.run_plan import REPORT_ENV, ProcessPlan, RunPlan, plan
from gap_tracking.run_spec import (NODES, RunSpec, check_namespace, deployment_groups,
                                   nodes_and_source, parse_view, parse_wait_for)

DEFAULT_TIMEOUT_S = 600.0  # a whole graph's run; a part of a cell's graph runs until stopped
STOP_GRACE_S = 15.0  # > the nodes' own drain limit (common.process.DRAIN_MAX_S)
END_S = 0.5  # from the frame source's exit to the stop of the rest
RECORDER_GRACE_S = 20.0
MAX_DOMAIN_ID = 101  # the ROS 2 domain ids whose DDS ports are valid on Linux
PR_SET_PDEATHSIG = 1  # linux/prctl.h
DISCOVERY = {"localhost": "LOCALHOST", "subnet": "SUBNET", "off": "OFF"}


def _stop_with_parent() -> None:
    """In the child, before exec: SIGINT when the launcher dies, even by kill -9, so no
    node outlives it and the recorder still closes its bag (Linux prctl PR_SET_PDEATHSIG;
    elsewhere a no-op)."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGINT)
    except (OSError, AttributeError):
        pass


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
    """Starts, watches and stops the processes of one run (``RunPlan``)."""

    def __init__(self, spec: RunSpec) -> None:
        self.spec = spec
        self.children: list[Child] = []
        self.stop_requested = False
        self.failed: str | None = None
        # The whole graph is self-contained: a domain of its own, on this host only. A part
        # of a cell's graph joins the cell: its domain and discovery, as ROS 2 defaults them.
        if spec.domain_id is not None:
            domain = spec.domain_id
        elif spec.whole:
            domain = random.randint(1, 100)
        else:
            domain = int(os.environ.get("ROS_DOMAIN_ID", "0") or 0)
        discovery = spec.discovery or ("localhost" if spec.whole else "subnet")
        self.env = dict(os.environ, ROS_DOMAIN_ID=str(domain),
                        ROS_AUTOMATIC_DISCOVERY_RANGE=DISCOVERY[discovery],
                        PYTHONUNBUFFERED="1")
        if spec.static_peers:
            self.env["ROS_STATIC_PEERS"] = spec.static_peers
        self.domain = domain
        self.discovery = discovery

    # ----------------------------------------------------------- process ops
    def start(self, process: ProcessPlan, params: Path) -> Child:
        """Start ``python -m module ARGV --ros-args --params-file params`` on its
        scheduling class."""
        cmd = [sys.executable, "-m", process.module, *process.argv, "--ros-args",
               "--params-file", str(params)]
        if self.spec.namespace:
            cmd += ["-r", f"__ns:=/{self.spec.namespace}"]
        env = dict(self.env, **{SCHED_ENV: process.scheduling})
        proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True, bufsize=1,
                                start_new_session=True, preexec_fn=_stop_with_parent)
        child = Child(process.name, proc, transient=process.transient)
        threading.Thread(target=self._pump, args=(child,), daemon=True).start()
        self.children.append(child)
        return child

    def _pump(self, child: Child) -> None:
        assert child.proc.stdout is not None
        for line in child.proc.stdout:
            line = line.rstrip()
            child.tail.append(line)
            shown = self.spec.verbose or child.transient  # the lifecycle manager's one line
            if shown or ("progress " in line or "replay " in line
                         or "live view on" in line
                         or "latency" in line or "vibration mode" in line
                         or "stage time" in line or "tail causes" in line
                         or "older than max_frame_age_s" in line
                         or "error" in line.lower() or "warn" in line.lower()):
                print(f"[{child.name}] {line}", flush=True)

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
        """Upstream first (the camera), each once the one before has exited: a process
        that stops works off what it had been sent, and its writers wait until what they
        sent is acknowledged, so the next one has it. The recorder last: it records what
        is queued, then closes the bag."""
        def upstream_first(c: Child) -> tuple[bool, int]:
            nodes = [n for n in c.name.split("+") if n in NODES]
            return c.name == "recorder", -max(map(NODES.index, nodes), default=len(NODES))
        for child in sorted(self.children, key=upstream_first):
            self.stop(child, RECORDER_GRACE_S if child.name == "recorder" else STOP_GRACE_S)

    # ------------------------------------------------------------------ run
    def run(self, first_line: str = "") -> int:
        """Run the graph; the exit code of the run. ``first_line`` is said once SIGINT and
        SIGTERM stop the run (whatever the launcher inherited: a background job's
        ignored SIGINT too), so a signal after it is never lost."""
        spec = self.spec
        previous = {s: signal.signal(s, self._on_signal) for s in (signal.SIGINT,
                                                                   signal.SIGTERM)}
        try:
            if first_line:
                print(first_line, flush=True)
            run_plan = plan(spec, load_config(spec.config))
            with tempfile.TemporaryDirectory(prefix="gap_tracking_launch_") as tmp:
                params = write_params(spec.config, run_plan.params,
                                      Path(tmp) / "params.yaml", spec.namespace)
                reports = Path(tmp) / "reports"
                reports.mkdir()
                self.env[REPORT_ENV] = str(reports)
                try:
                    code = self._start_and_watch(run_plan, params)
                finally:
                    self.stop_all()
                nodes = {p.stem: json.loads(p.read_text())
                         for p in sorted(reports.glob("*.json"))}
        finally:
            for s, h in previous.items():
                signal.signal(s, h)
        figures = None
        replay = nodes.get(spec.source or "", {}).get("replay", {})
        if spec.record is not None and code == 0 and not self.failed:
            from gap_tracking.recorded_run import run_figures
            figures = run_figures(spec.record)
            if "sent" in replay:  # the frame source's own count, beside the recording's
                figures["source_sent"] = int(replay["sent"])
        if spec.report is not None:
            spec.report.write_text(json.dumps({
                "exit_code": 1 if self.failed else code, "failed": self.failed,
                "processes": [c.name for c in self.children], "nodes": nodes,
                "run": figures}, indent=1))
        if self.failed:
            what = "node" if "+" not in self.failed else "process of nodes"
            print(f"launch: {what} {self.failed} died; its last lines:", file=sys.stderr)
            for child in self.children:
                if child.name == self.failed:
                    for line in list(child.tail)[-15:]:
                        print(f"  {line}", file=sys.stderr)
            return 1
        if replay.get("kept_real_time") is False and spec.deployment == "per-node":
            print("launch: one process per node did not keep real time here; --deployment "
                  "cell runs measurement, estimator and command in one process", flush=True)
        if figures is not None:
            from gap_tracking.recorded_run import run_summary
            print(run_summary(spec.record, figures), flush=True)
        return code

    def _start_and_watch(self, run_plan: RunPlan, params: Path) -> int:
        camera = None
        for process in run_plan.processes:
            if self.stop_requested:  # stopped while starting: start nothing more
                break
            child = self.start(process, params)
            if process.camera:
                camera = child
        where = f" in namespace /{self.spec.namespace}" if self.spec.namespace else ""
        print(f"launch: {len(self.children)} processes on ROS_DOMAIN_ID={self.domain}"
              f" ({self.discovery} discovery){where}", flush=True)
        if camera is None:
            print(f"launch: {', '.join(self.spec.nodes)} running until SIGINT / SIGTERM",
                  flush=True)
        return self._watch(camera)

    def _on_signal(self, signum: int, frame: object) -> None:
        self.stop_requested = True

    def _watch(self, camera: Child | None) -> int:
        """Until the replay ends (0), a node dies (1), a signal (130; 0 for a part of a
        cell's graph, whose normal end it is) or the timeout (1)."""
        timeout = self.spec.timeout_s if self.spec.timeout_s is not None else \
            (DEFAULT_TIMEOUT_S if camera is not None else math.inf)
        deadline = time.monotonic() + timeout
        while True:
            time.sleep(0.05)
            if self.stop_requested:
                print("launch: interrupted, shutting the graph down", flush=True)
                return 130 if self.spec.camera else 0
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
                # Its last frames and its end of stream were acknowledged: the others
                # have them. Let them act on them before they are told to stop (the
                # command node holds the axis at the end of stream, not by its watchdog).
                time.sleep(END_S)
                return 0
            if time.monotonic() > deadline:
                print(f"launch: timeout after {timeout:.0f} s", file=sys.stderr)
                self.failed = camera.name
                return 1


def spec_from_args(args: Any) -> RunSpec:
    """The run ``gap-tracking launch``'s options ask for; GapTrackingError naming the
    option that is off."""
    wait_for = tuple(parse_wait_for(item) for item in args.wait_for)
    nodes, given = nodes_and_source(args)
    namespace = check_namespace(args.namespace)
    if args.record is not None and Path(args.record).exists():
        raise GapTrackingError(f"{args.record}: output bag already exists")
    report = getattr(args, "report", None)
    if report is not None and not Path(report).parent.is_dir():
        raise GapTrackingError(f"--report {report}: folder {Path(report).parent} does not exist")
    if not args.rate >= 0:
        raise GapTrackingError(f"--rate must be >= 0, got {args.rate}")
    if args.loop < 1:
        raise GapTrackingError(f"--loop must be >= 1, got {args.loop}")
    view = args.view
    if args.view_mcap is not None:
        view = view or "8765"
        if Path(args.view_mcap).suffix.lower() != ".mcap" or Path(args.view_mcap).exists():
            raise GapTrackingError(f"--view-mcap {args.view_mcap}: a new .mcap file")
    if args.weights is not None and args.no_bp:
        raise GapTrackingError("give --weights or --no-bp, not both")
    if args.domain_id is not None and not 0 <= args.domain_id <= MAX_DOMAIN_ID:
        raise GapTrackingError(f"--domain-id must be 0-{MAX_DOMAIN_ID} (ROS 2 on Linux), "
                               f"got {args.domain_id}")
    if args.timeout is not None and not args.timeout > 0:
        raise GapTrackingError(f"--timeout must be > 0 s, got {args.timeout}")
    if args.scenario is not None and not args.lockstep and args.rate != 1.0 and \
            (args.mode or "closed-loop") == "closed-loop":
        raise GapTrackingError(f"--rate {args.rate:g}: the closed loop on the wall clock runs "
                               "at rate 1; add --lockstep for another rate")
    mode = None if args.mode is None else args.mode.replace("-", "_")
    spec = RunSpec(
        nodes=nodes, deployment=args.deployment, bag=args.bag, scenario=args.scenario,
        mode=mode, rate=args.rate,
        loop=args.loop, lockstep=bool(args.lockstep), config=args.config,
        record=args.record, view=None if view is None else parse_view(view),
        view_mcap=args.view_mcap, weights=args.weights, no_bp=bool(args.no_bp),
        filter_topics=bool(args.filter_topics), wait_for=wait_for, namespace=namespace,
        wait_ready=tuple(n.strip() for n in (getattr(args, "wait_ready", None) or "").split(",")
                         if n.strip()),
        debug_image=getattr(args, "debug_image", None),
        use_sim_time=bool(getattr(args, "use_sim_time", False)),
        realtime=realtime_by_default(args.realtime, given is None),
        verbose=bool(args.verbose), timeout_s=args.timeout,
        report=getattr(args, "report", None),
        domain_id=args.domain_id, discovery=args.discovery, static_peers=args.static_peers)
    deployment_groups(spec.deployment, spec.graph_source)  # a bad layout, by name
    return spec


def check_inputs(spec: RunSpec) -> None:
    """Open what the run will read (the bag, the scenario, the weights, the config), so a
    bad one is refused before anything starts."""
    if spec.bag is not None:
        from gap_tracking.bagio import BagReader
        with BagReader(spec.bag) as bag:
            bag.require(topics.IMAGE, topics.IMAGE_TYPE)
    if spec.scenario is not None:
        from gap_tracking.camera.scenarios import get_scenario
        get_scenario(spec.scenario)
    if spec.weights is not None:
        from gap_tracking.estimation.compensator import BpCompensator
        BpCompensator.load(spec.weights)
    load_config(spec.config)


def launch_main(args: Any) -> int:
    """Check the arguments, then run the graph."""
    spec = spec_from_args(args)
    check_inputs(spec)
    return Launcher(spec).run(realtime_line(spec.realtime, args.realtime is None))
