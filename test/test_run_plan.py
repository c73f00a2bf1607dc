"""The launcher's decisions (gap_tracking.run_plan), made without starting a process."""

from __future__ import annotations

from pathlib import Path

import pytest

from gap_tracking import topics
from gap_tracking.cli import build_parser
from gap_tracking.config import load_config
from gap_tracking.errors import GapTrackingError
from gap_tracking.launch import spec_from_args
from gap_tracking.servo.feedback import HEAD_WAIT_S
from gap_tracking.run_plan import LIVE_MAX_FRAME_AGE_S, LOCKSTEP_WATCHDOG_S, MANAGED, RunPlan, plan
from gap_tracking.run_spec import NODES, SOURCES, RunSpec, whole_graph

TRACKER = "gap_measurement,gap_estimator,offset_command"
CFG = load_config(None)


def _plan(*argv: str) -> RunPlan:
    return plan(spec_from_args(build_parser().parse_args(["launch", *argv])), CFG)


def test_the_cell_deployment_runs_the_world_and_the_tracker_in_two_processes() -> None:
    p = _plan("--scenario", "sine")
    assert [(q.name, q.module, q.argv, q.camera) for q in p.processes] == [
        ("servo_sim+weld_sim", "gap_tracking.nodes.group", ("servo_sim", "weld_sim"), True),
        ("gap_measurement+gap_estimator+offset_command", "gap_tracking.nodes.group",
         ("gap_measurement", "gap_estimator", "offset_command"), False)]
    assert all(q.scheduling == "" for q in p.processes)  # normal scheduling unless asked
    # The whole graph activates itself. Closed loop on the wall clock: the tracker takes
    # the newest frame (the recorder, every one), the estimator waits for the head's
    # feedback at each stamp, live frame ages, the axis on the system clock.
    assert all(p.params[f"/{n}"]["autostart"] for n in MANAGED if n != "offset_command")
    assert p.params["/offset_command"]["autostart"] is True
    assert p.params["/gap_measurement"]["camera_qos"] == "newest"
    assert p.params["/gap_estimator"]["head_wait_s"] == HEAD_WAIT_S
    assert p.params["/gap_measurement"]["max_frame_age_s"] == LIVE_MAX_FRAME_AGE_S
    assert p.params["/gap_estimator"]["max_frame_age_s"] == 2 * LIVE_MAX_FRAME_AGE_S
    assert p.params["/servo_sim"]["servo.clock"] == "system"
    assert p.params["/offset_command"]["frame_clock"] == "node"
    assert p.params["/weld_sim"]["scenario"] == "sine" and "/camera_replay" not in p.params
    # The frame source waits for every node that has endpoints to match, itself aside.
    assert p.params["/weld_sim"]["wait_ready"] == sorted(n for n in NODES if n not in SOURCES)


def test_beside_a_cell_the_tracker_is_brought_up_by_a_lifecycle_manager() -> None:
    p = _plan("--nodes", TRACKER)
    names = [q.name for q in p.processes]
    assert names == ["debug_image", "gap_measurement+gap_estimator+offset_command",
                     "lifecycle_manager"]
    manager = p.processes[-1]
    assert manager.transient and manager.argv == MANAGED and manager.scheduling == "nice:19"
    assert p.processes[0].scheduling == "nice:19"  # the debug image never competes
    assert not any(q.camera for q in p.processes)
    assert all(p.params[f"/{n}"]["autostart"] is False for n in MANAGED)
    assert p.params["/gap_measurement"]["camera_qos"] == "sensor_data"  # any driver's QoS
    assert "/weld_sim" in p.params and "/camera_replay" not in p.params  # a camera on the head
    assert p.params["/gap_estimator"]["use_head_position"] is True
    assert p.params["/offset_command"]["frame_clock"] == "auto"  # its stamps judged per frame


def test_a_robot_pcs_part_of_the_graph_starts_no_debug_image() -> None:
    """Without gap_measurement the frames are another host's: a debug image here would
    pull each of them across the network to draw 30 a second. Asked for, it is started."""
    robot_pc = ("--nodes", "gap_estimator,offset_command", "--mode", "replay")
    assert [q.name for q in _plan(*robot_pc).processes] == [
        "gap_estimator+offset_command", "lifecycle_manager"]
    assert "debug_image" in [q.name for q in _plan(*robot_pc, "--debug-image").processes]


