"""The node graph through the project's own launcher: real processes, real DDS, real bags."""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from conftest import (CLI, PROBES, REAL_TIME_CHAIN_FPS, BagFactory, Processes,
                      expect_writers, real_camera_config, real_recording, real_time_capable,
                      run_cli, wait_gone)
from conftest import fresh_domain as _domain
from conftest import probe_beside_node as _probe_beside_node
from conftest import probe_beside_nodes as _probe_beside_nodes
from conftest import procs_on as _procs_on
from gap_tracking import topics, wire
from gap_tracking.bagio import BagReader, BagWriter
from gap_tracking.config import CommandParams, Config
from gap_tracking.evaluation import load_run, run_values
from gap_tracking.nodes.offset_command import WATCHDOG_CHECK_HZ
from gap_tracking.realtime import RT_PRIORITY

WATCHDOG_S = CommandParams().watchdog_s

pytestmark = pytest.mark.graph


def _launch(*args: str, timeout: float = 300) -> tuple[subprocess.CompletedProcess, int]:
    domain = _domain()
    proc = run_cli("launch", *args, "--domain-id", str(domain), timeout=timeout)
    wait_gone(domain, 0.0)
    return proc, domain


def _launch_reported(tmp_path: Path, *args: str) -> tuple[subprocess.CompletedProcess,
                                                          dict[str, Any]]:
    """``_launch`` with ``--report``: the run and its report (each node's figures)."""
    report = tmp_path / f"report_{len(list(tmp_path.glob('report_*')))}.json"
    proc, _ = _launch(*args, "--report", str(report))
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc, json.loads(report.read_text())


@pytest.mark.lockstep
@pytest.mark.parametrize("deployment, scenario", [("per-node", "paper_ramp"),
                                                  ("single", "paper_ramp"),
                                                  ("single", "vibration")])
def test_lockstep_replay_matches_offline_frame_by_frame(scenario_bag: BagFactory,
                                                        tmp_path: Path, deployment: str,
                                                        scenario: str) -> None:
    """Bit for bit, through DDS between processes and through the in-process delivery.
    The measurement learns from the frames it has seen (the plates' step): the node's
    warm-up frames must not teach it. On ``vibration`` the node's looks run in their
    worker process, offline's inline: the mode is found, refined and applied at the same
    frames."""
    bag = scenario_bag(scenario)
    proc, _ = _launch("--bag", str(bag), "--lockstep", "--deployment", deployment,
                      "--record", str(tmp_path / "graph"))
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    run_cli("offline", bag, "--out", tmp_path / "offline", "--quiet", check=True)
    graph, offline = load_run(tmp_path / "graph"), load_run(tmp_path / "offline")
    missing = np.flatnonzero(~np.isfinite(graph.methods["pf_bp"])
                             & np.isfinite(offline.methods["pf_bp"])) + 1
    assert missing.size == 0, f"frames without a recorded estimate: {missing[:20]} ..."
    assert "0 dropped" in proc.stdout
    assert np.array_equal(graph.stamps_ns, offline.stamps_ns)
    for name in ("measured", "pf", "pf_bp", "kf"):
        assert np.array_equal(graph.methods[name], offline.methods[name], equal_nan=True), name
    assert graph.width_mm is not None and offline.width_mm is not None
    assert np.array_equal(graph.width_mm, offline.width_mm, equal_nan=True)  # /gap/width
    # Every frame's command, recorded whole: the recorder (nice 19, behind on the images)
    # misses none, and each equals offline's. After the last frame the graph's watchdog
    # adds its end-of-stream commands, at the last frame's stamp.
    assert _commands_by_frame(tmp_path / "graph") == _commands_by_frame(tmp_path / "offline")
    doc = json.loads(run_cli("evaluate", tmp_path / "graph", "--json", check=True).stdout)
    assert doc["frames"] == graph.stamps_ns.size >= 1000


def _commands_by_frame(run: Path) -> dict[int, float]:
    """The first /welding_head/cmd_offset (mm) of each frame stamp a run bag holds."""
    first: dict[int, float] = {}
    for _, stamp, value in run_values(run, [topics.CMD_OFFSET]):
        first.setdefault(stamp, value)
    return first


@pytest.mark.lockstep
@pytest.mark.slow
def test_a_lockstep_replay_through_a_long_stretch_without_a_gap_commands_as_offline(
        scenario_bag: BagFactory, tmp_path: Path) -> None:
    """2 600 frames with no gap in them (dark: 2.6 s of frame time, more than 5 s on the
    wall clock in lock-step, longer than the lock-step's 2 s watchdog): the commands
    brake and hold in frame time, as offline, and track again from the first frame after,
    as offline. The wall-clock watchdog counts silence, not frames without an estimate:
    frames that keep coming in frame time are the frame-time watchdog's."""
    src, bag = scenario_bag("sine"), tmp_path / "dark"
    with BagReader(src) as reader, BagWriter(bag, reader.topics) as writer:
        for k, m in enumerate(reader.messages([topics.IMAGE])):
            raw = m.raw
            if 200 <= k < 2800:
                view = wire.read_image(raw)
                assert view.encoding == "mono8"
                raw = wire.image(view.stamp_ns, view.frame_id, "mono8",
                                 np.zeros((view.height, view.width), np.uint8))
            writer.write(topics.IMAGE, m.log_time_ns, raw)
    proc, _ = _launch("--bag", str(bag), "--lockstep", "--record", str(tmp_path / "graph"))
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    run_cli("offline", bag, "--out", tmp_path / "offline", "--quiet", check=True)
    graph, offline = _commands_by_frame(tmp_path / "graph"), _commands_by_frame(
        tmp_path / "offline")
    assert len(offline) == 3000 and graph == offline


