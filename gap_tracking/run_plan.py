"""What a run of the node graph starts (``plan``): ROS-free.

``plan(spec, cfg)`` decides, for a checked ``run_spec.RunSpec`` and without
starting anything, every process of the run (its nodes, module and scheduling
class) and every node's parameters on top of the config: the frame source's
settings, the tracker's clock rules, the lifecycle, who must have matched whom
before the first frame (from the graph's table, ``gap_tracking.graph``) and what
the recorder and the views take. The launcher (``gap_tracking.launch``) only
carries the plan out.
"""

from __future__ import annotations

import collections
from dataclasses import dataclass, field
from typing import Any

from gap_tracking import graph, topics
from gap_tracking.config import SECTIONS, Config, resolve_beside
from gap_tracking.realtime import RT_PRIORITY
from gap_tracking.run_spec import NODES, SOURCES, RunSpec, deployment_groups, whole_graph
from gap_tracking.servo.feedback import HEAD_WAIT_S

MANAGED = ("gap_measurement", "gap_estimator", "offset_command")  # lifecycle nodes
VIEWS = ("recorder", "live_view", "debug_image")  # beside the graph, never critical
# On the wall clock (and with a live camera) the measurement skips a frame older than
# this when it takes it, so a tracker that is behind never works off a queue of old frames.
# The estimator's limit is twice that: a frame the measurement took is not thrown away
# after it was measured (in one process the measurement's output is as old as the frame
# plus the measuring); only a queue of the estimator's own is cut.
LIVE_MAX_FRAME_AGE_S = 0.01
LOCKSTEP_WATCHDOG_S = 2.0  # the command watchdog in lock-step: > the camera's lockstep_timeout_s
# A folder the launcher names: at the end of the run each node writes its ``report()``
# there as ``<node>.json`` (what the launcher, the benches and the tests read, not logs).
REPORT_ENV = "GAP_TRACKING_RUN_REPORT"


@dataclass(frozen=True)
class ProcessPlan:
    """One process of a run: ``python -m module *argv`` with the run's parameter file."""

    name: str  # its nodes joined by '+', or the view's name
    module: str
    argv: tuple[str, ...] = ()
    scheduling: str = ""  # gap_tracking.realtime's scheduling class
    transient: bool = False  # it ends on its own when done (the lifecycle manager)
    camera: bool = False  # it runs the frame source: its end is the run's end


@dataclass(frozen=True)
class RunPlan:
    """Every process of a run in start order, and every node's parameters (flat dotted
    names, by node key ``/name``) on top of the config."""

    processes: tuple[ProcessPlan, ...]
    params: dict[str, dict[str, Any]] = field(default_factory=dict)


def scheduling(process: str, realtime: bool) -> str:
    """The scheduling class of one of the run's processes (``realtime.apply_scheduling``).

    The recorder and the views always run at nice 19: the recorder has deep reliable
    queues and catches up, the views show the newest frame only, while the loop has no
    time to give. With ``realtime`` the processes of the critical path (measurement,
    estimator, command; all five nodes in the one-process mode) run SCHED_FIFO with
    their memory locked; the frame source and the servo simulation, the world around
    the tracker, run SCHED_FIFO one step below, so the recorder and everything else on
    the machine come after them.
    """
    if process in VIEWS or process == "lifecycle_manager":  # never critical
        return "nice:19"
    if not realtime:
        return ""
    world = set(process.split("+")) <= {*SOURCES, "servo_sim"}  # the simulated world
    return f"fifo:{RT_PRIORITY - 1 if world else RT_PRIORITY}"


def node_params(cfg: Config, node: str, run: dict[str, Any]) -> dict[str, Any]:
    """The parameter values ``node`` gets in this run (flat dotted names): its config
    sections, then the run's own settings."""
    flat: dict[str, Any] = {}
    for attr, (where, prefix) in SECTIONS.items():
        if where == f"/{node}":
            flat.update({f"{prefix}.{k}": v for k, v in vars(getattr(cfg, attr)).items()})
    return {**flat, **run}


def plan(spec: RunSpec, cfg: Config) -> RunPlan:
    """The processes and parameters of the run ``spec`` on the config ``cfg``."""
    out = _graph_params(spec, cfg)
    modes = {n: node_params(cfg, n, out.get(f"/{n}", {})) for n in whole_graph(spec.graph_source)}
    # Who reads and who writes what in this run: the graph's table, evaluated on the
    # parameter values each node gets. What nobody sends is silent, in the whole graph (a
    # part of a cell's graph still records what the other part sends); readiness is among
    # the nodes started here.
    silent = set(topics.TYPES) - set(graph.writers(modes))
    here = {n: modes[n] for n in spec.nodes}
    readers, writers = graph.readers(here), graph.writers(here)
    out.update(_view_params(spec, modes, silent, readers))
    _wire(spec, out, readers, writers)
    if spec.use_sim_time:
        # Bag time for the whole graph: the replay is the clock (/clock at each frame's
        # stamp, before the frame); every other node reads it (use_sim_time).
        out[f"/{spec.graph_source}"]["publish_clock"] = True
        for node in [n for n in NODES if n not in SOURCES] + _views(spec):
            out.setdefault(f"/{node}", {})["use_sim_time"] = True
    return RunPlan(_processes(spec), out)


