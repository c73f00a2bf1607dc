"""The node graph, described once: which node publishes and subscribes which data topic,
in which modes.

Each node creates its data endpoints from this table (``creates``), and the
launcher derives from it who must have matched whom before the first frame
(``readers``, ``writers``). A mode is a node parameter: each condition reads
the node's parameter values (``Params``: name -> value, the names the node
declares, e.g. ``lockstep`` or ``command.publish_twist``). ``test_graph_wiring``
starts every node in each mode and checks the endpoints it created against
this table.

The control topics every node shares (``/diagnostics``, the readiness
announcements, the end-of-stream marker, ``/clock``) are not data and are not
listed; nor are the recorder's and the live view's subscriptions, which the
launcher chooses per run.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Mapping

from gap_tracking import topics

Params = Mapping[str, Any]
Condition = Callable[[Params], bool]


def _always(p: Params) -> bool:
    return True


def _closed_loop(p: Params) -> bool:
    return p["mode"] == "closed_loop"


def _wall_clock(p: Params) -> bool:
    return p["mode"] == "closed_loop" and not p["lockstep"]


@dataclass(frozen=True)
class Endpoint:
    """``node`` publishes (or subscribes) ``topic`` when ``when(params)``; a publisher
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
    # camera_replay: frames and their truth; in lock-step it waits for each estimate,
    # in closed loop it renders where the head is. On the wall clock a frame's stamp is
    # its exposure time: no send-time probe is needed.
    _pub("camera_replay", topics.IMAGE),
    _pub("camera_replay", topics.GROUND_TRUTH),
    _pub("camera_replay", topics.FRAME_SENT, sends=lambda p: not _wall_clock(p)),
    _sub("camera_replay", topics.ESTIMATE, lambda p: p["lockstep"]),
    _sub("camera_replay", topics.HEAD_POSITION, _closed_loop),
    # gap_measurement: a frame in, a measurement out.
    _sub("gap_measurement", topics.IMAGE),
    _pub("gap_measurement", topics.MEASUREMENT),
    _pub("gap_measurement", topics.GAP_WIDTH),
    # gap_estimator: the PF alone and the KF baseline only for evaluation.
    _sub("gap_estimator", topics.MEASUREMENT),
    _sub("gap_estimator", topics.HEAD_POSITION, lambda p: p["use_head_position"]),
    _pub("gap_estimator", topics.ESTIMATE),
    _pub("gap_estimator", topics.PATH_POSITION),
    _pub("gap_estimator", topics.ESTIMATE_PF, lambda p: p["publish_filters"]),
    _pub("gap_estimator", topics.ESTIMATE_KF,
         lambda p: p["publish_filters"] and p["filter.run_kf"]),
    # offset_command: steers by the path position (or the estimate); the head's position
    # only for the deviation source or the twist's position feedback.
    _sub("offset_command", topics.PATH_POSITION, lambda p: p["command.source"] == "path"),
    _sub("offset_command", topics.ESTIMATE, lambda p: p["command.source"] == "deviation"),
    _sub("offset_command", topics.HEAD_POSITION,
         lambda p: p["command.source"] == "deviation" or (
             p["command.publish_twist"] and p["command.twist_position_gain_per_s"] > 0)),
    _pub("offset_command", topics.CMD_TWIST, lambda p: p["command.publish_twist"]),
    _pub("offset_command", topics.CMD_OFFSET, lambda p: p["command.publish_offset"]),
    _pub("offset_command", topics.CMD_SENT),
    # servo_sim: obeys one command, reports the head's position.
    _sub("servo_sim", topics.CMD_OFFSET, lambda p: p["servo.input"] == "offset"),
    _sub("servo_sim", topics.CMD_TWIST, lambda p: p["servo.input"] == "twist"),
    _pub("servo_sim", topics.HEAD_POSITION),
)

NODES = tuple(dict.fromkeys(e.node for e in GRAPH))


def endpoints(node: str, params: Params) -> list[Endpoint]:
    """The endpoints ``node`` creates with these parameter values."""
    return [e for e in GRAPH if e.node == node and e.when(params)]


def creates(node: str, topic: str, publishes: bool, params: Params) -> bool:
    """Whether ``node`` creates this publisher (or subscription) with these values; a
    KeyError for an endpoint the table does not list, so a node cannot create one the
    launcher does not know of."""
    for e in GRAPH:
        if e.node == node and e.topic == topic and e.publishes == publishes:
            return e.when(params)
    raise KeyError(f"{node} {'publishes' if publishes else 'subscribes'} {topic}: "
                   "not in gap_tracking.graph.GRAPH")


def writers(params: Mapping[str, Params]) -> dict[str, str]:
    """topic -> the node that sends on it, among the nodes of ``params`` (node ->
    its parameter values); a publisher with nothing to send is left out."""
    out: dict[str, str] = {}
    for node, p in params.items():
        for e in endpoints(node, p):
            if e.publishes and e.sends(p):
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