@pytest.mark.slow
@pytest.mark.parametrize("deployment", ["per-node", "single"])
def test_paced_replay_drops_no_frame(scenario_bag: BagFactory, tmp_path: Path,
                                     deployment: str) -> None:
    """Paced replay (not lock-step) at 250 frames/s, 2000 frames, stamps continued.

    Real time (1000 frames/s) is a benchmark on the machine at hand
    (``gap-tracking bench --graph``, docs/benchmarks.md), not a test: here
    the graph must lose nothing when it has the time, in both modes.
    """
    args = ["--bag", str(scenario_bag("paper_ramp")), "--loop", "2", "--rate", "0.25",
            "--record", str(tmp_path / "rt"), "--deployment", deployment]
    proc, report = _launch_reported(tmp_path, *args)
    # the frame source's own count beside the recording's
    assert (report["run"]["source_sent"], report["run"]["sent"]) == (2000, 2000)
    stamps = {}
    with BagReader(tmp_path / "rt") as bag:
        for t in (topics.FRAME_SENT, topics.GROUND_TRUTH, topics.MEASUREMENT, topics.ESTIMATE,
                  topics.CMD_SENT):
            stamps[t] = {_stamp(m.decode()) for m in bag.messages([t])}
    assert len(stamps[topics.FRAME_SENT]) == 2000
    for t, got in stamps.items():
        assert got == stamps[topics.FRAME_SENT], f"{t}: {len(got)} of 2000 frames"
    assert "2000 frames sent, 2000 with ground truth, 2000 with a measurement, 2000 with an " \
        "estimate, 0 dropped; 2000/2000 frames commanded" in proc.stdout
    assert "frame-to-command latency: p50" in proc.stdout
    # Had the camera sent more than the recording holds (a recorder that fell behind),
    # the summary would say so, not count them as frames never sent.
    from gap_tracking.recorded_run import run_figures, run_summary
    figures = run_figures(tmp_path / "rt")
    assert run_summary(tmp_path / "rt", {**figures, "source_sent": 2100}).startswith(
        "summary: 2100 frames sent, 2000 in the recording (100 never reached the recorder; "
        "what follows counts the recorded ones), 2000 with ground truth")


@pytest.mark.slow
def test_real_time_1000_fps_for_10_s_drops_no_frame(scenario_bag: BagFactory,
                                                    tmp_path: Path,
                                                    chain_frames_per_s: float) -> None:
    """The issue's acceptance run: rate 1.0, 10 000 frames, one process per node.

    Every frame sent must have its measurement and its estimate in the bag.
    Latency is reported (docs/benchmarks.md), not asserted: it is the
    machine's, while losing a frame is the graph's fault. On a machine too slow
    to run six processes at 1000 frames/s on two cores the test is skipped, with
    the figure that says so.
    """
    if not real_time_capable(chain_frames_per_s):
        pytest.skip(f"this machine runs the chain at {chain_frames_per_s:.0f} frames/s in one "
                    f"process; holding the graph to 1000 frames/s needs {REAL_TIME_CHAIN_FPS:.0f}")
    proc, _ = _launch("--bag", str(scenario_bag("paper_ramp")), "--loop", "10", "--rate", "1",
                      "--record", str(tmp_path / "rt"), "--deployment", "per-node")
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    with BagReader(tmp_path / "rt") as bag:
        sent = {_stamp(m.decode()) for m in bag.messages([topics.FRAME_SENT])}
        assert len(sent) == 10_000
        for t in (topics.MEASUREMENT, topics.ESTIMATE):
            got = {_stamp(m.decode()) for m in bag.messages([t])}
            assert sent <= got, f"{t}: {len(sent - got)} of 10000 frames dropped"
    assert "0 dropped" in proc.stdout and "frame-to-command latency: p50" in proc.stdout


def _stamp(msg: object) -> int:
    stamp = msg.header.stamp  # type: ignore[attr-defined]
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _node_pid(domain: int, node: str) -> int | None:
    """The pid of the process that runs ``node`` (alone, or in a group)."""
    for p in _procs_on(domain):
        argv = Path(f"/proc/{p}/cmdline").read_bytes().decode().split("\0")
        group = argv[argv.index("gap_tracking.nodes.group") + 1:] \
            if "gap_tracking.nodes.group" in argv else []
        if f"gap_tracking.nodes.{node}" in argv or node in group:
            return p
    return None


def _until_progress(launch: subprocess.Popen, n: int) -> list[str]:
    """The launcher's output lines up to the replay's ``n``-th progress line (one a
    second of streaming), or its end."""
    assert launch.stdout is not None
    seen: list[str] = []
    while (not seen or seen[-1]) and sum("progress " in line for line in seen) < n:
        seen.append(launch.stdout.readline())
    return seen


def _until_replay_started(launch: subprocess.Popen) -> list[str]:
    """The launcher's output lines up to "replay started" (or its end)."""
    assert launch.stdout is not None
    seen: list[str] = []
    while not seen or seen[-1]:
        seen.append(launch.stdout.readline())
        if "replay started" in seen[-1]:
            break
    return seen


@pytest.mark.lockstep
@pytest.mark.slow
@pytest.mark.parametrize("scenario, axis_input", [("sine", "offset"), ("step", "offset"),
                                                  ("sine", "twist"), ("vibration", "offset")])
