"""docs/nodes.md, generated: every node's topics (from the graph's table) and parameters
(from the nodes themselves, as ``ros2 param describe`` would give them).

``python -m gap_tracking.nodes.node_reference > docs/nodes.md`` writes it again; a test checks
that the file is what this prints. Each node is built once, between its own rclpy init and
shutdown, with what it needs to start (the replay an empty bag, the weld simulation a
scenario, whose first frames it renders; nothing is published).
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import json
import re
import shutil
import sys
import textwrap
from typing import Any

import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node

from gap_tracking import graph, topics

OUT_BAG = "OUT_BAG"  # the recorder's output: a fresh folder, removed after
IN_BAG = "IN_BAG"  # the replay's input: an empty bag of frames, removed after
# The nodes documented, in the order of a frame's trip, with their class and the
# parameters they need to be built here.
NODES: dict[str, tuple[str, str, dict[str, str]]] = {
    "camera_replay": ("gap_tracking.nodes.camera_replay", "CameraReplayNode",
                      {"bag": IN_BAG, "lockstep": "true"}),
    "weld_sim": ("gap_tracking.nodes.weld_sim", "WeldSimNode",
                 {"scenario": "step", "lockstep": "true"}),
    "gap_measurement": ("gap_tracking.nodes.gap_measurement", "GapMeasurementNode", {}),
    "gap_estimator": ("gap_tracking.nodes.gap_estimator", "GapEstimatorNode", {}),
    "offset_command": ("gap_tracking.nodes.offset_command", "OffsetCommandNode", {}),
    "servo_sim": ("gap_tracking.nodes.servo_sim", "ServoSimNode", {}),
    "recorder": ("gap_tracking.nodes.recorder", "RecorderNode", {"output": OUT_BAG}),
    "debug_image": ("gap_tracking.nodes.debug_image", "DebugImageNode", {}),
}
ROLES = {
    "camera_replay": "Frames in, open loop: replays an IR bag's frames at their stamps' "
                     "pace (or in lock-step). A run has one frame source: this one or "
                     "`weld_sim`.",
    "weld_sim": "Frames in, closed loop: renders a scenario's weld where the simulated "
                "head is, on the system clock as a cell runs (or in lock-step).",
    "gap_measurement": "One measurement per frame: the gap's deviation from the image "
                       "centre and its width.",
    "gap_estimator": "The particle filter with the BP compensation: the estimate, and the "
                     "gap's position on the path.",
    "offset_command": "The robot's command from the estimate, rate- and "
                      "acceleration-limited, with a watchdog.",
    "servo_sim": "The simulated welding head that obeys the commands.",
    "recorder": "Writes a run bag (MCAP) of the graph's topics.",
    "debug_image": "The annotated frame and markers for RViz and foxglove_bridge, at most "
                   "30 Hz.",
}
SHARED = ("camera", "frames")  # sections every node reads: documented once, at the top
# rclpy's and the launcher's own parameters: set by the launcher, not by a user.
ASIDE = ("use_sim_time", "start_type_description_service", "expect_readers",
         "expect_writers", "qos_overrides")


def describe(module: str, cls: str, params: dict[str, str]) -> list[dict[str, Any]]:
    """Build the node once and list its parameters: name, value, read-only, range,
    description."""
    import importlib
    import tempfile
    from gap_tracking.bagio import BagWriter
    scratch = tempfile.mkdtemp(prefix="gap_tracking_reference_")
    if IN_BAG in params.values():
        with BagWriter(f"{scratch}/in", {topics.IMAGE: topics.IMAGE_TYPE}):
            pass
    params = {k: {OUT_BAG: f"{scratch}/bag", IN_BAG: f"{scratch}/in"}.get(v, v)
              for k, v in params.items()}
    args = ["--ros-args"] + [a for k, v in params.items() for a in ("-p", f"{k}:={v}")]
    rclpy.init(args=args)
    try:
        klass = getattr(importlib.import_module(module), cls)
        node: Node = klass()
        names = sorted(node._parameters)  # noqa: SLF001 (rclpy has no public list of all)
        # What was set here to build the node is shown with its declared default.
        declared = klass.parameters() if hasattr(klass, "parameters") else \
            getattr(sys.modules[module], "PARAMETERS", {})
        out = []
        for name, d in zip(names, node.describe_parameters(names)):
            value = declared[name][0] if name in params else node.get_parameter(name).value
            out.append({"name": name, "value": value,
                        "read_only": d.read_only, "range": _range(d),
                        "doc": d.description})
        node.destroy_node()
        return out
    finally:
        rclpy.try_shutdown()
        shutil.rmtree(scratch, ignore_errors=True)


def _range(d: ParameterDescriptor) -> str:
    if d.integer_range:
        r = d.integer_range[0]
        return f"{r.from_value} .. {r.to_value}"
    if d.floating_point_range:
        r = d.floating_point_range[0]
        return f"{r.from_value:g} .. {r.to_value:g}"
    return ""


def _in_params(node: str, text: str) -> str:
    """A condition on ``node``'s modes (``m.x``) in its parameters' names: a field as the
    parameter it is read from, a property as its own expression."""
    cls = graph.MODES[node]
    params = {f.name: f.metadata.get("param", f.name) for f in dataclasses.fields(cls)}

    def name(match: re.Match[str]) -> str:
        attr = match.group(1)
        if attr in params:
            return params[attr]
        body = ast.parse(textwrap.dedent(inspect.getsource(getattr(cls, attr).fget)))
        return _in_params(node, ast.unparse(body.body[0].body[-1].value))  # type: ignore

    return re.sub(r"\b(?:m|self)\.(\w+)", name, text)


def conditions() -> dict[tuple[str, str, bool], str]:
    """Each endpoint of the graph's table with a condition: the condition, as written in
    gap_tracking/graph.py, in the node's parameter names (``m.run_kf`` shown as
    ``filter.run_kf``)."""
    tree = ast.parse(inspect.getsource(graph))
    table = next(n for n in tree.body if isinstance(n, ast.AnnAssign) and
                 getattr(n.target, "id", "") == "GRAPH")
    out = {}
    for call in table.value.elts:  # type: ignore[union-attr]
        node = ast.literal_eval(call.args[0])
        topic = getattr(topics, call.args[1].attr)
        when = call.args[2] if len(call.args) > 2 else None
        if when is None:
            continue
        text = ast.unparse(when.body if isinstance(when, ast.Lambda) else when)
        out[(node, topic, call.func.id == "_pub")] = _in_params(node, text)
    return out


def _value(v: Any) -> str:
    return f"`{json.dumps(v) if not isinstance(v, str) else repr(v)}`"


def _param_rows(params: list[dict[str, Any]]) -> list[str]:
    rows = ["| parameter | default | range | set while running | description |",
            "|---|---|---|---|---|"]
    for p in params:
        doc = p["doc"].replace("|", "/").replace("\n", " ")
        rows.append(f"| `{p['name']}` | {_value(p['value'])} | {p['range']} | "
                    f"{'no' if p['read_only'] else 'yes'} | {doc} |")
    return rows


def render() -> str:
    """docs/nodes.md."""
    when = conditions()
    described = {name: describe(*spec) for name, spec in NODES.items()}
    lines = ["# Nodes, topics and parameters", "",
             "Generated by `python -m gap_tracking.nodes.node_reference > docs/nodes.md` from the "
             "graph's table (gap_tracking/graph.py) and the nodes' own parameter "
             "declarations; a test checks it is current. Topic names are relative to the "
             "node's namespace. The defaults are the nodes' own, which "
             "config/gap_tracking.yaml states too; \"set while running\": through the "
             "standard parameter services (`ros2 param set`). The live view is in "
             "[views.md](views.md), the deployments in [deployment.md](deployment.md).", "",
             "## Every node: the camera and the frames", "",
             "Under `/**` in the parameter file: every node reads these.", ""]
    shared = [p for p in described["gap_measurement"]
              if p["name"].split(".")[0] in SHARED]
    lines += _param_rows(shared)
    for name, params in described.items():
        lines += ["", f"## `{name}`", "", ROLES[name], ""]
        ends = [e for e in graph.GRAPH if e.node == name]
        if ends:
            lines += ["| topic | type | | when |", "|---|---|---|---|"]
            for e in ends:
                lines.append(f"| `{e.topic}` | {topics.TYPES[e.topic]} | "
                             f"{'publishes' if e.publishes else 'subscribes'} | "
                             f"{when.get((name, e.topic, e.publishes), 'always')} |")
            lines.append("")
        own = [p for p in params if p["name"].split(".")[0] not in SHARED + ASIDE]
        lines += _param_rows(own) if own else ["No parameters of its own."]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.stdout.write(render())