def _views(spec: RunSpec) -> list[str]:
    return [n for n, on in (("recorder", spec.record is not None),
                            ("live_view", spec.view is not None),
                            ("debug_image", spec.debug)) if on]


def _processes(spec: RunSpec) -> tuple[ProcessPlan, ...]:
    """The views first (they must hear the first frame), then the graph's processes
    downstream first, then the lifecycle manager."""
    procs = [ProcessPlan(v, f"gap_tracking.nodes.{v}", scheduling=scheduling(v, spec.realtime))
             for v in _views(spec)]
    for group in deployment_groups(spec.deployment, spec.graph_source):
        group = [n for n in group if n in spec.nodes]
        if group:
            name = "+".join(group)
            module, argv = (f"gap_tracking.nodes.{name}", ()) if len(group) == 1 else \
                ("gap_tracking.nodes.group", tuple(group))
            procs.append(ProcessPlan(name, module, argv, scheduling(name, spec.realtime),
                                     camera=spec.source in group))
    managed = tuple(n for n in MANAGED if n in spec.nodes)
    if spec.lifecycle_managed and managed:  # as a cell's lifecycle manager would
        procs.append(ProcessPlan("lifecycle_manager", "gap_tracking.nodes.lifecycle_manager",
                                 managed, scheduling("lifecycle_manager", spec.realtime),
                                 transient=True))
    return tuple(procs)


def _graph_params(spec: RunSpec, cfg: Config) -> dict[str, dict[str, Any]]:
    """The five nodes' own settings for this run."""
    closed, live = spec.closed_loop, spec.closed_loop and not spec.lockstep
    cam: dict[str, Any] = {"rate": float(spec.rate), "lockstep": spec.lockstep}
    if spec.bag is not None:
        cam.update(bag=str(spec.bag.resolve()), loop_count=int(spec.loop))
    if spec.scenario is not None:
        cam["scenario"] = spec.scenario
    # The managed nodes activate themselves (autostart), except beside a cell's graph.
    autostart = {"autostart": not spec.lifecycle_managed}
    command: dict[str, Any] = {"command.source": "path", "frame_clock": _frame_clock(spec),
                               **autostart}
    if spec.lockstep:
        # Lock-step keeps frames, axis and commands in frame time, and the camera waits
        # up to lockstep_timeout_s for each estimate: a pause on the wall clock (a busy
        # machine) is no fault there, and a watchdog stop would make the run depend on it.
        command["command.watchdog_s"] = max(cfg.command.watchdog_s, LOCKSTEP_WATCHDOG_S)
    if closed:  # the simulated axis obeys one command; the other is not sent
        command["command.publish_twist"] = cfg.servo.input == "twist"
        command["command.publish_offset"] = cfg.servo.input == "offset"
    max_age_s = LIVE_MAX_FRAME_AGE_S if live else 0.0
    # Closed loop: the estimator filters at the head position of each frame's stamp (on
    # the wall clock it waits for the feedback to reach the stamp, and never for the
    # vibration looks: a frame stalled on them is a gap in the commands).
    # Open-loop replay: the head's motion does not change the recorded frames, so the
    # head is held at 0 (path position = estimate), as offline. The PF / KF estimates
    # only where they are evaluated: lock-step regression runs, or on request (each
    # costs a message a frame on the critical path).
    estimator: dict[str, Any] = {
        "use_head_position": closed, "publish_filters": spec.lockstep or spec.filter_topics,
        "max_frame_age_s": 2 * max_age_s, "head_wait_s": HEAD_WAIT_S if live else 0.0,
        "wait_for_looks": not live, **autostart}
    if spec.no_bp:
        estimator["compensator.enabled"] = False
    elif spec.weights is not None:
        estimator["compensator.weights"] = str(spec.weights.resolve())
        estimator["compensator.fallback_to_pf"] = False
    else:  # the node has no config file to look beside: the path the config means
        estimator["compensator.weights"] = str(resolve_beside(cfg, cfg.compensator.weights))
    return {f"/{spec.graph_source}": cam,
            "/gap_measurement": {"max_frame_age_s": max_age_s, **autostart,
                                 **_image_qos(spec, reader="tracker")},
            "/gap_estimator": estimator,
            "/offset_command": command,
            "/servo_sim": {"servo.clock": "system" if live else "stamps"}}


