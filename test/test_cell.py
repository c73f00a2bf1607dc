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

from conftest import (AWAIT_READY, CLI, REPO, BagFactory, expect_writers, fresh_domain,
                      probe_beside_node, procs_on, real_time_capable, run_cli)
from gap_tracking import topics, wire
from gap_tracking.bagio import BagReader
from gap_tracking.evaluation import load_run

pytestmark = pytest.mark.graph


def _interrupt(launch: subprocess.Popen) -> str:
    """SIGINT to a launcher (as a cell's supervisor stops it); its output once ended."""
    launch.send_signal(signal.SIGINT)
    return launch.communicate(timeout=60)[0]


def _reap(*procs: subprocess.Popen | None) -> None:
    """Kill whatever is still running (a failed test leaves nothing behind)."""
    for p in procs:
        if p is not None and p.poll() is None:
            p.kill()
            p.wait()


def _realtime_allowed() -> bool:
    from gap_tracking.realtime import realtime_refused
    from gap_tracking.run_plan import RT_PRIORITY
    return realtime_refused(RT_PRIORITY) is None


def _until_active(launch: subprocess.Popen) -> list[str]:
    """The launcher's lines until its lifecycle manager has said whether the cell's nodes
    are active (or the launcher ended); a camera driver's frames before it are dropped."""
    assert launch.stdout is not None
    seen = []
    for line in launch.stdout:
        seen.append(line)
        if "lifecycle_manager:" in line:
            break
    return seen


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
        _reap(*runs.values())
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


CELL_PROBE = AWAIT_READY + """
import json, math, sys, time
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, PoseWithCovarianceStamped
from rclpy.qos import QoSProfile, qos_profile_sensor_data
from sensor_msgs.msg import Image
from visualization_msgs.msg import MarkerArray
from gap_tracking.camera.renderer import IrCameraRenderer
from gap_tracking.config import load_config

ns, deviation_mm, driver = sys.argv[1], float(sys.argv[2]), sys.argv[3]
FRAMES = 1500
rclpy.init()
node = rclpy.create_node("cell_probe")  # the camera driver and the robot interface
cmds, root_cmds, names, measured = [], [], set(), []
node.create_subscription(PointStamped, f"/{ns}/gap/measurement",
                         lambda m: measured.append(not math.isnan(m.point.y)), 1000)
frames, covariances, debug, markers = set(), [], [], []
node.create_subscription(PointStamped, f"/{ns}/gap/measurement",
                         lambda m: frames.add(m.header.frame_id), 1000)
node.create_subscription(PoseWithCovarianceStamped, f"/{ns}/gap/estimate",
                         lambda m: covariances.append(list(m.pose.covariance)), 1000)
node.create_subscription(Image, f"/{ns}/gap/debug_image",
                         lambda m: debug.append((time.monotonic(), m.encoding, m.width)), 10)
node.create_subscription(MarkerArray, f"/{ns}/gap/markers",
                         lambda m: markers.append(sorted(k.ns for k in m.markers
                                                         if k.action == k.ADD)), 10)
node.create_subscription(PointStamped, f"/{ns}/welding_head/cmd_offset",
                         lambda m: cmds.append(m.point.y), 1000)
node.create_subscription(PointStamped, "/welding_head/cmd_offset",
                         lambda m: root_cmds.append(m.point.y), 1000)
node.create_subscription(DiagnosticArray, "/diagnostics",
                         lambda m: names.update(s.name for s in m.status), 10)
# A driver's publisher as it comes: the sensor-data profile (BEST_EFFORT, 5 deep), or
# RELIABLE with a deep queue.
qos = qos_profile_sensor_data if driver == "best_effort" else QoSProfile(depth=1000)
pub = node.create_publisher(Image, f"/{ns}/camera/ir/image_raw", qos)
# The launcher tells the measurement to expect a camera's writer: it says when it has it.
await_ready(node, ["gap_measurement"], pub, topic=f"/{ns}/gap_tracking/ready")
cfg = load_config()
renderer = IrCameraRenderer(cfg.camera, cfg.renderer, 7)
# A driver only publishes: the frames rendered before, sent one every 2 ms (500 frames/s).
rendered = [renderer.render(deviation_mm).tobytes() for _ in range(FRAMES)]
H, W = cfg.camera.height_px, cfg.camera.width_px
start = time.monotonic()
for k, data in enumerate(rendered):
    while time.monotonic() < start + 0.002 * k:
        rclpy.spin_once(node, timeout_sec=0.0005)
    img = Image(height=H, width=W, encoding="mono8", step=W, data=data)
    ns_now = time.time_ns()  # a live camera stamps each frame at its exposure
    img.header.stamp.sec, img.header.stamp.nanosec = divmod(ns_now, 1_000_000_000)
    img.header.frame_id = "ir_camera_optical_frame"
    pub.publish(img)
fed_s = time.monotonic() - start
end = time.monotonic() + 2.0
while time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.05)
# The debug images a second while the frames came (they come only with frames).
debug_hz = sum(1 for t, _, _ in debug if t <= start + fed_s + 0.1) / (fed_s + 0.1)
print(json.dumps({"cmds": len(cmds), "last_mm": cmds[-1] * 1e3 if cmds else None,
                  "root": len(root_cmds), "names": sorted(names),
                  "measured": sum(measured), "frames": sorted(frames),
                  "covariance": covariances[-1] if covariances else None,
                  "debug": len(debug), "debug_hz": debug_hz,
                  "debug_encoding": debug[-1][1] if debug else None,
                  "markers": markers[-1] if markers else None}), flush=True)
node.destroy_node()
rclpy.try_shutdown()
"""


