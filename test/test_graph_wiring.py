"""The graph described once: every node, started in each of its modes, creates exactly the
data endpoints the table in gap_tracking.graph lists for those modes, and the launcher's
readiness comes from the same table."""

from __future__ import annotations

import importlib
import itertools
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from conftest import REPO, BagFactory
from gap_tracking import graph, launch, run_plan, run_spec, topics


def _yaml(v: Any) -> str:
    return json.dumps(v) if not isinstance(v, str) else v


def _cases(**choices: list[Any]) -> list[dict[str, Any]]:
    names = list(choices)
    return [dict(zip(names, combo)) for combo in itertools.product(*choices.values())]


NODE_CASES = {
    "gap_measurement": ("GapMeasurementNode", [{}]),
    "gap_estimator": ("GapEstimatorNode", _cases(**{
        "use_head_position": [True, False], "publish_filters": [True, False],
        "filter.run_kf": [True, False]})),
    "offset_command": ("OffsetCommandNode", _cases(**{
        "command.source": ["path", "deviation"],
        "command.publish_twist": [True, False], "command.publish_offset": [True, False],
        "command.twist_position_gain_per_s": [0.0, 5.0]})),
    "servo_sim": ("ServoSimNode", _cases(**{"servo.input": ["offset", "twist"]})),
}


def _probe(node: str, cls: str, cases: list[dict[str, Any]]) -> list[dict[str, list[str]]]:
    """Build the node class ``cls`` of gap_tracking.nodes.``node`` once per case, in this
    process on a private rclpy Context (each case's parameters as ``-p`` ros args, as
    ``ros2 run`` gives them), and list the data topics it publishes and subscribes."""
    import rclpy
    from rclpy.context import Context
    factory = getattr(importlib.import_module(f"gap_tracking.nodes.{node}"), cls)
    data = {e.topic for e in graph.GRAPH}
    out = []
    for params in cases:
        context = Context()
        rclpy.init(args=["--ros-args", *[a for k, v in params.items()
                                         for a in ("-p", f"{k}:={_yaml(v)}")]],
                   context=context)
        try:
            built = factory(context=context)
            try:
                out.append({"publishes": sorted({p.topic_name for p in built.publishers} & data),
                            "subscribes": sorted({s.topic_name for s in built.subscriptions}
                                                 & data)})
            finally:  # as a process ends it: the looks' worker, a helper node
                built.on_stop()
                built.on_drained()
                built.destroy_node()
        finally:
            rclpy.shutdown(context=context)
    return out


def _expected(node: str, params: dict[str, Any]) -> dict[str, list[str]]:
    ends = graph.endpoints(node, params)
    return {"publishes": sorted(e.topic for e in ends if e.publishes),
            "subscribes": sorted(e.topic for e in ends if not e.publishes)}


@pytest.mark.slow
@pytest.mark.parametrize("node", sorted(NODE_CASES))
def test_each_node_creates_the_endpoints_the_graph_lists(node: str) -> None:
    cls, cases = NODE_CASES[node]
    got = _probe(node, cls, cases)
    assert len(got) == len(cases)
    for params, endpoints in zip(cases, got):
        assert endpoints == _expected(node, params), params


@pytest.mark.slow
def test_the_frame_sources_create_the_endpoints_the_graph_lists(
        scenario_bag: BagFactory) -> None:
    sources = {"camera_replay": ("CameraReplayNode", {"bag": str(scenario_bag("paper_ramp"))}),
               "weld_sim": ("WeldSimNode", {"scenario": "step"})}
    for node, (cls, what) in sources.items():
        cases = [{**what, "lockstep": lock} for lock in (False, True)]
        got = _probe(node, cls, cases)
        assert len(got) == len(cases)
        for params, endpoints in zip(cases, got):
            assert endpoints == _expected(node, params), params


def test_the_graph_and_the_launcher_know_the_same_nodes_and_topics() -> None:
    assert set(graph.NODES) == set(run_spec.NODES)
    assert {e.topic for e in graph.GRAPH} <= set(topics.TYPES)
    with pytest.raises(KeyError, match="not in gap_tracking.graph.GRAPH"):
        graph.creates("gap_measurement", topics.ESTIMATE, True, {})


def _run_params(*argv: str) -> dict[str, dict[str, Any]]:
    from gap_tracking.cli import build_parser
    from gap_tracking.config import load_config
    spec = launch.spec_from_args(build_parser().parse_args(["launch", *argv]))
    return run_plan.plan(spec, load_config(spec.config)).params


def test_readiness_follows_the_table_in_each_mode() -> None:
    """Closed loop on the wall clock: the weld simulation waits for the head and sends no
    probe;
    lock-step open loop: it waits for estimates, the estimator for no head."""
    wall = _run_params("--scenario", "sine")
    assert wall["/weld_sim"]["expect_writers"] == [f"{topics.HEAD_POSITION}:1"]
    assert not any(topics.FRAME_SENT in r for r in wall["/weld_sim"]["expect_readers"])
    assert f"{topics.HEAD_POSITION}:1" in wall["/gap_estimator"]["expect_writers"]
    assert wall["/servo_sim"]["expect_readers"] == [f"{topics.HEAD_POSITION}:2"]
    bag = str(Path(REPO) / "bags")  # any path: nothing is opened
    lock = _run_params("--bag", bag, "--lockstep", "--record", "/tmp/unused")
    assert lock["/camera_replay"]["expect_writers"] == [f"{topics.ESTIMATE}:1"]
    assert f"{topics.HEAD_POSITION}:1" not in lock["/gap_estimator"].get("expect_writers", [])
    assert f"{topics.ESTIMATE}:2" in lock["/gap_estimator"]["expect_readers"]  # + recorder
    assert topics.ESTIMATE_KF in lock["/recorder"]["topics"]
    assert topics.HEAD_POSITION not in lock["/recorder"]["topics"]  # open loop


