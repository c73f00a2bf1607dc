"""What a run of the node graph is (``RunSpec``), checked, without ROS.

``gap-tracking launch`` turns its options into a ``RunSpec``: the nodes it starts
(the whole graph, whose frame source is ``camera_replay`` for a bag and ``weld_sim``
for a scenario, or a part of it beside a cell's own camera and robot), how they are
grouped into processes (``DEPLOYMENTS`` or a layout of one's own) and the run's
settings; a bad option is a ``GapTrackingError`` naming it. ``run_plan.plan`` then
decides what the run starts.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gap_tracking import graph
from gap_tracking.config import ConfigPaths
from gap_tracking.errors import GapTrackingError

# The graph's nodes in start order: downstream first, so every reader is up before the
# frames come (the launcher stops them in the reverse order). The graph's table lists
# them upstream first.
NODES: tuple[str, ...] = tuple(reversed(graph.NODES))
# The frame sources: a run has one, camera_replay for a bag (open loop), weld_sim for a
# scenario (closed loop), or none (a cell's own camera).
SOURCES = ("camera_replay", "weld_sim")
# Deployment modes: the processes of a run, each a group of nodes.
DEPLOYMENTS = {
    "per-node": [[n] for n in NODES],
    # The tracker in one process, the simulated world (camera, axis) in another: in a
    # cell, the camera driver and the robot interface are processes of their own.
    "cell": [["servo_sim", "weld_sim", "camera_replay"],
             ["gap_measurement", "gap_estimator", "offset_command"]],
    "single": [list(NODES)],
}
NAMESPACE_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*")


def source_for(scenario: str | None) -> str:
    """The frame source that sends a run's frames: weld_sim renders a scenario,
    camera_replay replays a bag."""
    return "weld_sim" if scenario is not None else "camera_replay"


def whole_graph(source: str) -> tuple[str, ...]:
    """Every node of a run with the frame source ``source``, in NODES order."""
    return tuple(n for n in NODES if n not in SOURCES or n == source)


@dataclass(frozen=True)
class RunSpec:
    """One run of the graph, as ``gap-tracking launch`` takes it (checked)."""

    # The nodes started here, in NODES order; None: the whole graph, its frame source
    # camera_replay for a bag, weld_sim for a scenario.
    nodes: tuple[str, ...] = None  # type: ignore[assignment]
    deployment: str = "cell"
    bag: Path | None = None  # replay it (open loop) ...
    scenario: str | None = None  # ... or render it (closed loop)
    # Without a frame source here, what the whole graph's is: "replay" (a bag replayed
    # elsewhere, open loop) or "closed_loop" (a camera on the head; the default).
    mode: str | None = None
    rate: float = 1.0
    loop: int = 1
    lockstep: bool = False
    config: ConfigPaths = None
    record: Path | None = None
    view: tuple[str, int] | None = None  # the live view's (host, port)
    view_mcap: Path | None = None
    weights: Path | None = None
    no_bp: bool = False
    filter_topics: bool = False
    wait_for: tuple[tuple[str, int], ...] = ()  # further subscribers to wait for
    wait_ready: tuple[str, ...] = ()  # nodes of another launch whose readiness to wait for
    namespace: str = ""
    debug_image: bool | None = None  # None: on beside a cell's graph (no frame source)
    use_sim_time: bool = False
    realtime: bool = False
    verbose: bool = False
    timeout_s: float | None = None
    domain_id: int | None = None
    discovery: str | None = None
    static_peers: str | None = None
    report: Path | None = None  # the run report (JSON) to write at the end

    def __post_init__(self) -> None:
        if self.nodes is None:
            object.__setattr__(self, "nodes", whole_graph(source_for(self.scenario)))

    @property
    def source(self) -> str | None:
        """The run's frame source among its nodes (``SOURCES``), None for a cell's
        camera."""
        return next((n for n in self.nodes if n in SOURCES), None)

    @property
    def graph_source(self) -> str:
        """The frame source of the whole graph this run is (a part of): by default a
        cell's camera rides on the head, as the weld simulation does."""
        if self.source is not None:
            return self.source
        return "camera_replay" if self.mode == "replay" else "weld_sim"

    @property
    def whole(self) -> bool:
        """The whole graph is started (self-contained: a domain of its own)."""
        return self.source is not None and self.nodes == whole_graph(self.source)

    @property
    def camera(self) -> bool:
        """The run has the project's own frame source (``SOURCES``)."""
        return self.source is not None

    @property
    def lifecycle_managed(self) -> bool:
        """Beside a cell's graph the launcher's lifecycle manager brings the managed nodes
        up, as the cell's own would; the whole graph's activate themselves."""
        return not self.camera

    @property
    def debug(self) -> bool:
        """The annotated frame and markers on ROS topics: by default beside the cell's
        part of the graph that measures a camera of the cell's (RViz, foxglove_bridge), so
        on the host the frames come to; not beside a part without ``gap_measurement`` (a
        robot PC: it would pull every frame of the camera across the network to draw 30 a
        second), nor beside a whole simulated graph (one more reader of every frame: the
        benches' figures are without it)."""
        if self.debug_image is not None:
            return self.debug_image
        return not self.camera and "gap_measurement" in self.nodes

    @property
    def closed_loop(self) -> bool:
        """The camera rides on the head: a rendered scenario or a real camera."""
        return self.graph_source == "weld_sim"