def test_realtime_puts_the_tracker_above_the_world_and_the_views_below_all() -> None:
    p = _plan("--scenario", "sine", "--deployment", "per-node", "--realtime",
              "--record", "/tmp/never_written_by_this_test")
    sched = {q.name: q.scheduling for q in p.processes}
    assert sched == {"recorder": "nice:19", "servo_sim": "fifo:39", "offset_command": "fifo:40",
                     "gap_estimator": "fifo:40", "gap_measurement": "fifo:40",
                     "weld_sim": "fifo:39"}
    assert [q.name for q in p.processes][1:] == list(whole_graph("weld_sim"))  # downstream first


def test_lock_step_runs_on_frame_time_with_the_filters_published() -> None:
    bag = str(Path(__file__).parent)  # any path: nothing is opened
    p = _plan("--bag", bag, "--lockstep", "--record", "/tmp/never_written_by_this_test")
    assert p.params["/offset_command"]["command.watchdog_s"] >= LOCKSTEP_WATCHDOG_S
    assert p.params["/gap_estimator"]["publish_filters"] is True
    assert p.params["/gap_estimator"]["use_head_position"] is False  # open loop
    assert p.params["/gap_measurement"]["max_frame_age_s"] == 0.0
    assert p.params["/servo_sim"]["servo.clock"] == "stamps"
    assert p.params["/offset_command"]["frame_clock"] == "frame"
    assert p.params["/camera_replay"]["bag"] == bag and "/weld_sim" not in p.params
    recorded = p.params["/recorder"]["topics"]
    assert topics.ESTIMATE_KF in recorded and topics.HEAD_POSITION not in recorded
    assert "recorder" in p.params["/camera_replay"]["wait_ready"]


def test_sim_time_makes_the_replay_the_clock_of_every_other_node() -> None:
    p = _plan("--scenario", "sine", "--lockstep", "--use-sim-time", "--debug-image")
    assert p.params["/weld_sim"]["publish_clock"] is True
    assert p.params["/offset_command"]["frame_clock"] == "node"  # its clock is the frames'
    # Lock-step: the axis moves on the commands only, so no estimate waits for it; every
    # frame reaches the tracker and the recorder.
    assert p.params["/gap_estimator"]["head_wait_s"] == 0.0
    assert p.params["/gap_measurement"]["camera_qos"] == "reliable"
    on_sim = {k.strip("/") for k, v in p.params.items() if v.get("use_sim_time")}
    assert on_sim == set(NODES) - set(SOURCES) | {"debug_image"}


def test_a_cells_own_subscribers_are_waited_for() -> None:
    p = _plan("--scenario", "sine", "--wait-for", f"{topics.CMD_OFFSET}:2")
    readers = p.params["/offset_command"]["expect_readers"]
    # the simulated axis reads the offset command, and the cell's two
    assert f"{topics.CMD_OFFSET}:3" in readers


def test_the_spec_defaults_are_the_whole_graph_in_the_cell_deployment() -> None:
    spec = RunSpec(scenario="sine")
    assert spec.whole and spec.camera and not spec.lifecycle_managed and not spec.debug
    assert plan(spec, CFG) == _plan("--scenario", "sine")


@pytest.mark.parametrize("argv, named", [
    (["--nodes", "gap_measurement,bogus"], "--nodes"),
    (["--scenario", "sine", "--bag", "x"], "exactly one of --bag"),
    (["--nodes", TRACKER, "--scenario", "sine"], "need a frame source"),
    (["--nodes", "camera_replay," + TRACKER, "--scenario", "sine"], "rendered by weld_sim"),
    (["--nodes", "weld_sim,camera_replay"], "one frame source at most"),
    (["--bag", "x", "--mode", "closed-loop"], "--mode closed-loop"),
    (["--scenario", "sine", "--rate", "2"], "--rate 2"),
    (["--scenario", "sine", "--loop", "0"], "--loop"),
    (["--scenario", "sine", "--deployment", "single,servo_sim"], "--deployment"),
    (["--scenario", "sine", "--namespace", "1cell"], "--namespace"),
    (["--scenario", "sine", "--view", "host:port"], "--view"),
    (["--scenario", "sine", "--wait-for", "no_slash:1"], "--wait-for"),
    (["--scenario", "sine", "--domain-id", "300"], "--domain-id"),
])
def test_a_bad_option_is_refused_by_name(argv: list[str], named: str) -> None:
    with pytest.raises(GapTrackingError, match=named):
        spec_from_args(build_parser().parse_args(["launch", *argv]))