def _frame_clock(spec: RunSpec) -> str:
    """The clock the command node's frames are stamped on: the node's own under
    use_sim_time (its clock is the frames') and in a closed loop on the wall clock; frame
    time for a replayed bag and in lock-step; a cell's own camera is judged per frame."""
    if spec.use_sim_time or spec.closed_loop and spec.camera and not spec.lockstep:
        return "node"
    return "frame" if spec.camera else "auto"


def _image_qos(spec: RunSpec, reader: str = "recorder") -> dict[str, str]:
    """The replay's frames reach the measurement and the recorder losslessly when this
    launcher runs it, or in lock-step; a cell's own camera driver is met with the
    sensor-data profile, whatever its reliability. In a closed loop on the wall clock
    the tracker takes the newest frame (a queued one is dead time in the loop); the
    recorder still gets every frame sent."""
    if reader == "tracker" and spec.closed_loop and spec.camera and not spec.lockstep:
        return {"camera_qos": "newest"}
    return {"camera_qos": "reliable" if spec.camera or spec.lockstep else "sensor_data"}


def _view_params(spec: RunSpec, modes: dict[str, dict[str, Any]], silent: set[str],
                 readers: dict[str, list[str]]) -> dict[str, dict[str, Any]]:
    """The recorder's topics (added to ``readers``) and the views' settings."""
    out: dict[str, dict[str, Any]] = {}
    if spec.record is not None:
        wanted = [t for t in topics.RECORDED if t not in silent and
                  (spec.closed_loop or t not in (topics.HEAD_POSITION, topics.PATH_POSITION))]
        out["/recorder"] = {"output": str(spec.record.resolve()), "topics": wanted,
                            **_image_qos(spec)}
        for t in wanted:
            readers.setdefault(t, []).append("recorder")
    # The views measure the frame they show again: with the measurement node's own
    # section (a calibrated camera's keyhole level, ...), so the overlay is its result.
    measuring = {k: v for k, v in modes["gap_measurement"].items()
                 if k.startswith("measurement.")}
    if spec.view is not None:
        host, port = spec.view
        out["/live_view"] = {"host": host, "port": port, **measuring,
                             "mcap": str(spec.view_mcap.resolve()) if spec.view_mcap else ""}
        readers.setdefault(topics.IMAGE, []).append("live_view")
    if spec.debug:
        out["/debug_image"] = dict(measuring)
    return out


def _wire(spec: RunSpec, out: dict[str, dict[str, Any]], readers: dict[str, list[str]],
          writers: dict[str, str]) -> None:
    """The readiness handshake: before the first frame every writer must have matched all
    its readers and every reader its writer, in DDS, so no frame, estimate or command is
    lost to discovery; the replay waits for every node that counts, and for the nodes of
    other launches named in ``wait_ready``.

    In a part of the graph, a reader of a graph topic that no node here writes expects
    one writer elsewhere (the other host's, a cell's driver): it says it is ready only
    once it has matched that writer itself. A writer that has matched a reader does not
    tell whether the reader has matched it, and what it sends before is lost to it; so a
    replay on another host waits for these readers' word (``--wait-ready``)."""
    external: collections.Counter[str] = collections.Counter()
    for topic, n in spec.wait_for:  # e.g. a robot cell's subscribers
        external[topic] += n
    for topic in sorted(set(readers) | set(external)):
        writer = writers.get(topic)
        if writer is None:
            if not spec.whole and topic in topics.TYPES:
                for reader in readers.get(topic, []):
                    out.setdefault(f"/{reader}", {}).setdefault("expect_writers", []).append(
                        f"{topic}:1")
            continue
        n = len(readers.get(topic, [])) + external[topic]
        out.setdefault(f"/{writer}", {}).setdefault("expect_readers", []).append(
            f"{topic}:{n}")
        for reader in readers.get(topic, []):
            if reader == "live_view":  # it says it is ready once it sees the camera
                continue
            out.setdefault(f"/{reader}", {}).setdefault("expect_writers", []).append(
                f"{topic}:1")
    cam = out[f"/{spec.graph_source}"]
    cam["wait_ready"] = sorted({name.strip("/") for name, p in out.items()
                                if name != f"/{spec.graph_source}" and
                                ("expect_readers" in p or "expect_writers" in p)}
                               | ({"live_view"} if spec.view is not None else set())
                               | set(spec.wait_ready))
    cam["wait_topics"] = [f"{topics.IMAGE}:{len(readers.get(topics.IMAGE, []))}"]
