"""The nodes in a robot cell's ROS graph: namespaces, a part of the graph, other processes.

Real launcher processes and plain rclpy processes standing in for the cell's camera
driver and robot interface, on real DDS (localhost, a fresh domain per test).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import (CLI, PROBES, REPO, BagFactory, Processes, domain_env, expect_writers,
                      probe_beside_node, real_time_capable, run_cli, wait_gone)
from gap_tracking import topics, wire
from gap_tracking.bagio import BagReader
from gap_tracking.evaluation import load_run

pytestmark = pytest.mark.graph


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


@pytest.mark.lockstep
def test_two_graphs_on_one_domain_under_two_namespaces_do_not_cross(
        scenario_bag: BagFactory, tmp_path: Path, processes: Processes) -> None:
    """Two lock-step replays of different bags at once, one DDS domain, two namespaces:
    each run equals its own offline result, frame by frame."""
    domain = processes.domain()
    bags = {"cell_a": scenario_bag("paper_ramp"), "cell_b": scenario_bag("step", 3005)}
    runs = {ns: processes.start([*CLI, "launch", "--bag", bag, "--lockstep", "--rate", "0",
                                 "--namespace", ns, "--domain-id", domain, "--record",
                                 tmp_path / ns], stderr=subprocess.STDOUT)
            for ns, bag in bags.items()}
    outputs = {ns: p.communicate(timeout=300)[0] for ns, p in runs.items()}
    wait_gone(domain)
    for ns, bag in bags.items():
        assert runs[ns].returncode == 0, outputs[ns][-3000:]
        assert f"in namespace /{ns}" in outputs[ns] and " 0 dropped" in outputs[ns]
        run_cli("offline", bag, "--out", tmp_path / f"{ns}_offline", "--quiet", check=True)
        graph, offline = load_run(tmp_path / ns), load_run(tmp_path / f"{ns}_offline")
        assert np.array_equal(graph.stamps_ns, offline.stamps_ns), ns
        for name in ("measured", "pf", "pf_bp"):
            assert np.array_equal(graph.methods[name], offline.methods[name],
                                  equal_nan=True), (ns, name)


CELL_PROBE = str(PROBES / "cell.py")


@pytest.mark.parametrize("driver", ["best_effort", "reliable"])
def test_the_cells_part_of_the_graph_runs_beside_a_camera_and_a_robot_until_stopped(
        tmp_path: Path, processes: Processes, driver: str) -> None:
    """``launch --nodes measurement,estimator,command --namespace``, no parameter file: a
    plain rclpy process (the camera driver, publishing BEST_EFFORT with the sensor-data
    profile or RELIABLE, stamping on the system clock, and the robot interface) has >= 75 %
    of its 1500 frames (500 a second) measured and gets setpoints on the namespaced topics,
    nothing on the root ones; diagnostics carry the namespace; SIGINT ends every process
    with exit 0. A live camera does not wait: here 1499 of 1500 frames are measured, on a
    noisy CI machine 1285 and 1327 were (where the rest went, skipped as too old when
    taken or lost in a best-effort queue, its log did not show)."""
    domain = processes.domain()
    launch = processes.start(
        [*CLI, "launch", "--nodes", "gap_measurement,gap_estimator,offset_command",
         "--namespace", "cell3", "--domain-id", domain, "--discovery", "localhost",
         "--report", tmp_path / "report.json"], stderr=subprocess.STDOUT)
    said = _until_active(launch)
    assert "active" in said[-1], "".join(said)[-3000:]
    env_probe = subprocess.run([sys.executable, CELL_PROBE, "cell3", "0.1", driver],
                               capture_output=True, text=True, timeout=120,
                               env=domain_env(domain))
    assert launch.poll() is None, "the launcher stopped before it was told to"
    out = "".join(said) + processes.interrupt(launch)[0]
    wait_gone(domain)
    assert env_probe.returncode == 0, env_probe.stderr[-3000:]
    got = json.loads(env_probe.stdout.strip().splitlines()[-1])
    assert launch.returncode == 0, out[-3000:]
    assert "running until SIGINT / SIGTERM" in out and "in namespace /cell3" in out
    # Real-time by default beside a cell's camera, where allowed: the tracker takes its
    # frames in time (skipped as too old otherwise: stale_frames in the report).
    assert out.splitlines()[0].startswith("launch: real-time scheduling") or \
        not _realtime_allowed(), out.splitlines()[0]
    measurement = json.loads((tmp_path / "report.json").read_text())["nodes"]["gap_measurement"]
    assert got["measured"] >= 1125, (measurement["counts"], got)  # 75 % of the 1500 frames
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


@pytest.mark.lockstep
@pytest.mark.parametrize("args, expected", [
    (["--nodes", "gap_measurement,teleport"], "--nodes 'gap_measurement,teleport'"),
    (["--nodes", "gap_estimator", "--bag", "x"], "need a frame source in --nodes"),
    (["--namespace", "2cell", "--scenario", "sine"], "--namespace '2cell'"),
    (["--discovery", "internet"], "invalid choice: 'internet'"),
])
def test_bad_cell_arguments_are_one_line_and_exit_2(args: list[str], expected: str) -> None:
    proc = run_cli("launch", *args)
    assert proc.returncode == 2 and expected in proc.stderr, proc.stderr


# The probes below write the path position: the command node is told to expect their
# writer, and says it is ready once it has it (probe_lib.wait_for_command_node).
PATH_WRITER = expect_writers(None, "/gap/path_position:1")


LIVE_PARAMS_PROBE = str(PROBES / "live_params.py")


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


LIFECYCLE_PROBE = str(PROBES / "command_lifecycle.py")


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


STOP_PROBE = str(PROBES / "command_stop.py")


def test_a_stopped_command_node_commands_nothing_after_its_rest_command(
        processes: Processes) -> None:
    """SIGINT while the head is moving: every setpoint written after the stop is the one
    the rest command holds; nothing the node does while it drains (an estimate still in
    its queue, the watchdog's braking) moves it on."""
    domain = processes.domain()
    node = processes.start([sys.executable, "-m", "gap_tracking.nodes.offset_command",
                            "--ros-args", "-p", "autostart:=true", *PATH_WRITER],
                           domain=domain, stderr=subprocess.STDOUT)
    probe = subprocess.run([sys.executable, STOP_PROBE, str(node.pid)], env=domain_env(domain),
                           capture_output=True, text=True, timeout=60, cwd=REPO)
    log, _ = node.communicate(timeout=30)
    assert probe.returncode == 0, probe.stderr[-3000:]
    got = json.loads(probe.stdout.strip().splitlines()[-1])
    assert got["moving"] > 100, (got, log[-2000:])  # it was tracking when stopped
    # The rest command and nothing else (a second one only from on_shutdown, the same).
    assert got["after"] and len(set(got["after"])) == 1, (got["after"], log[-2000:])
    assert node.returncode == 0, log[-2000:]
    wait_gone(domain, 0.0)


DEADLINE_PROBE = str(PROBES / "command_deadline.py")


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
        scenario_bag: BagFactory, tmp_path: Path, processes: Processes,
        chain_frames_per_s: float) -> None:
    """A "camera PC" (replay + measurement) and a "robot PC" (estimator + command + servo +
    recorder) in two network namespaces joined by a veth pair, DDS over UDP between them
    (subnet discovery, each the other's static peer): the real-time replay of 2000 frames
    reaches the robot PC complete, every frame estimated and commanded, and no camera
    frame crosses the link (the robot PC starts no debug image of its own). The camera PC's
    replay and measurement share a process: on a camera PC the frames never travel by
    UDP (shared memory or in the process), and UDP is all the namespaces may use here,
    lest they meet over the shared memory they share. On a machine too slow for 1000
    frames/s (``real_time_capable``: there 5 of 2000 measurements were lost) the replay
    runs at half rate: the two hosts' wiring is what is tested."""
    rate = "1" if real_time_capable(chain_frames_per_s) else "0.5"
    bag = scenario_bag("step", 3006)
    domain = processes.domain()
    with _Netns(f"gt{os.getpid() % 10000}") as net:
        if not net.ok:
            pytest.skip(net.why)
        env = {**os.environ, "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}  # no shared memory:
        common = ["--domain-id", str(domain), "--discovery", "subnet"]  # as between hosts
        robot = processes.start(
            net.cmd(1, *CLI, "launch", "--nodes", "gap_estimator,offset_command,servo_sim",
                    "--mode", "replay", "--static-peers", net.addresses[0],
                    "--record", str(tmp_path / "robot_pc"), *common),
            stderr=subprocess.STDOUT, env=env)
        camera = None
        try:
            # The replay starts once the robot PC's estimator and recorder have matched
            # every writer they read, the camera PC's included (they say so on
            # /gap_tracking/ready): a writer that has matched its reader does not know
            # whether the reader has matched it, and what it sends before is lost.
            camera = subprocess.run(
                net.cmd(0, *CLI, "launch", "--nodes", "camera_replay,gap_measurement",
                        "--bag", str(bag), "--rate", rate, "--static-peers", net.addresses[1],
                        "--deployment", "single",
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
            robot_out = processes.interrupt(robot)[0]
        finally:
            processes.reap()  # inside the namespaces, before they are removed
    assert camera is not None and camera.returncode == 0, camera.stdout[-3000:] + \
        camera.stderr[-2000:]
    assert robot.returncode == 0, robot_out[-3000:]
    report = json.loads((tmp_path / "camera_pc.json").read_text())
    assert report["nodes"]["camera_replay"]["replay"]["sent"] == 2000
    counts = report["nodes"]["gap_measurement"]["counts"]
    assert counts["frames"] == 2000, (counts, camera.stdout[-2000:])
    # Every measurement came over the veth link (2 kB a frame with the rest of its
    # values), no frame (82 kB each: 164 MB).
    assert 2000 * 100 < crossed < 2000 * 20_000, crossed
    with BagReader(tmp_path / "robot_pc") as run:
        stamps = {t: {wire.stamp_of(m.raw) for m in run.messages([t])}
                  for t in (topics.MEASUREMENT, topics.ESTIMATE, topics.CMD_SENT)}
    for t, got in stamps.items():
        assert len(got) == 2000, (t, len(got))


MANAGER_PROBE = str(PROBES / "lifecycle_manager.py")


def test_a_lifecycle_manager_sees_the_tracker_active_and_can_stop_the_estimates(
        processes: Processes) -> None:
    """The cell's part (``launch --nodes``), asked from another process as a lifecycle
    manager would (lifecycle_msgs services): measurement, estimator and command answer
    ``active``; after ``deactivate`` of the estimator it answers ``inactive`` and publishes
    no /gap/estimate for the frames that follow, while before it estimated them."""
    domain = processes.domain()
    launch = processes.start(
        [*CLI, "launch", "--nodes", "gap_measurement,gap_estimator,offset_command",
         "--namespace", "cell4", "--domain-id", domain, "--discovery", "localhost",
         "--no-debug-image"], stderr=subprocess.STDOUT)
    said = _until_active(launch)  # brought up by the launcher's lifecycle manager
    assert said[-1].rstrip().endswith(
        "gap_measurement, gap_estimator, offset_command active"), "".join(said)[-3000:]
    probe = subprocess.run([sys.executable, MANAGER_PROBE, "cell4"], capture_output=True,
                           text=True, timeout=180, env=domain_env(domain))
    out = processes.interrupt(launch)[0]
    wait_gone(domain)
    assert probe.returncode == 0, probe.stderr[-3000:]
    got = json.loads(probe.stdout.strip().splitlines()[-1])
    assert got["states"] == {n: "active" for n in ("gap_measurement", "gap_estimator",
                                                   "offset_command")}, got
    assert got["deactivated"] and got["after"] == "inactive", got
    assert got["before"] >= 200 and got["while_inactive"] == 0, (got, out[-2000:])
    assert launch.returncode == 0, out[-3000:]