def test_in_a_part_of_the_graph_a_reader_expects_the_writer_elsewhere() -> None:
    """The robot PC of two hosts: its estimator and recorder read measurements that the
    camera PC writes; each says it is ready only once it has matched that writer, and a
    replay elsewhere can wait for their word (``--wait-ready``)."""
    robot = _plan("--nodes", "gap_estimator,offset_command,servo_sim", "--mode", "replay",
                  "--record", "/tmp/never_written_by_this_test")
    for node in ("gap_estimator", "recorder"):
        assert f"{topics.MEASUREMENT}:1" in robot.params[f"/{node}"]["expect_writers"], node
    camera = _plan("--nodes", "camera_replay,gap_measurement", "--bag", str(Path(__file__)),
                   "--wait-ready", "gap_estimator,recorder")
    assert {"gap_estimator", "recorder", "gap_measurement"} <= set(
        camera.params["/camera_replay"]["wait_ready"])
    whole = _plan("--bag", str(Path(__file__)))  # the whole graph: its own writers only
    assert whole.params["/gap_measurement"]["expect_writers"] == [f"{topics.IMAGE}:1"]
    assert "expect_writers" not in whole.params["/camera_replay"]  # open loop: no head


def test_the_graphs_conditions_read_each_nodes_typed_modes() -> None:
    """A node's modes come from the parameters it declares (a missing one is named), and
    the table answers the same for them as for the parameter values."""
    from gap_tracking import graph
    params = _plan("--scenario", "sine", "--deployment", "single").params
    values = {"command.source": "path", "command.publish_twist": True,
              "command.publish_offset": False, "command.twist_position_gain_per_s": 20.0}
    modes = graph.modes_of("offset_command", values)
    assert modes == graph.CommandModes("path", True, False, 20.0)
    assert graph.endpoints("offset_command", modes) == graph.endpoints("offset_command", values)
    assert topics.HEAD_POSITION in {e.topic for e in graph.endpoints("offset_command", modes)}
    with pytest.raises(KeyError, match="command.source"):
        graph.modes_of("offset_command", {"source": "path"})
    assert graph.modes_of("weld_sim", params["/weld_sim"]).wall_clock
    with pytest.raises(KeyError, match="lockstep"):
        graph.modes_of("weld_sim", {"scenario": "sine"})


def test_beside_a_cells_camera_the_tracker_runs_real_time_where_allowed() -> None:
    """By default the cell's part (no frame source) runs SCHED_FIFO where the machine
    allows it; --no-realtime turns it off; a whole simulated graph runs normal unless
    asked."""
    from gap_tracking.realtime import realtime_refused
    from gap_tracking.run_plan import RT_PRIORITY
    allowed = realtime_refused(RT_PRIORITY) is None

    def spec(*argv: str) -> RunSpec:
        return spec_from_args(build_parser().parse_args(["launch", *argv]))

    assert spec("--nodes", TRACKER).realtime is allowed
    assert spec("--nodes", TRACKER, "--no-realtime").realtime is False
    assert spec("--scenario", "sine").realtime is False
    assert spec("--scenario", "sine", "--realtime").realtime is True
    if allowed:
        sched = {q.name: q.scheduling for q in plan(spec("--nodes", TRACKER), CFG).processes}
        assert sched[TRACKER.replace(",", "+")] == f"fifo:{RT_PRIORITY}"


def test_a_bag_is_replayed_by_camera_replay_and_a_scenario_rendered_by_weld_sim() -> None:
    """One frame source a run, chosen by what it sends; a layout of one's own names it by
    either name, and a part of the graph says which the whole graph has (``--mode``)."""
    bag = str(Path(__file__).parent)
    layout = "servo_sim+camera_replay,gap_measurement,gap_estimator+offset_command"
    for argv, source in ((["--bag", bag], "camera_replay"), (["--scenario", "sine"], "weld_sim")):
        p = _plan(*argv, "--deployment", layout)
        assert [q.name for q in p.processes if q.camera] == [f"servo_sim+{source}"]
        assert {f"/{n}" for n in SOURCES} & set(p.params) == {f"/{source}"}
        spec = spec_from_args(build_parser().parse_args(["launch", *argv]))
        assert spec.source == source and spec.whole and spec.closed_loop == (source == "weld_sim")
    robot = "gap_estimator,offset_command,servo_sim"
    open_loop, on_head = _plan("--nodes", robot, "--mode", "replay"), _plan("--nodes", robot)
    assert open_loop.params["/gap_estimator"]["use_head_position"] is False
    assert on_head.params["/gap_estimator"]["use_head_position"] is True
    assert "loop_count" not in _plan("--scenario", "sine", "--lockstep").params["/weld_sim"]