def deployment_groups(deployment: str, source: str = "weld_sim") -> list[list[str]]:
    """The processes of a run with the frame source ``source``: a named mode
    (``DEPLOYMENTS``) or a layout of your own, processes separated by commas and the
    nodes of one process by ``+``, e.g.
    ``servo_sim+weld_sim,gap_measurement+gap_estimator,offset_command``; every node
    exactly once, the frame source by either name (it stands for the run's)."""
    if deployment in DEPLOYMENTS:
        return DEPLOYMENTS[deployment]
    groups = [[source if n.strip() in SOURCES else n.strip() for n in g.split("+")]
              for g in deployment.split(",")]
    named = [n for g in groups for n in g]
    if sorted(named) != sorted(whole_graph(source)):
        raise GapTrackingError(
            f"--deployment {deployment!r}: one of {', '.join(DEPLOYMENTS)}, or a layout "
            f"naming each of {', '.join(whole_graph(source))} exactly once (processes "
            "split by ',', nodes of one process joined by '+')")
    return groups


def select_nodes(nodes: str | None, source: str) -> tuple[str, ...]:
    """The nodes ``--nodes`` names (comma-separated; for None the whole graph with the
    frame source ``source``), in NODES order; at most one frame source."""
    if nodes is None:
        return whole_graph(source)
    picked = [n.strip() for n in nodes.split(",") if n.strip()]
    unknown = sorted(set(picked) - set(NODES))
    if unknown or not picked or len(set(picked)) != len(picked) or \
            len(set(picked) & set(SOURCES)) > 1:
        raise GapTrackingError(f"--nodes {nodes!r}: a comma-separated list of distinct "
                               f"nodes from {', '.join(NODES)}, one frame source at most")
    return tuple(n for n in NODES if n in picked)


def check_namespace(namespace: str | None) -> str:
    """The namespace without slashes at its ends ('' for none); GapTrackingError if it is
    not a valid ROS 2 name."""
    ns = (namespace or "").strip("/")
    if ns and not NAMESPACE_RE.fullmatch(ns):
        raise GapTrackingError(f"--namespace {namespace!r}: letters, digits and '_' in "
                               "tokens separated by '/', none starting with a digit")
    return ns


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


def nodes_and_source(args: Any) -> tuple[tuple[str, ...], str | None]:
    """The nodes ``--nodes`` asks for and the frame source among them (None: a cell's
    camera): ``camera_replay`` for ``--bag``, ``weld_sim`` for ``--scenario``."""
    source = source_for(args.scenario)
    nodes = select_nodes(args.nodes, source)
    given = next((n for n in nodes if n in SOURCES), None)
    if given is None:
        if args.bag is not None or args.scenario is not None or args.lockstep:
            raise GapTrackingError("--bag, --scenario and --lockstep need a frame source in "
                                   "--nodes (camera_replay for a bag, weld_sim for a scenario)")
    elif (args.bag is None) == (args.scenario is None):
        raise GapTrackingError("give exactly one of --bag BAG or --scenario NAME")
    elif given != source:
        raise GapTrackingError(f"--nodes {given}: " + (
            "a scenario is rendered by weld_sim" if args.scenario is not None else
            "a bag is replayed by camera_replay"))
    elif args.mode is not None and (args.mode == "closed-loop") != (given == "weld_sim"):
        raise GapTrackingError(f"--mode {args.mode}: a bag is replayed open loop, a scenario "
                               "rendered in closed loop")
    return nodes, given