@pytest.mark.parametrize("driver", ["best_effort", "reliable"])
def test_the_cells_part_of_the_graph_runs_beside_a_camera_and_a_robot_until_stopped(
        tmp_path: Path, driver: str) -> None:
    """``launch --nodes measurement,estimator,command --namespace``, no parameter file: a
    plain rclpy process (the camera driver, publishing BEST_EFFORT with the sensor-data
    profile or RELIABLE, stamping on the system clock, and the robot interface) has >= 90 %
    of its 1500 frames (500 a second) measured and gets setpoints on the namespaced topics,
    nothing on the root ones; diagnostics carry the namespace; SIGINT ends every process
    with exit 0."""
    domain = fresh_domain()
    launch = subprocess.Popen(
        [*CLI, "launch", "--nodes", "gap_measurement,gap_estimator,offset_command",
         "--namespace", "cell3", "--domain-id", str(domain), "--discovery", "localhost",
         "--report", str(tmp_path / "report.json")],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=REPO)
    try:
        said = _until_active(launch)
        assert "active" in said[-1], "".join(said)[-3000:]
        env_probe = subprocess.run(
            [sys.executable, "-c", CELL_PROBE, "cell3", "0.1", driver], capture_output=True,
            text=True, timeout=120, env={**os.environ, "ROS_DOMAIN_ID": str(domain),
                                         "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"})
        assert launch.poll() is None, "the launcher stopped before it was told to"
        out = "".join(said) + _interrupt(launch)
    finally:
        _reap(launch)
    _wait_gone(domain)
    assert env_probe.returncode == 0, env_probe.stderr[-3000:]
    got = json.loads(env_probe.stdout.strip().splitlines()[-1])
    assert launch.returncode == 0, out[-3000:]
    assert "running until SIGINT / SIGTERM" in out and "in namespace /cell3" in out
    # Real-time by default beside a cell's camera, where allowed: the tracker takes its
    # frames in time (skipped as too old otherwise: stale_frames in the report).
    assert out.splitlines()[0].startswith("launch: real-time scheduling") or \
        not _realtime_allowed(), out.splitlines()[0]
    measurement = json.loads((tmp_path / "report.json").read_text())["nodes"]["gap_measurement"]
    assert got["measured"] >= 1350, (got, measurement)  # 90 % of the 1500 frames
    # REP 103: the deviation is y in the seam frame (x along the weld, y across), not in
    # the camera's optical frame; the estimate's axes that are not estimated are unknown.
    assert got["frames"] == ["gap_seam"], got["frames"]
    cov = got["covariance"]
    assert cov[7] < 1e-6 and all(cov[i] == 1e6 for i in (0, 14, 21, 28, 35))
    # The annotated frame and the markers for RViz, at most 30 a second.
    assert got["debug"] >= 2 and 1.0 <= got["debug_hz"] <= 60.0, got
    assert got["debug_encoding"] == "bgr8" and got["markers"] is not None, got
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


