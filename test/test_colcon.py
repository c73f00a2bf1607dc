"""The package builds in a colcon workspace like any ament_python package."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import PROBES, Processes, domain_env

# A build, then nodes started from it: no timing judged (a probe waits up to 120 s), so
# no machine load can change it, and make test runs it beside the cores; both tests on one
# worker (make test's --dist loadgroup), so the workspace is built once.
pytestmark = [pytest.mark.graph, pytest.mark.lockstep, pytest.mark.xdist_group("colcon")]

REPO = Path(__file__).resolve().parent.parent
COLCON = Path(sys.executable).parent / "colcon"


@pytest.fixture(scope="module")
def workspace(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A colcon workspace with this package in src/, built once (install/ beside it)."""
    if not COLCON.exists():
        pytest.skip("colcon-common-extensions not installed")
    ws = tmp_path_factory.mktemp("ws")
    src = ws / "src" / "gap_tracking"
    src.mkdir(parents=True)
    for name in ("package.xml", "setup.py", "setup.cfg"):
        shutil.copy(REPO / name, src / name)
    for name in ("resource", "config", "launch", "gap_tracking"):
        shutil.copytree(REPO / name, src / name,
                        ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    proc = subprocess.run([str(COLCON), "build", "--event-handlers", "console_direct-"],
                          cwd=ws, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return ws


@pytest.mark.slow
def test_colcon_build_installs_console_scripts(workspace: Path) -> None:
    """Every executable, the config and launch files, the ament index marker, the nodes'
    Fast DDS profile."""
    tmp_path = workspace
    lib = tmp_path / "install" / "gap_tracking" / "lib" / "gap_tracking"
    for script in ("gap-tracking", "camera_replay", "weld_sim", "gap_measurement",
                   "gap_estimator", "offset_command", "servo_sim", "recorder", "tracker"):
        assert (lib / script).is_file(), script
    share = tmp_path / "install" / "gap_tracking" / "share" / "gap_tracking"
    assert (share / "package.xml").is_file()
    assert (share / "config" / "gap_tracking.yaml").is_file()
    assert (share / "config" / "tracker.yaml").is_file()
    assert (share / "launch" / "cell.launch.py").is_file()
    marker = tmp_path / "install" / "gap_tracking" / "share" / "ament_index" / \
        "resource_index" / "packages" / "gap_tracking"
    assert marker.is_file()
    profiles = list((tmp_path / "install" / "gap_tracking" / "lib").glob(
        "python3*/site-packages/gap_tracking/nodes/common/fastdds.xml"))
    assert profiles, "the nodes' Fast DDS profile is not installed"


NAMES_PROBE = str(PROBES / "colcon_names.py")


@pytest.mark.slow
def test_ros2_run_tracker_after_colcon_build_starts_the_cells_three_nodes(
        workspace: Path, processes: Processes) -> None:
    """What ``ros2 run gap_tracking tracker`` runs, the installed script, with the installed
    parameter files and a namespace: another process sees measurement, estimator and
    command in /cell9, the camera topic read and the command topic written; SIGINT ends
    it with exit 0."""
    import os
    import signal
    prefix = workspace / "install" / "gap_tracking"
    share = prefix / "share" / "gap_tracking" / "config"
    site = next(prefix.glob("lib/python3*/site-packages"))
    env = dict(os.environ, PYTHONPATH=f"{site}{os.pathsep}{os.environ.get('PYTHONPATH', '')}",
               # what sourcing install/setup.bash sets, as before ros2 run
               AMENT_PREFIX_PATH=f"{prefix}{os.pathsep}{os.environ.get('AMENT_PREFIX_PATH', '')}")
    domain = processes.domain()
    tracker = processes.start(
        [prefix / "lib" / "gap_tracking" / "tracker", "--ros-args", "--params-file",
         share / "gap_tracking.yaml", "--params-file", share / "tracker.yaml",
         "-r", "__ns:=/cell9"], domain=domain, env=env, stderr=subprocess.STDOUT)
    probe = subprocess.run([sys.executable, NAMES_PROBE], env=domain_env(domain, env),
                           capture_output=True, text=True, timeout=120)
    assert tracker.poll() is None, tracker.communicate()[0][-3000:]
    tracker.send_signal(signal.SIGINT)
    out = tracker.communicate(timeout=60)[0]
    assert probe.returncode == 0, probe.stderr[-2000:]
    seen, subs, pubs = map(int, probe.stdout.split())
    assert seen == 1 and subs >= 1 and pubs >= 1, out[-3000:]
    assert tracker.returncode == 0, out[-3000:]