def test_closed_loop_keeps_the_beam_on_the_gap(tmp_path: Path, processes: Processes,
                                               scenario: str, axis_input: str) -> None:
    """Lock-step closed loop, the axis obeying the offset setpoint or (integrating) the
    velocity command. In the sine run with the offset setpoint the estimator is held off the
    CPU for 0.3 s on the way (a busy machine; it once cost a CI run 10 % of the frames):
    lock-step keeps frame time, so the result must not change. On ``vibration`` the robot
    vibrates at 25 Hz, 0.02 mm (found by the estimator): the command follows the gap, not
    the beam's vibration, which it would meet a frame's latency and the axis' lag too late
    (when it chased it: 91.7 % on the gap, max |deviation| 0.063 mm)."""
    config = tmp_path / "axis.yaml"
    config.write_text(f"/servo_sim:\n  ros__parameters:\n    servo:\n      input: {axis_input}\n")
    domain = processes.domain()
    launch = processes.start([*CLI, "launch", "--scenario", scenario, "--lockstep", "--config",
                              config, "--record", tmp_path / "cl", "--domain-id", domain])
    head = "".join(_until_replay_started(launch))
    if (scenario, axis_input) == ("sine", "offset"):  # 1 s in: lock-step takes 3-5 s
        head += "".join(_until_progress(launch, 1))
        pid = _node_pid(domain, "gap_estimator")
        assert pid is not None
        os.kill(pid, signal.SIGSTOP)
        time.sleep(0.3)  # the stall itself (not a wait): 0.3 s off the CPU
        os.kill(pid, signal.SIGCONT)
    out, err = launch.communicate(timeout=300)
    out = head + out
    assert launch.returncode == 0, out[-3000:] + err[-3000:]
    wait_gone(domain)
    doc = json.loads(run_cli("evaluate", tmp_path / "cl", "--json", check=True).stdout)
    # The 0.15 mm step: 99.0-99.1 % (the setpoint's velocity and acceleration limits and
    # the axis' dead time and lag take 18 frames; docs/benchmarks.md).
    assert doc["closed_loop"]["beam_on_gap_fraction"] >= (0.985 if scenario == "step" else 0.99)
    if scenario == "vibration":
        assert doc["closed_loop"]["max_abs_deviation_mm"] < 0.05
    run = load_run(tmp_path / "cl")
    assert run.head_mm is not None and np.ptp(run.head_mm) > 0.1  # the head really moved


@pytest.mark.slow
def test_closed_loop_on_the_wall_clock_runs_on_one_clock(tmp_path: Path) -> None:
    """No lock-step: the frames are stamped on the system clock, the simulated axis
    reports on that same clock, every frame the tracker took is measured and estimated
    unless it skipped it as too old, every exposure it did not take is counted (the
    tracker reads the newest frame: one a busy tracker did not take in time is replaced
    by the next), and the replay says whether it kept real time. (How well the beam stays
    on the gap: the next test.)"""
    started = time.time_ns()
    proc, report = _launch_reported(tmp_path, "--scenario", "step",
                                    "--record", str(tmp_path / "wall"))
    assert "; kept real time" in proc.stdout or "; did NOT keep real time" in proc.stdout
    replay = report["nodes"]["weld_sim"]["replay"]
    assert replay["wall_clock"] and isinstance(replay["kept_real_time"], bool)
    skipped = {n: report["nodes"][n]["counts"].get(k, 0) for n, k in
               (("gap_measurement", "stale_frames"), ("gap_estimator", "stale_measurements"))}
    with BagReader(tmp_path / "wall") as bag:
        frames = [_stamp(m.decode()) for m in bag.messages([topics.GROUND_TRUTH])]
        heads = [_stamp(m.decode()) for m in bag.messages([topics.HEAD_POSITION])]
        paths = {_stamp(m.decode()) for m in bag.messages([topics.PATH_POSITION])}
        measured = {_stamp(m.decode()) for m in bag.messages([topics.MEASUREMENT])}
    assert started < frames[0] < frames[-1] < time.time_ns()
    # One exposure a millisecond; a frame the camera's buffer lost (the tracker was more
    # than buffer_frames behind) leaves a hole in the stamps, and the replay counts it.
    assert np.all(np.diff(frames) % 1_000_000 == 0) and np.all(np.diff(frames) > 0)
    assert len(frames) == replay["sent"] and len(frames) + replay["dropped"] == 2000
    assert started < heads[0] and frames[0] < heads[-1] < time.time_ns()
    assert paths <= measured <= set(frames) and len(paths) > 0.1 * len(frames)
    counts = report["nodes"]["gap_measurement"]["counts"]
    exposures = report["nodes"]["gap_measurement"]["values"]["exposures"]
    assert len(measured) + skipped["gap_measurement"] + counts["frames_missed"] == exposures
    assert len(measured) + skipped["gap_measurement"] <= len(frames)
    assert exposures <= (frames[-1] - frames[0]) // 1_000_000 + 1
    assert len(paths) + skipped["gap_estimator"] == len(measured)


@pytest.mark.slow
@pytest.mark.parametrize("deployment, scenario", [("single", "sine"), ("cell", "sine"),
                                                  ("cell", "vibration")])
def test_closed_loop_on_the_wall_clock_keeps_the_beam_on_the_gap(
        chain_frames_per_s: float, deployment: str, scenario: str, tmp_path: Path) -> None:
    """The main job as a cell runs it: sine in closed loop on the wall clock, start-up
    included, not recorded (the replay and the command node report beam on gap and
    latency themselves); all five nodes in one process, or the tracker in one and camera
    and axis in another (the default).

    On a machine too slow to render, measure and filter 1000 frames/s the tracker takes
    fewer frames, and the loop must hold on those: the camera's buffer is short (a
    frame waiting in it is dead time in the loop) and the tracker skips frames older
    than 10 ms instead of working off a queue of them. On a machine at 1 800-2 900
    chain frames/s, 310-600 of 1 000 frames/s taken: beam on gap 99.5-100 % in 4
    single-process runs (max |deviation| 0.040-0.063 mm, p99 exposure-to-command
    latency 5.7-7.9 ms) and 97.8-100 % in 4 cell runs (max 0.046-0.070 mm, p99
    10.8-11.1 ms). Before, with 10 frames buffered and no age limit: 85-93 % single
    (p99 25-32 ms) and 33-74 % cell (p99 79-227 ms: a growing queue). On ``vibration``
    (2 s; the robot vibrates at 25 Hz, the estimator finds the mode) the command follows
    the gap, not the vibration: 100 % in three cell runs, 58-75 % when it chased it."""
    proc, report = _launch_reported(tmp_path, "--scenario", scenario,
                                    "--deployment", deployment)
    replay = report["nodes"]["weld_sim"]["replay"]
    latency = report["nodes"]["offset_command"]["latency"]
    sent, beam = replay["sent"], 100 * replay["beam_on_gap"]
    assert sent + replay["dropped"] == (2000 if scenario == "vibration" else 3000)
    assert latency is not None, proc.stdout[-2000:]
    commanded, p99 = latency["frames"], latency["p99_ms"]
    assert 0.25 * sent < commanded <= sent  # frames skipped as too old are not commanded
    said = f"{replay}, {latency}"
    if real_time_capable(chain_frames_per_s) or replay["kept_real_time"]:
        # 100 % in each of eight runs here (docs/benchmarks.md); 0.24 % before the loop
        # ran on one clock. (A machine measured slow, loaded when measured, may still
        # keep real time: then it is held to the same.)
        assert beam >= 99.0, said
        return
    # The simulated camera itself fell behind (it dropped exposures a real camera takes):
    # what is checked is that the loop tracks on the frames it gets (an untracked head is
    # on this 0.3 mm sine's gap 10.7 % of the time) and works off no queue. Two processes
    # on 2 loaded cores, camera dropping 455-1507 of 3000 frames (this VM, 2026-12-21,
    # normal scheduling): 71-86 % beam on gap, max |deviation| 0.17-0.45 mm, p99 16-17 ms.
    single = deployment == "single"
    assert beam >= (95.0 if single else 60.0), said
    assert replay["max_abs_deviation_mm"] < (0.1 if single else 0.5), said
    assert p99 < (20.0 if single else 25.0), said  # no queue