# Prepended to the probes below: wait until the node under test is matched and serves.
PATH_WRITER = expect_writers(None, "/gap/path_position:1")  # the probe's
# The command node's services ready and its path-position link matched at both ends (the
# node started with expect_writers /gap/path_position:1 says so once active).
WAIT_FOR_NODE = AWAIT_READY + """
import time
import rclpy

def wait_for(node, pub, *clients, active=True):
    end = time.monotonic() + 30.0
    while not all(c.service_is_ready() for c in clients) and time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
    if active:
        await_ready(node, ["offset_command"], pub)
"""


LIVE_PARAMS_PROBE = WAIT_FOR_NODE + """
import json, time
import numpy as np
import rclpy
from geometry_msgs.msg import PointStamped
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter

rclpy.init()
node = rclpy.create_node("tuning_probe")
setpoints = []
node.create_subscription(PointStamped, "/welding_head/cmd_offset", lambda m: setpoints.append(
    (m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, m.point.y * 1e3)), 5000)
pub = node.create_publisher(PointStamped, "/gap/path_position", 5000)
client = node.create_client(SetParameters, "/offset_command/set_parameters")
wait_for(node, pub, client)

def set_param(name, value):
    req = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
    future = client.call_async(req)
    rclpy.spin_until_future_complete(node, future, timeout_sec=10.0)
    r = future.result().results[0]
    return {"ok": r.successful, "reason": r.reason}

def feed(first, last):  # the gap runs away at 2 mm/s, one frame a millisecond (frame time)
    for k in range(first, last):
        msg = PointStamped()
        msg.header.stamp.sec, msg.header.stamp.nanosec = 1, k * 1_000_000
        msg.point.y = 2e-3 * k * 1e-3
        pub.publish(msg)
        if k % 20 == 0:
            rclpy.spin_once(node, timeout_sec=0.001)

feed(0, 400)
answers = {"slow": set_param("command.max_velocity_mm_s", 1.0),
           "negative": set_param("command.max_velocity_mm_s", -1.0),
           "read_only": set_param("command.source", "deviation"),
           "jump": set_param("command.max_offset_mm", 0.0)}
feed(400, 900)
end = time.monotonic() + 2.0
while time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.05)
t, y = np.array(setpoints).T
def rate(lo, hi):
    sel = (t >= 1 + lo * 1e-3) & (t < 1 + hi * 1e-3)
    return float(np.polyfit(t[sel], y[sel], 1)[0]) if sel.sum() > 10 else None
print(json.dumps({"answers": answers, "before_mm_s": rate(200, 400),
                  "after_mm_s": rate(500, 900), "n": len(setpoints)}), flush=True)
node.destroy_node()
rclpy.try_shutdown()
"""


def test_a_command_limit_set_mid_run_from_another_process_is_obeyed_from_the_next_frame(
        ) -> None:
    """The standard parameter service of offset_command: a live limit is taken and obeyed
    at once; an out-of-range value, a read-only parameter and a travel limit inside which the
    setpoint no longer lies are refused with the reason, and change nothing."""
    probe = probe_beside_node("gap_tracking.nodes.offset_command",
                              ["-p", "command.publish_twist:=false", "-p", "autostart:=true",
                               *PATH_WRITER], LIVE_PARAMS_PROBE)
    assert probe.returncode == 0, probe.stderr[-3000:]
    got = json.loads(probe.stdout.strip().splitlines()[-1])
    answers = got["answers"]
    assert answers["slow"]["ok"], answers
    assert not answers["negative"]["ok"] and "max_velocity_mm_s" in answers["negative"]["reason"]
    assert not answers["read_only"]["ok"] and "read-only" in answers["read_only"]["reason"]
    assert not answers["jump"]["ok"] and "would jump" in answers["jump"]["reason"]
    assert 1.5 < got["before_mm_s"] < 2.5, got  # tracking the 2 mm/s gap
    assert 0.5 < got["after_mm_s"] <= 1.0 + 1e-6, got  # the new limit, nothing faster


