"""The nodes in a robot cell's ROS graph: namespaces, a part of the graph, other processes.

Real launcher processes and plain rclpy processes standing in for the cell's camera
driver and robot interface, on real DDS (localhost, a fresh domain per test).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import CLI, REPO, BagFactory, fresh_domain, procs_on, run_cli
from gap_tracking.evaluation import load_run

pytestmark = pytest.mark.graph


def _wait_gone(domain: int, timeout_s: float = 30.0) -> None:
    end = time.monotonic() + timeout_s
    while procs_on(domain) and time.monotonic() < end:
        time.sleep(0.2)
    assert not procs_on(domain), "processes left behind"


def test_two_graphs_on_one_domain_under_two_namespaces_do_not_cross(
        scenario_bag: BagFactory, tmp_path: Path) -> None:
    """Two lock-step replays of different bags at once, one DDS domain, two namespaces:
    each run equals its own offline result, frame by frame."""
    domain = fresh_domain()
    bags = {"cell_a": scenario_bag("paper_ramp"), "cell_b": scenario_bag("step", 3005)}
    runs = {}
    for ns, bag in bags.items():
        runs[ns] = subprocess.Popen(
            [*CLI, "launch", "--bag", str(bag), "--lockstep", "--rate", "0", "--namespace", ns,
             "--domain-id", str(domain), "--record", str(tmp_path / ns)],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=REPO)
    try:
        outputs = {ns: p.communicate(timeout=300)[0] for ns, p in runs.items()}
    finally:
        for p in runs.values():
            if p.poll() is None:
                p.kill()
                p.wait()
    _wait_gone(domain)
    for ns, bag in bags.items():
        assert runs[ns].returncode == 0, outputs[ns][-3000:]
        assert f"in namespace /{ns}" in outputs[ns] and " 0 dropped" in outputs[ns]
        run_cli("offline", bag, "--out", tmp_path / f"{ns}_offline", "--quiet", check=True)
        graph, offline = load_run(tmp_path / ns), load_run(tmp_path / f"{ns}_offline")
        assert np.array_equal(graph.stamps_ns, offline.stamps_ns), ns
        for name in ("measured", "pf", "pf_bp"):
            assert np.array_equal(graph.methods[name], offline.methods[name],
                                  equal_nan=True), (ns, name)


CELL_PROBE = """
import json, sys, time
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped
from sensor_msgs.msg import Image
from gap_tracking.camera.renderer import IrCameraRenderer
from gap_tracking.config import load_config

ns, deviation_mm = sys.argv[1], float(sys.argv[2])
rclpy.init()
node = rclpy.create_node("cell_probe")  # the camera driver and the robot interface
cmds, root_cmds, names = [], [], set()
node.create_subscription(PointStamped, f"/{ns}/welding_head/cmd_offset",
                         lambda m: cmds.append(m.point.y), 1000)
node.create_subscription(PointStamped, "/welding_head/cmd_offset",
                         lambda m: root_cmds.append(m.point.y), 1000)
node.create_subscription(DiagnosticArray, "/diagnostics",
                         lambda m: names.update(s.name for s in m.status), 10)
pub = node.create_publisher(Image, f"/{ns}/camera/ir/image_raw", 1000)
end = time.monotonic() + 30.0
while pub.get_subscription_count() < 1 and time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.05)
time.sleep(0.5)
cfg = load_config()
renderer = IrCameraRenderer(cfg.camera, cfg.renderer, 7)
for k in range(600):
    frame = renderer.render(deviation_mm)
    img = Image(height=frame.shape[0], width=frame.shape[1], encoding="mono8",
                step=frame.shape[1], data=frame.tobytes())
    ns_now = time.time_ns()  # a live camera stamps each frame at its exposure
    img.header.stamp.sec, img.header.stamp.nanosec = divmod(ns_now, 1_000_000_000)
    img.header.frame_id = "ir_camera_optical_frame"
    pub.publish(img)
    rclpy.spin_once(node, timeout_sec=0.002)
end = time.monotonic() + 2.0
while time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.05)
print(json.dumps({"cmds": len(cmds), "last_mm": cmds[-1] * 1e3 if cmds else None,
                  "root": len(root_cmds), "names": sorted(names)}), flush=True)
node.destroy_node()
rclpy.try_shutdown()
"""


def test_the_cells_part_of_the_graph_runs_beside_a_camera_and_a_robot_until_stopped(
        tmp_path: Path) -> None:
    """``launch --nodes measurement,estimator,command --namespace``: a plain rclpy process
    (the camera driver and the robot interface) feeds live frames and gets setpoints on the
    namespaced topics, nothing on the root ones; diagnostics carry the namespace; SIGINT
    ends every process with exit 0."""
    domain = fresh_domain()
    launch = subprocess.Popen(
        [*CLI, "launch", "--nodes", "gap_measurement,gap_estimator,offset_command",
         "--namespace", "cell3", "--domain-id", str(domain), "--discovery", "localhost"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=REPO)
    try:
        env_probe = subprocess.run(
            [sys.executable, "-c", CELL_PROBE, "cell3", "0.1"], capture_output=True, text=True,
            timeout=120, env={**os.environ, "ROS_DOMAIN_ID": str(domain),
                              "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"})
        assert launch.poll() is None, "the launcher stopped before it was told to"
        launch.send_signal(signal.SIGINT)
        out = launch.communicate(timeout=60)[0]
    finally:
        if launch.poll() is None:
            launch.kill()
            launch.wait()
    _wait_gone(domain)
    assert env_probe.returncode == 0, env_probe.stderr[-3000:]
    got = json.loads(env_probe.stdout.strip().splitlines()[-1])
    assert launch.returncode == 0, out[-3000:]
    assert "running until SIGINT / SIGTERM" in out and "in namespace /cell3" in out
    assert got["cmds"] >= 300 and got["root"] == 0
    assert abs(got["last_mm"] - 0.1) < 0.05, got  # the head is sent onto the gap
    assert "cell3/offset_command: offset command" in got["names"]
    assert any(n.startswith("cell3/gap_measurement: ") for n in got["names"])


@pytest.mark.parametrize("args, expected", [
    (["--nodes", "gap_measurement,teleport"], "--nodes 'gap_measurement,teleport'"),
    (["--nodes", "gap_estimator", "--bag", "x"], "need camera_replay in --nodes"),
    (["--namespace", "2cell", "--scenario", "sine"], "--namespace '2cell'"),
    (["--discovery", "internet"], "invalid choice: 'internet'"),
])
def test_bad_cell_arguments_are_one_line_and_exit_2(args: list[str], expected: str) -> None:
    proc = run_cli("launch", *args)
    assert proc.returncode == 2 and expected in proc.stderr, proc.stderr
