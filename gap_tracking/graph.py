"""The node graph, described once: which node publishes and subscribes which data topic,
in which modes.

Each node creates its data endpoints from this table (``creates``), and the
launcher derives from it who must have matched whom before the first frame
(``readers``, ``writers``). A mode is a node parameter: each node's modes are
a dataclass of their own (``ReplayModes``, ``CommandModes``, ...), read from
its parameter values (``modes_of``: the names it declares, e.g. ``lockstep``
or ``command.publish_twist``), and each condition reads their fields. ``test_graph_wiring``
starts every node in each mode and checks the endpoints it created against
this table.

The control topics every node shares (``/diagnostics``, the readiness
announcements, the end-of-stream marker, ``/clock``) are not data and are not
listed; nor are the recorder's and the live view's subscriptions, which the
launcher chooses per run.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any, Callable, Mapping

from gap_tracking import topics

Params = Mapping[str, Any]


def _param(name: str) -> Any:
    """A mode read from the node parameter ``name`` (its field's name otherwise)."""
    return field(metadata={"param": name})


@dataclass(frozen=True)
class ReplayModes:
    """camera_replay's modes: a bag, open loop."""

    lockstep: bool


@dataclass(frozen=True)
class WeldSimModes:
    """weld_sim's modes: a weld rendered where the head is, closed loop."""

    lockstep: bool

    @property
    def wall_clock(self) -> bool:
        """On the system clock: a frame's stamp is its exposure time."""
        return not self.lockstep


@dataclass(frozen=True)
class MeasurementModes:
    """gap_measurement has one way of wiring."""


@dataclass(frozen=True)
class EstimatorModes:
    """gap_estimator's modes."""

    use_head_position: bool
    publish_filters: bool
    run_kf: bool = _param("filter.run_kf")


@dataclass(frozen=True)
class CommandModes:
    """offset_command's modes."""

    source: str = _param("command.source")  # path or deviation
    publish_twist: bool = _param("command.publish_twist")
    publish_offset: bool = _param("command.publish_offset")
    twist_position_gain_per_s: float = _param("command.twist_position_gain_per_s")


@dataclass(frozen=True)
class ServoModes:
    """servo_sim's modes."""

    input: str = _param("servo.input")  # offset or twist


MODES: dict[str, type] = {
    "camera_replay": ReplayModes, "weld_sim": WeldSimModes, "gap_measurement": MeasurementModes,
    "gap_estimator": EstimatorModes, "offset_command": CommandModes, "servo_sim": ServoModes}
Modes = Any  # one of the classes of MODES
Condition = Callable[[Modes], bool]


def modes_of(node: str, params: Params | Modes) -> Modes:
    """``node``'s modes from its parameter values (name -> value; the names it declares,
    e.g. ``command.publish_twist``), or the modes themselves; a KeyError names a missing
    parameter."""
    cls = MODES[node]
    if isinstance(params, cls):
        return params
    return cls(**{f.name: params[f.metadata.get("param", f.name)] for f in fields(cls)})


def _always(m: Modes) -> bool:
    return True


@dataclass(frozen=True)
class Endpoint:
    """``node`` publishes (or subscribes) ``topic`` when ``when(modes)``; a publisher
    created but with nothing to send in some modes says so in ``sends``."""

    node: str
    topic: str
    publishes: bool
    when: Condition = _always
    sends: Condition = _always


def _pub(node: str, topic: str, when: Condition = _always,
         sends: Condition = _always) -> Endpoint:
    return Endpoint(node, topic, True, when, sends)


def _sub(node: str, topic: str, when: Condition = _always) -> Endpoint:
    return Endpoint(node, topic, False, when)


GRAPH: tuple[Endpoint, ...] = (
    # The frame source, one a run: camera_replay a bag's frames and their truth, open
    # loop; in lock-step it waits for each estimate.
    _pub("camera_replay", topics.IMAGE),
    _pub("camera_replay", topics.GROUND_TRUTH),
    _pub("camera_replay", topics.FRAME_SENT),
    _sub("camera_replay", topics.ESTIMATE, lambda m: m.lockstep),
    # ... or weld_sim: renders where the head is. On the wall clock a frame's stamp is its
    # exposure time: no send-time probe is needed.
    _pub("weld_sim", topics.IMAGE),
    _pub("weld_sim", topics.GROUND_TRUTH),
    _pub("weld_sim", topics.FRAME_SENT, sends=lambda m: not m.wall_clock),
    _sub("weld_sim", topics.ESTIMATE, lambda m: m.lockstep),
    _sub("weld_sim", topics.HEAD_POSITION),
    # gap_measurement: a frame in, a measurement out.
    _sub("gap_measurement", topics.IMAGE),
    _pub("gap_measurement", topics.MEASUREMENT),
    _pub("gap_measurement", topics.GAP_WIDTH),
    # gap_estimator: the PF alone and the KF baseline only for evaluation.
    _sub("gap_estimator", topics.MEASUREMENT),
    _sub("gap_estimator", topics.HEAD_POSITION, lambda m: m.use_head_position),
    _pub("gap_estimator", topics.ESTIMATE),
    _pub("gap_estimator", topics.PATH_POSITION),
    _pub("gap_estimator", topics.ESTIMATE_PF, lambda m: m.publish_filters),
    _pub("gap_estimator", topics.ESTIMATE_KF, lambda m: m.publish_filters and m.run_kf),
    # offset_command: steers by the path position (or the estimate); the head's position
    # only for the deviation source or the twist's position feedback.
    _sub("offset_command", topics.PATH_POSITION, lambda m: m.source == "path"),
    _sub("offset_command", topics.ESTIMATE, lambda m: m.source == "deviation"),
    _sub("offset_command", topics.HEAD_POSITION,
         lambda m: m.source == "deviation" or (
             m.publish_twist and m.twist_position_gain_per_s > 0)),
    _pub("offset_command", topics.CMD_TWIST, lambda m: m.publish_twist),
    _pub("offset_command", topics.CMD_OFFSET, lambda m: m.publish_offset),
    _pub("offset_command", topics.CMD_SENT),
    # servo_sim: obeys one command, reports the head's position.
    _sub("servo_sim", topics.CMD_OFFSET, lambda m: m.input == "offset"),
    _sub("servo_sim", topics.CMD_TWIST, lambda m: m.input == "twist"),
    _pub("servo_sim", topics.HEAD_POSITION),
)

NODES = tuple(dict.fromkeys(e.node for e in GRAPH))


def endpoints(node: str, params: Params | Modes) -> list[Endpoint]:
    """The endpoints ``node`` creates with these parameter values (or modes)."""
    m = modes_of(node, params)
    return [e for e in GRAPH if e.node == node and e.when(m)]


def creates(node: str, topic: str, publishes: bool, params: Params | Modes) -> bool:
    """Whether ``node`` creates this publisher (or subscription) with these values; a
    KeyError for an endpoint the table does not list, so a node cannot create one the
    launcher does not know of."""
    for e in GRAPH:
        if e.node == node and e.topic == topic and e.publishes == publishes:
            return e.when(modes_of(node, params))
    raise KeyError(f"{node} {'publishes' if publishes else 'subscribes'} {topic}: "
                   "not in gap_tracking.graph.GRAPH")


def writers(params: Mapping[str, Params]) -> dict[str, str]:
    """topic -> the node that sends on it, among the nodes of ``params`` (node ->
    its parameter values); a publisher with nothing to send is left out."""
    out: dict[str, str] = {}
    for node, p in params.items():
        for e in endpoints(node, p):
            if e.publishes and e.sends(modes_of(node, p)):
                out[e.topic] = node
    return out


def readers(params: Mapping[str, Params]) -> dict[str, list[str]]:
    """topic -> the nodes that subscribe it, among the nodes of ``params``."""
    out: dict[str, list[str]] = {}
    for node, p in params.items():
        for e in endpoints(node, p):
            if not e.publishes:
                out.setdefault(e.topic, []).append(node)
    return out