def test_the_nodes_get_the_weights_the_users_config_means(tmp_path: Path) -> None:
    """One rule for a relative weights path, offline and in the graph: next to the user's
    config file when it is there, else in the default config folder."""
    from gap_tracking.config import load_config, resolve_beside
    (tmp_path / "mine.json").write_text("{}")
    user = tmp_path / "cell.yaml"
    user.write_text("/gap_estimator:\n  ros__parameters:\n    compensator:\n"
                    "      weights: mine.json\n")
    got = _run_params("--config", str(user), "--scenario", "sine")
    assert got["/gap_estimator"]["compensator.weights"] == str(tmp_path / "mine.json")
    assert resolve_beside(load_config(user), "mine.json") == tmp_path / "mine.json"
    default = _run_params("--scenario", "sine")["/gap_estimator"]["compensator.weights"]
    assert Path(default) == resolve_beside(None, "bp_compensator.json") and \
        Path(default).is_file()


def test_the_tracker_file_and_the_launch_file_say_what_the_launcher_does() -> None:
    """config/tracker.yaml sets exactly what ``launch --nodes gap_measurement,gap_estimator,
    offset_command`` sets (its readiness handshake, the weights' absolute path and the
    command the simulated axis obeys aside), and launch/cell.launch.py names only what
    exists: the ``tracker`` executable among the console scripts, parameter files of
    config/ (installed by setup.py, as the launch file itself), and arguments that are the
    launcher's options."""
    import argparse
    import ast
    import glob
    import re
    from gap_tracking.cli import build_parser
    from gap_tracking.param_files import read_yaml
    from gap_tracking.nodes.tracker import TRACKER_NODES
    run = _run_params("--nodes", ",".join(TRACKER_NODES))
    # autostart: the launcher brings the cell's part up itself (its lifecycle manager);
    # tracker.yaml's plain ros2 run activates itself.
    aside = ("expect_readers", "expect_writers", "compensator.weights", "autostart",
             "command.publish_twist", "command.publish_offset")
    launcher = {node: {k: v for k, v in run[f"/{node}"].items() if k not in aside}
                for node in TRACKER_NODES}
    tracker = read_yaml(Path(REPO) / "config" / "tracker.yaml")
    assert tracker["/offset_command"]["autostart"] is True  # no lifecycle manager needed
    assert {node: {k: v for k, v in params.items() if k not in aside}
            for node, params in tracker.items()} == {f"/{node}": params
                                                     for node, params in launcher.items()}
    assert all(not run[f"/{node}"]["autostart"] for node in TRACKER_NODES)  # the manager's
    setup = (Path(REPO) / "setup.py").read_text()
    scripts = dict(re.findall(r'"([\w-]+) = (gap_tracking[\w.]+):main"', setup))
    assert scripts["tracker"] == "gap_tracking.nodes.tracker"
    source = Path(REPO) / "launch" / "cell.launch.py"
    assert str(source.relative_to(REPO)) in glob.glob("launch/*.launch.py", root_dir=REPO)
    tree = ast.parse(source.read_text())
    calls = [n for n in ast.walk(tree) if isinstance(n, ast.Call)]

    def name(call: ast.Call) -> str:
        return getattr(call.func, "id", getattr(call.func, "attr", ""))
    nodes = [{k.arg: k.value for k in c.keywords} for c in calls if name(c) == "Node"]
    assert [ast.literal_eval(kw["executable"]) for kw in nodes] == ["tracker", "debug_image"]
    for kw in nodes:
        assert ast.literal_eval(kw["package"]) == "gap_tracking"
        assert ast.literal_eval(kw["executable"]) in scripts
        assert "name" not in kw  # it would rename every node of the process
    files = {n.value for n in ast.walk(tree)
             if isinstance(n, ast.Constant) and str(n.value).endswith(".yaml")}
    assert files == {"gap_tracking.yaml", "tracker.yaml"}
    assert all((Path(REPO) / "config" / f).is_file() for f in files)
    arguments = {ast.literal_eval(c.args[0]) for c in calls if name(c) == "DeclareLaunchArgument"}
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    options = {o for a in sub.choices["launch"]._actions for o in a.option_strings}
    as_options = {"namespace": "--namespace", "camera": "--config",
                  "debug_image": "--debug-image"}
    assert arguments == set(as_options) and set(as_options.values()) <= options


@pytest.mark.slow
def test_the_node_reference_is_current() -> None:
    """docs/nodes.md is what the nodes and the graph's table say today."""
    proc = subprocess.run([sys.executable, "-m", "gap_tracking.nodes.node_reference"],
                          capture_output=True, text=True, cwd=REPO, timeout=600,
                          env=dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST"))
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout == (Path(REPO) / "docs" / "nodes.md").read_text(), \
        "docs/nodes.md is stale: python -m gap_tracking.nodes.node_reference > docs/nodes.md"