LIFECYCLE_PROBE = WAIT_FOR_NODE + """
import json, time
import rclpy
from geometry_msgs.msg import PointStamped, TwistStamped
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from std_srvs.srv import SetBool

rclpy.init()
node = rclpy.create_node("lifecycle_probe")  # a lifecycle manager, as nav2's would be
twists = []
node.create_subscription(TwistStamped, "/welding_head/cmd_twist",
                         lambda m: twists.append(m.twist.linear.y), 5000)
pub = node.create_publisher(PointStamped, "/gap/path_position", 5000)
change = node.create_client(ChangeState, "/offset_command/change_state")
get = node.create_client(GetState, "/offset_command/get_state")
enable = node.create_client(SetBool, "/offset_command/enable")
wait_for(node, pub, change, get, enable, active=False)  # it starts unconfigured

def call(client, request):
    future = client.call_async(request)
    rclpy.spin_until_future_complete(node, future, timeout_sec=10.0)
    return future.result()

def state():
    return call(get, GetState.Request()).current_state.label

def transition(tid):
    return call(change, ChangeState.Request(transition=Transition(id=tid))).success

k = [0]
def feed(n):  # the gap 0.3 mm away; frames 1 ms apart in frame time
    for _ in range(n):
        msg = PointStamped()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(10**9 + k[0] * 10**6, 10**9)
        msg.point.y = 0.3e-3
        pub.publish(msg)
        k[0] += 1
        rclpy.spin_once(node, timeout_sec=0.0005)
    end = time.monotonic() + 0.5
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.02)

log = {"start": state()}
feed(100); log["unconfigured_cmds"] = len(twists)
log["configure"] = transition(Transition.TRANSITION_CONFIGURE); log["after_configure"] = state()
feed(100); log["inactive_cmds"] = len(twists)
log["activate"] = transition(Transition.TRANSITION_ACTIVATE); log["after_activate"] = state()
await_ready(node, ["offset_command"], pub)  # active: its link matched at both ends
feed(200); log["active_cmds"] = len(twists) - log["inactive_cmds"]
log["max_active_mm_s"] = max(abs(v) for v in twists) * 1e3 if twists else 0.0
n = len(twists)
log["deactivate"] = transition(Transition.TRANSITION_DEACTIVATE)
log["after_deactivate"] = state()
end = time.monotonic() + 0.3
while time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.02)
log["deactivation_cmds"] = twists[n:]
n = len(twists); feed(100); log["deactivated_cmds"] = len(twists) - n
log["enable"] = call(enable, SetBool.Request(data=True)).success; log["after_enable"] = state()
n = len(twists); feed(100); log["enabled_cmds"] = len(twists) - n
print(json.dumps(log), flush=True)
node.destroy_node()
rclpy.try_shutdown()
"""


def test_offset_command_is_a_managed_node_that_commands_motion_only_while_active() -> None:
    """Driven through lifecycle_msgs services from a plain rclpy process: nothing while
    unconfigured or inactive; motion while active; deactivation sends a zero velocity, then
    silence; ``~/enable`` true activates again."""
    probe = probe_beside_node("gap_tracking.nodes.offset_command",
                              ["-p", "command.publish_offset:=false", *PATH_WRITER],
                              LIFECYCLE_PROBE)
    assert probe.returncode == 0, probe.stderr[-3000:]
    log = json.loads(probe.stdout.strip().splitlines()[-1])
    assert log["start"] == "unconfigured" and log["unconfigured_cmds"] == 0, log
    assert log["configure"] and log["after_configure"] == "inactive", log
    assert log["inactive_cmds"] == 0, log
    assert log["activate"] and log["after_activate"] == "active", log
    assert log["active_cmds"] >= 150 and log["max_active_mm_s"] > 1.0, log
    assert log["deactivate"] and log["after_deactivate"] == "inactive", log
    # At rest: the rest command, and at most one of the watchdog's hold commands (zero
    # velocity too: no estimate had come for 0.5 s) still in flight on a loaded machine
    # (it was there once in CI); then nothing while fed.
    assert log["deactivation_cmds"] in ([0.0], [0.0, 0.0]), log
    assert log["deactivated_cmds"] == 0, log
    assert log["enable"] and log["after_enable"] == "active" and log["enabled_cmds"] > 50, log