ROBOT_CELL = str(PROBES / "robot_cell.py")


def test_a_plain_rclpy_subscriber_receives_the_commands(scenario_bag: BagFactory,
                                                        processes: Processes) -> None:
    """A robot cell's own process (default QoS, plain spin_once) gets the commands.

    The launch waits for it (``--wait-for``), as a cell integration would, so
    discovery cannot eat the start of a 1 s run on a loaded machine.
    """
    domain = processes.domain()
    cell = processes.start([sys.executable, ROBOT_CELL, "150"], domain=domain)
    assert processes.line(cell).strip() == "listening"
    launch = run_cli("launch", "--bag", scenario_bag("paper_ramp"), "--domain-id", domain,
                     "--wait-for", "/welding_head/cmd_twist:1", timeout=120)
    assert launch.returncode == 0, launch.stdout[-2000:] + launch.stderr[-2000:]
    out, _ = cell.communicate(timeout=150)
    assert int(out.strip().splitlines()[-1]) >= 990  # of the run's 1000 frames


@pytest.mark.lockstep
def test_wait_for_refuses_a_malformed_topic() -> None:
    proc = run_cli("launch", "--bag", "nowhere", "--wait-for", "cmd_twist:x")
    assert proc.returncode == 2
    assert "--wait-for 'cmd_twist:x'" in proc.stderr and "Traceback" not in proc.stderr


ROBOT_SIDE = str(PROBES / "robot_side.py")


# The victim in a process of its own, every other node (the command node among them) in
# one more: the loop keeps real time on 2 cores (one per node does not: docs/benchmarks.md).
KILLED = ["gap_measurement", "gap_estimator", "weld_sim", "servo_sim"]


def _alone(victim: str) -> str:
    """The --deployment layout of a closed loop with ``victim`` alone."""
    from gap_tracking.run_spec import whole_graph
    return f"{victim}," + "+".join(n for n in whole_graph("weld_sim") if n != victim)