STOP_PROBE = WAIT_FOR_NODE + """
import json, os, signal, sys, time
import rclpy
from geometry_msgs.msg import PointStamped

rclpy.init()
node = rclpy.create_node("stop_probe")
offsets = []  # (written: DDS source timestamp, s; offset, m)
node.create_subscription(PointStamped, "/welding_head/cmd_offset",
                         lambda m, info: offsets.append((info["source_timestamp"] * 1e-9,
                                                         m.point.y)), 5000)
pub = node.create_publisher(PointStamped, "/gap/path_position", 5000)
wait_for(node, pub)
start = time.time_ns()
for k in range(300):  # the gap moving at 4 mm/s, stamped on the system clock: a live camera
    msg = PointStamped()
    now = time.time_ns()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(now, 10**9)
    msg.point.y = 4e-3 * (now - start) * 1e-9
    pub.publish(msg)
    rclpy.spin_once(node, timeout_sec=0.001)
stopped = time.time()
os.kill(int(sys.argv[1]), signal.SIGINT)  # stopped while moving, long before the watchdog
end = time.monotonic() + 1.5  # the node drains for 0.3 s, its watchdog would trip at 0.05
while time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.02)
moving = sum(1 for (_, y), (_, y0) in zip(offsets[1:], offsets) if y != y0)
after = [y for t, y in offsets if t > stopped]
print(json.dumps({"moving": moving, "after": after}), flush=True)
node.destroy_node()
rclpy.try_shutdown()
"""


def test_a_stopped_command_node_commands_nothing_after_its_rest_command() -> None:
    """SIGINT while the head is moving: every setpoint written after the stop is the one
    the rest command holds; nothing the node does while it drains (an estimate still in
    its queue, the watchdog's braking) moves it on."""
    domain = fresh_domain()
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    node = subprocess.Popen([sys.executable, "-m", "gap_tracking.nodes.offset_command",
                             "--ros-args", "-p", "autostart:=true", *PATH_WRITER], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    try:
        probe = subprocess.run([sys.executable, "-c", STOP_PROBE, str(node.pid)], env=env,
                               capture_output=True, text=True, timeout=60, cwd=REPO)
        log, _ = node.communicate(timeout=30)
    finally:
        if node.poll() is None:
            os.killpg(node.pid, signal.SIGKILL)
            node.wait()
    assert probe.returncode == 0, probe.stderr[-3000:]
    got = json.loads(probe.stdout.strip().splitlines()[-1])
    assert got["moving"] > 100, (got, log[-2000:])  # it was tracking when stopped
    # The rest command and nothing else (a second one only from on_shutdown, the same).
    assert got["after"] and len(set(got["after"])) == 1, (got["after"], log[-2000:])
    assert node.returncode == 0 and not procs_on(domain), log[-2000:]


DEADLINE_PROBE = WAIT_FOR_NODE + """
import json, time
import rclpy
from geometry_msgs.msg import PointStamped
from rclpy.duration import Duration
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.qos import QoSProfile
from std_srvs.srv import SetBool

rclpy.init()
node = rclpy.create_node("robot_interface_probe")
missed, got = [], []
qos = QoSProfile(depth=10)
qos.deadline = Duration(seconds=0.1)  # the robot side wants a setpoint every 100 ms
node.create_subscription(
    PointStamped, "/welding_head/cmd_offset", lambda m: got.append(time.monotonic()), qos,
    event_callbacks=SubscriptionEventCallbacks(
        deadline=lambda e: missed.append(time.monotonic())))
pub = node.create_publisher(PointStamped, "/gap/path_position", 5000)
enable = node.create_client(SetBool, "/offset_command/enable")
wait_for(node, pub, enable)
for k in range(300):
    msg = PointStamped()
    msg.header.stamp.sec, msg.header.stamp.nanosec = 1, k * 1_000_000
    msg.point.y = 0.1e-3
    pub.publish(msg)
    rclpy.spin_once(node, timeout_sec=0.001)
end = time.monotonic() + 0.5
while time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.01)
first = got[0] if got else time.monotonic()
before = len([t for t in missed if t > first + 0.05])  # the watchdog holds, every 5 ms
future = enable.call_async(SetBool.Request(data=False))  # now the command node falls silent
rclpy.spin_until_future_complete(node, future, timeout_sec=10.0)
silent = time.monotonic()
while time.monotonic() < silent + 0.6:
    rclpy.spin_once(node, timeout_sec=0.01)
print(json.dumps({"commands": len(got), "missed_before": before,
                  "missed_after": len([t for t in missed if t > silent])}), flush=True)
node.destroy_node()
rclpy.try_shutdown()
"""


def test_a_robot_side_with_a_requested_deadline_learns_that_the_command_node_fell_silent(
        ) -> None:
    """command.deadline_s offers a QoS deadline on the commands: a subscriber that requests
    one matches, hears no miss while setpoints flow (also while the watchdog holds), and gets
    requested-deadline-missed events once the command node is deactivated."""
    probe = probe_beside_node("gap_tracking.nodes.offset_command",
                              ["-p", "autostart:=true", "-p", "command.deadline_s:=0.05",
                               *PATH_WRITER], DEADLINE_PROBE)
    assert probe.returncode == 0, probe.stderr[-3000:]
    got = json.loads(probe.stdout.strip().splitlines()[-1])
    assert got["commands"] >= 250 and got["missed_before"] == 0, got
    assert got["missed_after"] >= 3, got  # 0.6 s of silence, a 100 ms deadline


class _Netns:
    """Two network namespaces joined by a veth pair (link-local addresses only), removed
    on exit; ``ok`` is False (with ``why``) where namespaces cannot be made here."""

    def __init__(self, tag: str) -> None:
        self.names = (f"{tag}cam", f"{tag}rob")
        self.addresses = ("169.254.77.1", "169.254.77.2")
        self.ok, self.why = True, ""

    def _ip(self, *args: str) -> None:
        subprocess.run(["ip", *args], check=True, capture_output=True, text=True, timeout=10)

    def __enter__(self) -> "_Netns":
        cam, rob = self.names
        try:
            for ns in self.names:
                self._ip("netns", "add", ns)
            self._ip("link", "add", f"{cam}0", "type", "veth", "peer", "name", f"{rob}0")
            for ns, dev, addr in ((cam, f"{cam}0", self.addresses[0]),
                                  (rob, f"{rob}0", self.addresses[1])):
                self._ip("link", "set", dev, "netns", ns)
                self._ip("-n", ns, "addr", "add", f"{addr}/30", "dev", dev)
                self._ip("-n", ns, "link", "set", dev, "up", "multicast", "on")
                self._ip("-n", ns, "link", "set", "lo", "up")
                self._ip("-n", ns, "route", "add", "224.0.0.0/4", "dev", dev)
        except (OSError, subprocess.SubprocessError) as exc:
            self.ok = False
            detail = getattr(exc, "stderr", "") or str(exc)
            self.why = f"network namespaces cannot be made here: {detail.strip()}"
        return self

    def __exit__(self, *exc: object) -> None:
        for ns in self.names:  # deleting a namespace deletes its end of the veth pair
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=10)

    def rx_bytes(self, which: int) -> int:
        """Bytes received so far on namespace ``which``'s end of the link."""
        out = subprocess.run(["ip", "-n", self.names[which], "-j", "-s", "link", "show",
                              "dev", f"{self.names[which]}0"], check=True, capture_output=True,
                             text=True, timeout=10).stdout
        return int(json.loads(out)[0]["stats64"]["rx"]["bytes"])

    def cmd(self, which: int, *argv: str) -> list[str]:
        """``argv`` run inside namespace ``which`` (0: camera PC, 1: robot PC)."""
        return ["ip", "netns", "exec", self.names[which], *argv]