@pytest.mark.slow
@pytest.mark.parametrize("victim", KILLED)
def test_a_node_killed_mid_run_leaves_the_robot_at_rest(tmp_path: Path, processes: Processes,
                                                        victim: str) -> None:
    """kill -9 a node's process while the head is tracking (sine, closed loop on the wall
    clock): the launcher names it and exits 1; the robot side's setpoint ends held, and no
    command moves it later than the watchdog time and the braking after the newest frame
    the command node acted on; the recording opens in both readers."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    domain = processes.domain()
    robot = processes.start([sys.executable, ROBOT_SIDE, "120", min(RT_PRIORITY + 10, 99)],
                            domain=domain)
    assert processes.line(robot).strip() == "listening"
    proc = processes.start([*CLI, "launch", "--scenario", "sine", "--domain-id", domain,
                            "--record", tmp_path / "run", "--wait-for",
                            "/welding_head/cmd_offset:1", "--deployment", _alone(victim),
                            "--realtime", "--report", tmp_path / "report.json"])
    seen = _until_replay_started(proc)
    seen += _until_progress(proc, 2)  # mid-run: 2 s into 3 s, past the start-up second
    pid = _node_pid(domain, victim)
    assert pid is not None, "".join(seen)[-3000:]
    os.kill(pid, signal.SIGKILL)
    launch_out, err = proc.communicate(timeout=90)
    out, _ = robot.communicate(timeout=90)
    failed = json.loads((tmp_path / "report.json").read_text())["failed"]
    assert proc.returncode == 1 and failed and victim in failed.split("+"), err[-2000:]
    assert f"launch: {'node' if '+' not in failed else 'process of nodes'} {failed} died" in err
    counts, late = (out.splitlines() + [""])[:2]
    n_cmd, held, moved_for_s, moving = counts.split()
    # About 2 s of tracking, at least a fifth of it commanded (the recording's count of
    # estimates below says how many frames the tracker took).
    assert int(n_cmd) > 200, err[-3000:]
    assert int(moving) > 50, err[-3000:]             # the head was tracking
    assert held == "1", (out[-1500:], err[-2000:])  # the robot was left at rest
    # No motion commanded later than the watchdog time after the newest frame the command
    # node acted on (the watchdog counts from that frame's exposure), + the braking (at
    # most max_velocity / max_accel, in steps of the watchdog's check period) + 75 ms for
    # the command node's timer to run on a loaded machine (its process runs every other
    # node too; the bound catches a watchdog that keeps steering, not a timer that runs
    # late). Braking from the sine's speeds takes less than one integration step: the last
    # move is the last tracking command, or the watchdog's first.
    p = CommandParams()
    braking_s = math.ceil(p.max_velocity_mm_s / p.max_accel_mm_s2 * WATCHDOG_CHECK_HZ) \
        / WATCHDOG_CHECK_HZ
    # What the command node said (the watchdog's trip, its stop), for a failure's message.
    told = [line for line in (launch_out + err).splitlines() if "offset_command" in line]
    assert float(moved_for_s) <= WATCHDOG_S + braking_s + 0.075, \
        "\n".join([f"commands after the newest frame acted on (ms: um): {late}", *told[-20:]])
    print(f"commands after the newest frame acted on (ms: um): {late}")
    print("\n".join(told[-12:]))
    print(f"{n_cmd} commands, {moving} moves; motion commanded until "
          f"{float(moved_for_s) * 1e3:.1f} ms after the newest frame acted on")
    wait_gone(domain, 10.0)
    with BagReader(tmp_path / "run") as bag:         # rosbags
        n = bag.count(topics.ESTIMATE)
        # The estimates of the 2 s before the kill: a machine that skips frames it cannot
        # take within 10 ms records fewer than 500 (251 once in a fresh clone on a slow
        # machine). When the estimator itself is killed, what it had written but the
        # recorder (nice 19, below two SCHED_FIFO processes on 2 cores) had not yet taken
        # is lost with it: 66 of ~1 700 once; the robot side's count above is the tracking.
        assert n > (0 if victim == "gap_estimator" else 200)
        assert sum(1 for _ in bag.messages([topics.ESTIMATE])) == n
    mcap_file = next((tmp_path / "run").glob("*.mcap"))
    with open(mcap_file, "rb") as f:                 # the independent mcap ROS 2 reader
        decoded = sum(1 for _ in make_reader(f, decoder_factories=[DecoderFactory()])
                      .iter_decoded_messages(topics=[topics.ESTIMATE]))
    assert decoded == n


def test_a_launcher_that_inherited_an_ignored_sigint_still_stops_on_it(
        scenario_bag: BagFactory, processes: Processes) -> None:
    """Started as a background job of a script (SIGINT ignored, inherited), the launcher
    still takes SIGINT as its stop from its first line on: 130, at once, nothing left."""
    domain = processes.domain()
    proc = processes.start([*CLI, "launch", "--bag", scenario_bag("paper_ramp"), "--loop", "30",
                            "--domain-id", domain],
                           preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    assert processes.line(proc).startswith("launch: ")
    processes.interrupt(proc, 20)  # the run itself would take 30 s
    assert proc.returncode == 130
    wait_gone(domain, 0.0)


@pytest.mark.parametrize("signum, moment", [
    (signal.SIGINT, "mid-run"), (signal.SIGTERM, "mid-run"),
    (signal.SIGINT, "start-up"), (signal.SIGTERM, "drain"), (signal.SIGKILL, "mid-run")])
def test_a_signal_at_any_moment_ends_every_child_and_leaves_a_readable_bag(
        scenario_bag: BagFactory, tmp_path: Path, processes: Processes, signum: int,
        moment: str) -> None:
    """SIGINT / SIGTERM to the launcher while the graph starts, streams, or drains; kill -9
    of the launcher: its nodes, told by the kernel, stop as on SIGINT."""
    domain = processes.domain()
    out_bag = tmp_path / "cut"
    loops = "1" if moment == "drain" else "30"
    proc = processes.start([*CLI, "launch", "--bag", scenario_bag("paper_ramp"), "--loop",
                            loops, "--record", out_bag, "--domain-id", domain])
    wait_for = {"start-up": "launch: ", "drain": "replay finished"}
    if moment == "mid-run":
        _until_progress(proc, 2)  # a second and more into the stream
    else:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if wait_for[moment] in processes.line(proc):
                break
    proc.send_signal(signum)
    proc.communicate(timeout=60)
    # Interrupted runs end 130; one whose replay had already finished ends normally.
    expected = (-signal.SIGKILL,) if signum == signal.SIGKILL else \
        (0, 130) if moment == "drain" else (130,)
    assert proc.returncode in expected, proc.returncode
    wait_gone(domain)  # orphans drain and close their bags, then exit
    if moment == "start-up" and not out_bag.exists():
        return  # stopped before the recorder had opened its bag: nothing was sent
    with BagReader(out_bag) as bag:
        indexed = bag.count(topics.ESTIMATE)
        n = sum(1 for _ in bag.messages([topics.ESTIMATE]))
    assert n == indexed
    if moment != "start-up":
        assert indexed > 100


@pytest.mark.parametrize("args, says", [
    (["--loop", "0"], "--loop must be >= 1"),
    (["--domain-id", "999"], "--domain-id must be 0-101"),
    (["--timeout", "0"], "--timeout must be > 0"),
])
@pytest.mark.lockstep
def test_launch_refuses_bad_arguments_before_starting(scenario_bag: BagFactory, args: list,
                                                      says: str) -> None:
    proc = run_cli("launch", "--bag", str(scenario_bag("paper_ramp")), *args)
    assert proc.returncode == 2 and says in proc.stderr, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and not proc.stdout


@pytest.mark.lockstep
def test_launch_bad_input_is_one_line(tmp_path: Path) -> None:
    proc = run_cli("launch", "--bag", str(tmp_path / "nope"))
    assert proc.returncode == 2 and "no such bag" in proc.stderr
    proc = run_cli("launch", "--scenario", "nope")
    assert proc.returncode == 2 and "unknown scenario" in proc.stderr


WATCHDOG_PROBE = str(PROBES / "watchdog.py")


def test_watchdog_stops_motion_when_estimates_stop(tmp_path: Path) -> None:
    """Estimates flow, then stop (as when the measurement node dies): zero velocity, said so."""
    probe = _probe_beside_node("gap_tracking.nodes.offset_command",
                               ["-p", "command.source:=deviation", "-p", "autostart:=true",
                                *expect_writers(None, "/gap/estimate:1")], WATCHDOG_PROBE)
    moving, n_after, max_after, said = probe.stdout.split()
    assert float(moving) > 1e-4          # it was commanding motion toward the gap
    assert int(n_after) > 10             # it keeps publishing after the estimates stop
    assert float(max_after) == 0.0       # ... zero velocity
    assert said == "True"                # and /diagnostics says why, at level ERROR


OLD_FRAMES_PROBE = str(PROBES / "old_frames.py")


def test_the_watchdog_counts_from_the_frames_exposure() -> None:
    """Frames stamped on the system clock and already 0.4 s old when their estimates come
    (watchdog_s 0.5 s): when they stop, motion stops about 0.1 s later, when the newest
    frame turns 0.5 s old, not 0.5 s after the last estimate came."""
    probe = _probe_beside_node("gap_tracking.nodes.offset_command",
                               ["-p", "command.source:=deviation", "-p", "autostart:=true",
                                "-p", "command.watchdog_s:=0.5",
                                *expect_writers(None, "/gap/estimate:1")],
                               OLD_FRAMES_PROBE, "0.4")
    moving, at_rest_after_s = map(float, probe.stdout.split())
    assert moving > 1e-4                 # moving when they stopped (not stale, not at a limit)
    assert 0.0 < at_rest_after_s < 0.3   # 0.1 s + delivery; counting from receipt gives 0.5


SENSOR_DATA_CAMERA = str(PROBES / "sensor_data_camera.py")


@pytest.mark.parametrize("params", [
    [], ["-p", "qos_overrides./camera/ir/image_raw.subscription.depth:=20"]])
def test_a_best_effort_camera_feeds_the_measurement_as_started_alone(params: list) -> None:
    """A camera driver publishing with the sensor-data profile (BEST_EFFORT) feeds the
    measurement started on its own (as ``ros2 run``), with no parameter (its camera
    subscription is the sensor-data kind), and with a standard QoS override parameter on
    top (qos_overrides./camera/ir/image_raw.subscription.*): its frames are measured."""
    from gap_tracking.config import load_config
    camera = load_config().camera
    probe = _probe_beside_node("gap_tracking.nodes.gap_measurement",
                               [*params, *expect_writers(None, "/camera/ir/image_raw:1")],
                               SENSOR_DATA_CAMERA, str(camera.height_px), str(camera.width_px))
    assert probe.returncode == 0, probe.stderr[-2000:]
    assert int(probe.stdout.split()[-1]) >= 150  # of 200 frames, best effort on localhost


@pytest.mark.lockstep
def test_a_real_recording_without_a_visible_gap_moves_nothing(tmp_path: Path) -> None:
    """Real frames (another camera: 512x512 mono16) with no seam in view, no ground truth:
    no valid gap is claimed, no estimate is published as valid, no motion is commanded,
    and the run summarises what it can and exits 0; evaluate does the same."""
    bag = real_recording(tmp_path / "real")
    overlay = real_camera_config(tmp_path / "camera512.yaml")
    proc, _ = _launch("--bag", str(bag), "--lockstep", "--config", str(overlay),
                      "--record", str(tmp_path / "run"))
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "300 frames sent, 0 with ground truth, 300 with a measurement, 300 with an " \
        "estimate, 0 dropped" in proc.stdout
    assert "no ground truth: 300 frames, valid measurement 0.0%, valid estimate 0.0%" \
        in proc.stdout
    with BagReader(tmp_path / "run") as run:
        offsets = [m.decode().point.y for m in run.messages([topics.CMD_OFFSET])]
        twists = [m.decode().twist.linear.y for m in run.messages([topics.CMD_TWIST])]
    assert len(offsets) >= 300 and set(offsets) == {0.0}  # the head never moved
    assert len(twists) >= 300 and set(twists) == {0.0}
    ev = run_cli("evaluate", tmp_path / "run", "--json")
    assert ev.returncode == 0, ev.stderr
    doc = json.loads(ev.stdout)
    assert doc["ground_truth"] is False and doc["frames"] == 300
    assert doc["valid_fraction"] == {"measured": 0.0, "pf_bp": 0.0}
    assert doc["command_offset_mm"] == [0.0, 0.0]


SERVO_PROBE = str(PROBES / "servo.py")


def test_the_servo_stops_on_its_own_when_commands_stop() -> None:
    """The command node dies: the axis, like a real robot interface, stops by itself."""
    probe = _probe_beside_node("gap_tracking.nodes.servo_sim",
                               ["-p", "servo.clock:=system",
                                *expect_writers(None, "/welding_head/cmd_offset:1")],
                               SERVO_PROBE)
    moved, n_after, drift_after = probe.stdout.split()
    assert float(moved) > 2e-3             # it followed the setpoint while commands came
    assert int(n_after) > 100              # it still reports its position
    assert float(drift_after) < 1e-6       # ... and does not move any more


DIAG_PROBE = str(PROBES / "diagnostics.py")


def test_diagnostics_are_decoded_by_another_process_with_valid_levels(
        scenario_bag: BagFactory, processes: Processes) -> None:
    """Every status of a real run, decoded in another process: a level among the four,
    named "<node>: <task>", about a device; the watchdog's stop at the end of a replay
    whose stream ended cleanly is no fault, and inputs that stopped say STALE."""
    import ast
    domain = processes.domain()
    probe = processes.start([sys.executable, DIAG_PROBE, "60"], domain=domain)
    assert processes.line(probe).strip() == "listening"
    launch = run_cli("launch", "--bag", scenario_bag("paper_ramp"), "--loop", "3",
                     "--domain-id", domain, timeout=120)
    assert launch.returncode == 0, launch.stdout[-2000:] + launch.stderr[-2000:]
    out, _ = processes.interrupt(probe)  # every node has stopped: all it said has come
    statuses = [ast.literal_eval(line) for line in out.splitlines() if line.startswith("(")]
    names = {name for name, *_ in statuses}
    for node, task in (("camera_replay", "frame source"), ("gap_measurement", "gap measurement"),
                       ("gap_estimator", "gap estimation"), ("offset_command", "offset command"),
                       ("servo_sim", "simulated axis")):
        assert f"{node}: {task}" in names, names
    levels = {level for _, level, _, _ in statuses}
    assert levels <= {b"\x00", b"\x01", b"\x02", b"\x03"}, levels
    assert all(hw and hw != "gap_tracking" for _, _, hw, _ in statuses)
    command = [(level, message) for name, level, _, message in statuses
               if name.startswith("offset_command")]
    assert command and all(level != b"\x02" for level, _ in command), command  # no ERROR


GARBAGE = str(PROBES / "garbage.py")


def test_malformed_messages_are_counted_and_the_next_good_frame_is_measured() -> None:
    """Wrong encoding, wrong size, step mismatch, empty data, a 4K image, NaN / inf /
    absurd measurements, backwards stamps, NaN head positions: the nodes count them and
    keep running; the next good frame is measured as the first one was (the plates'
    step learnt from the first does not move it)."""
    probe, alive, logs = _probe_beside_nodes(
        ["gap_measurement", "gap_estimator", "offset_command"],
        ["-p", "camera_qos:=reliable",  # each malformed frame counted: none may be lost
         *expect_writers("gap_measurement", "/camera/ir/image_raw:1"),
         *expect_writers("gap_estimator", "/gap/measurement:2", "/welding_head/position:1")],
        GARBAGE, timeout=90)
    assert probe.returncode == 0, probe.stderr[-2000:]
    assert all(alive), logs
    first, last, bad_frames, rejected, edge_step = probe.stdout.split()
    assert math.isfinite(float(first)) and float(last) == pytest.approx(float(first), abs=1e-12)
    # Two frames of a ridge on one side of the beam: the plates' step is reported, and 0
    # (nothing to tell it from the pool's glow yet).
    assert float(edge_step) == 0.0
    assert int(bad_frames) == 5  # every malformed image counted in /diagnostics
    assert int(rejected) >= 1    # the backwards stamp


@pytest.mark.lockstep
def test_a_12_bit_camera_runs_through_the_graph_with_its_bit_depth(tmp_path: Path) -> None:
    """A 12-bit camera's bag (synth --bit-depth 12, mono16) replayed in lock-step with
    camera.bit_depth 12 in the config: every node reads the setting from the one config,
    and the measurement is that of the same scene in mono8."""
    bag8, bag12 = tmp_path / "bag8", tmp_path / "bag12"
    run_cli("synth", "--scenario", "step", "--seed", "3002", "--out", bag8, "--quiet",
            check=True)
    run_cli("synth", "--scenario", "step", "--seed", "3002", "--bit-depth", "12", "--out",
            bag12, "--quiet", check=True)
    overlay = tmp_path / "camera12.yaml"
    overlay.write_text("/**:\n  ros__parameters:\n    camera:\n      bit_depth: 12\n")
    proc, _ = _launch("--bag", str(bag12), "--lockstep", "--config", str(overlay),
                      "--record", str(tmp_path / "run"))
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    run_cli("offline", bag8, "--out", tmp_path / "offline8", "--quiet", check=True)
    deep, mono8 = load_run(tmp_path / "run"), load_run(tmp_path / "offline8")
    ok = np.isfinite(deep.methods["measured"])
    assert ok.mean() > 0.95
    assert np.array_equal(ok, np.isfinite(mono8.methods["measured"]))
    assert np.allclose(deep.methods["measured"][ok], mono8.methods["measured"][ok], atol=0.003)


@pytest.mark.lockstep
def test_the_estimator_node_says_which_vibration_it_found(scenario_bag: BagFactory,
                                                          tmp_path: Path,
                                                          config: Config) -> None:
    """The vibration scenario replayed through the graph with the default config: the
    estimator node logs the 25 Hz mode it found (the launcher shows the line) and, once
    it moved by 1 %, as it was refined (no more), and the run still equals the offline
    one frame by frame."""
    from gap_tracking.estimation.estimator import load_compensator
    from gap_tracking.pipeline import run_offline
    bag = scenario_bag("vibration", 3001)
    proc, report = _launch_reported(tmp_path, "--bag", str(bag), "--lockstep", "--record",
                                    str(tmp_path / "graph"))
    said = report["nodes"]["gap_estimator"]["vibration"]
    assert said and said[0]["change"] == "found", said
    assert "vibration mode found: " in proc.stdout  # the launcher shows the line
    hz = [e["hz"] for e in said]
    assert all(abs(b - a) > 0.01 * b for a, b in zip(hz, hz[1:])), said
    final = run_offline(bag, tmp_path / "offline", config, load_compensator(config)[0],
                        progress=False)
    # The node says a refined mode again once it moved 1 %; offline gives where it ended.
    assert abs(final["vibration_hz"] - hz[-1]) <= 0.01 * final["vibration_hz"]
    assert abs(final["vibration_hz"] - 25.0) < 0.2
    assert abs(final["vibration_amplitude_mm"] - 0.02) < 0.003
    assert final["vibration_found_s"] < 0.1  # the quick looks
    graph, off = load_run(tmp_path / "graph"), load_run(tmp_path / "offline")
    assert np.array_equal(graph.methods["pf_bp"], off.methods["pf_bp"], equal_nan=True)


DROP_SYS_NICE = str(PROBES / "drop_sys_nice.py")


def _scheduled(domain: int, node: str) -> tuple[int, int, list[tuple[int, int]]]:
    """(policy, priority) of the process running ``node``, and of its children."""
    pid = _node_pid(domain, node)
    assert pid is not None
    kids = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
    return (os.sched_getscheduler(pid), os.sched_getparam(pid).sched_priority,
            [(os.sched_getscheduler(int(k)), os.sched_getparam(int(k)).sched_priority)
             for k in kids])


@pytest.mark.parametrize("allowed", [True, False])
def test_launch_realtime_runs_the_tracker_fifo_where_it_may(
        scenario_bag: BagFactory, processes: Processes, allowed: bool) -> None:
    """``--realtime`` where the launcher may use SCHED_FIFO (root here): the tracker's
    process runs it, and the vibration looks' worker at the lowest real-time priority;
    the first line says so. Where it may not (CAP_SYS_NICE dropped): normal scheduling,
    said in the first line, and the run goes on."""
    if allowed and not _realtime_allowed():
        pytest.skip("SCHED_FIFO is not allowed to this test's process")
    domain = processes.domain()
    cli = CLI if allowed else [sys.executable, DROP_SYS_NICE, *CLI[1:]]
    proc = processes.start([*cli, "launch", "--bag", scenario_bag("vibration"), "--domain-id",
                            domain, "--realtime"], stderr=subprocess.STDOUT, domain=domain)
    seen = _until_replay_started(proc)
    assert "replay started" in seen[-1], "".join(seen)[-3000:]
    policy, priority, children = _scheduled(domain, "gap_estimator")
    out = "".join(seen) + proc.communicate(timeout=120)[0]
    assert proc.returncode == 0, out[-3000:]
    first = out.splitlines()[0]
    if allowed:
        assert first == f"launch: real-time scheduling (SCHED_FIFO {RT_PRIORITY}, memory locked)"
        assert (policy, priority) == (os.SCHED_FIFO, RT_PRIORITY)
        assert children == [(os.SCHED_FIFO, 1)]  # the vibration looks' worker
    else:
        assert first.startswith("launch: --realtime asked, but SCHED_FIFO 40 refused"), first
        assert policy == os.SCHED_OTHER and children == [(os.SCHED_OTHER, 0)]
    # Each stage's own time and each process's tail causes, said at the end.
    assert re.search(r"stage time \(gap_estimator: .*\): p50 [\d.]+ ms, p99 [\d.]+ ms, max",
                     out), out[-3000:]
    assert re.search(r"tail causes while streaming: gc \d+ passes", out), out[-3000:]
    wait_gone(domain, 0.0)


@pytest.mark.lockstep
def test_without_realtime_the_first_line_says_whether_it_would_be_allowed(
        scenario_bag: BagFactory) -> None:
    """Normal scheduling unless asked (a lock-step replay's processes never wait: real-time
    ones starved the recorder); the line says whether ``--realtime`` would take here."""
    from gap_tracking.cli import build_parser
    from gap_tracking.launch import spec_from_args
    from gap_tracking.realtime import realtime_line
    bag = str(scenario_bag("paper_ramp"))
    for argv in (["--lockstep"], [], ["--no-realtime"]):
        spec = spec_from_args(build_parser().parse_args(["launch", "--bag", bag, *argv]))
        line = realtime_line(spec.realtime)
        assert spec.realtime is False and line.startswith("launch: normal scheduling"), line
        assert ("allowed here" if _realtime_allowed() else "not allowed here") in line


def _realtime_allowed() -> bool:
    from gap_tracking.realtime import realtime_refused
    return realtime_refused(40) is None


def test_with_use_sim_time_the_graph_runs_on_the_bags_clock(scenario_bag: BagFactory,
                                                            tmp_path: Path) -> None:
    """``launch --bag --use-sim-time``: the replay publishes /clock at each frame's stamp and
    every other node takes it, so the command node's exposure-to-command figures are on bag
    time (without it the bag's stamps are not on the system clock: no figure), and the
    recorder logs every message at a bag time, inside the bag's span of stamps."""
    bag = scenario_bag("paper_ramp")
    with BagReader(bag) as b:
        stamps = [wire.stamp_of(m.raw) for m in b.messages([topics.IMAGE])]
    latency = {}
    for sim in (False, True):
        _, report = _launch_reported(tmp_path, "--bag", str(bag), "--deployment", "single",
                                     "--record", str(tmp_path / f"run{int(sim)}"),
                                     *(["--use-sim-time"] if sim else []))
        latency[sim] = report["nodes"]["offset_command"]["latency"]
    assert latency[False] is None  # the bag's stamps are off the system clock
    # Bag time: each frame's age is how far /clock had moved on when its command left.
    assert latency[True]["frames"] >= 0.9 * len(stamps) and latency[True]["p50_ms"] < 50
    with BagReader(tmp_path / "run1") as run:
        logged = [m.log_time_ns for m in run.messages([topics.CMD_OFFSET, topics.ESTIMATE])]
    assert len(logged) >= 2 * 0.9 * len(stamps)
    assert min(stamps) <= min(logged) and max(logged) <= max(stamps) + 10**9


CAMERA_INFO_DRIVER = str(PROBES / "camera_info_driver.py")


@pytest.mark.parametrize("size, mismatch", [((320, 256), False), ((640, 480), True)])
def test_a_drivers_camera_info_is_checked_against_the_config(size: tuple, mismatch: bool
                                                             ) -> None:
    """A driver's sensor_msgs/CameraInfo reaches the measurement's diagnostics (size and
    frame); one whose size is not the config's camera is an error that names both sizes
    and what to do, counted, and the node keeps running."""
    probe, alive, logs = _probe_beside_nodes(["gap_measurement"], [], CAMERA_INFO_DRIVER,
                                             *map(str, size))
    assert probe.returncode == 0, probe.stderr[-2000:]
    assert alive == [True], logs
    shown, count = probe.stdout.strip().rsplit(" ", 1)
    assert shown == f"{size[0]}x{size[1]} in 'ir_camera_optical_frame'"
    assert count == ("1" if mismatch else "0")
    said = "camera_info says 640x480, the config's camera is 320x256" in logs[0]
    assert said == mismatch, logs[0][-2000:]