def test_the_graph_split_over_two_hosts_joined_by_a_link_drops_no_frame(
        scenario_bag: BagFactory, tmp_path: Path, chain_frames_per_s: float) -> None:
    """A "camera PC" (replay + measurement) and a "robot PC" (estimator + command + servo +
    recorder) in two network namespaces joined by a veth pair, DDS over UDP between them
    (subnet discovery, each the other's static peer): the real-time replay of 2000 frames
    reaches the robot PC complete, every frame estimated and commanded. On a machine too
    slow for 1000 frames/s (``real_time_capable``: there 5 of 2000 measurements were lost)
    the replay runs at half rate: the two hosts' wiring is what is tested."""
    rate = "1" if real_time_capable(chain_frames_per_s) else "0.5"
    bag = scenario_bag("step", 3006)
    domain = fresh_domain()
    with _Netns(f"gt{os.getpid() % 10000}") as net:
        if not net.ok:
            pytest.skip(net.why)
        env = {**os.environ, "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}  # no shared memory:
        common = ["--domain-id", str(domain), "--discovery", "subnet"]  # as between hosts
        robot = subprocess.Popen(
            net.cmd(1, *CLI, "launch", "--nodes", "gap_estimator,offset_command,servo_sim",
                    "--mode", "replay", "--static-peers", net.addresses[0],
                    "--record", str(tmp_path / "robot_pc"), *common),
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env, cwd=REPO)
        camera = None
        try:
            # The replay starts once the robot PC's estimator and recorder have matched
            # every writer they read, the camera PC's included (they say so on
            # /gap_tracking/ready): a writer that has matched its reader does not know
            # whether the reader has matched it, and what it sends before is lost.
            camera = subprocess.run(
                net.cmd(0, *CLI, "launch", "--nodes", "camera_replay,gap_measurement",
                        "--bag", str(bag), "--rate", rate, "--static-peers", net.addresses[1],
                        "--wait-for", "/gap/measurement:2", "--wait-ready",
                        "gap_estimator,recorder", "--report", str(tmp_path / "camera_pc.json"),
                        *common),  # estimator + recorder
                capture_output=True, text=True, env=env, cwd=REPO, timeout=180)
            # The last estimates and commands cross the link: until it is quiet (200 ms
            # without a byte beyond discovery's chatter), at most 5 s.
            crossed, end = net.rx_bytes(1), time.monotonic() + 5.0
            while time.monotonic() < end:
                time.sleep(0.2)
                before, crossed = crossed, net.rx_bytes(1)
                if crossed - before < 2000:
                    break
            robot_out = _interrupt(robot)
        finally:
            _reap(robot)
        _wait_gone(domain)
    assert camera is not None and camera.returncode == 0, camera.stdout[-3000:] + \
        camera.stderr[-2000:]
    assert robot.returncode == 0, robot_out[-3000:]
    report = json.loads((tmp_path / "camera_pc.json").read_text())
    assert report["nodes"]["camera_replay"]["replay"]["sent"] == 2000
    assert report["nodes"]["gap_measurement"]["counts"]["frames"] == 2000
    assert crossed > 2000 * 100, crossed  # every measurement came over the veth link
    with BagReader(tmp_path / "robot_pc") as run:
        stamps = {t: {wire.stamp_of(m.raw) for m in run.messages([t])}
                  for t in (topics.MEASUREMENT, topics.ESTIMATE, topics.CMD_SENT)}
    for t, got in stamps.items():
        assert len(got) == 2000, (t, len(got))


MANAGER_PROBE = AWAIT_READY + """
import json, sys, time
import rclpy
from geometry_msgs.msg import PoseWithCovarianceStamped
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import Image
from gap_tracking.camera.renderer import IrCameraRenderer
from gap_tracking.config import load_config

ns = sys.argv[1]
rclpy.init()
node = rclpy.create_node("lifecycle_manager_probe")  # as a cell's lifecycle manager
stamps = []
node.create_subscription(PoseWithCovarianceStamped, f"/{ns}/gap/estimate",
                         lambda m: stamps.append(m.header.stamp.sec * 10**9
                                                 + m.header.stamp.nanosec), 1000)
pub = node.create_publisher(Image, f"/{ns}/camera/ir/image_raw", qos_profile_sensor_data)

def call(client, request):
    future = client.call_async(request)
    rclpy.spin_until_future_complete(node, future, timeout_sec=10.0)
    return future.result()

names = ["gap_measurement", "gap_estimator", "offset_command"]
get = {n: node.create_client(GetState, f"/{ns}/{n}/get_state") for n in names}
end = time.monotonic() + 60
while not all(c.service_is_ready() for c in get.values()) and time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.1)
await_ready(node, ["gap_measurement"], pub, topic=f"/{ns}/gap_tracking/ready")
states = {n: call(c, GetState.Request()).current_state.label for n, c in get.items()}
cfg = load_config()
renderer = IrCameraRenderer(cfg.camera, cfg.renderer, 9)

def feed(n):
    sent = []
    for _ in range(n):
        frame = renderer.render(0.05)
        img = Image(height=frame.shape[0], width=frame.shape[1], encoding="mono8",
                    step=frame.shape[1], data=frame.tobytes())
        ns_now = time.time_ns()
        img.header.stamp.sec, img.header.stamp.nanosec = divmod(ns_now, 10**9)
        pub.publish(img)
        sent.append(ns_now)
        rclpy.spin_once(node, timeout_sec=0.002)
    end = time.monotonic() + 1.0
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
    return sent

before = set(feed(300))
change = node.create_client(ChangeState, f"/{ns}/gap_estimator/change_state")
ok = call(change, ChangeState.Request(transition=Transition(id=Transition.TRANSITION_DEACTIVATE)))
after_state = call(get["gap_estimator"], GetState.Request()).current_state.label
after = set(feed(300))
estimated = set(stamps)
print(json.dumps({"states": states, "deactivated": bool(ok.success), "after": after_state,
                  "before": len(before & estimated), "while_inactive": len(after & estimated)}),
      flush=True)
node.destroy_node()
rclpy.try_shutdown()
"""


def test_a_lifecycle_manager_sees_the_tracker_active_and_can_stop_the_estimates() -> None:
    """The cell's part (``launch --nodes``), asked from another process as a lifecycle
    manager would (lifecycle_msgs services): measurement, estimator and command answer
    ``active``; after ``deactivate`` of the estimator it answers ``inactive`` and publishes
    no /gap/estimate for the frames that follow, while before it estimated them."""
    domain = fresh_domain()
    launch = subprocess.Popen(
        [*CLI, "launch", "--nodes", "gap_measurement,gap_estimator,offset_command",
         "--namespace", "cell4", "--domain-id", str(domain), "--discovery", "localhost",
         "--no-debug-image"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        cwd=REPO)
    try:
        said = _until_active(launch)  # brought up by the launcher's lifecycle manager
        assert said[-1].rstrip().endswith(
            "gap_measurement, gap_estimator, offset_command active"), "".join(said)[-3000:]
        probe = subprocess.run(
            [sys.executable, "-c", MANAGER_PROBE, "cell4"], capture_output=True, text=True,
            timeout=180, env={**os.environ, "ROS_DOMAIN_ID": str(domain),
                              "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"})
        out = _interrupt(launch)
    finally:
        _reap(launch)
    _wait_gone(domain)
    assert probe.returncode == 0, probe.stderr[-3000:]
    got = json.loads(probe.stdout.strip().splitlines()[-1])
    assert got["states"] == {n: "active" for n in ("gap_measurement", "gap_estimator",
                                                   "offset_command")}, got
    assert got["deactivated"] and got["after"] == "inactive", got
    assert got["before"] >= 200 and got["while_inactive"] == 0, (got, out[-2000:])
    assert launch.returncode == 0, out[-3000:]
