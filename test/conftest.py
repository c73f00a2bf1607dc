"""Shared fixtures: an isolated DDS domain per run and bags rendered once per session."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import pytest

# Every test run talks on DDS domains of its own, on this host only, so parallel runs
# never hear each other: each xdist worker (``make test`` runs the cores on two) takes
# its own share of the domains 10-99, each run a place in it by its pid. Set before
# anything imports rclpy.
_WORKER = int(os.environ.get("PYTEST_XDIST_WORKER", "gw0").removeprefix("gw") or 0)
_SPAN = 90 // max(1, int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")))
_DOMAIN = [os.getpid() % _SPAN]


def fresh_domain() -> int:
    """A fresh ROS_DOMAIN_ID for each graph in this test run (this worker's share)."""
    _DOMAIN[0] = (_DOMAIN[0] + 1) % _SPAN
    return 10 + _WORKER * _SPAN + _DOMAIN[0]


os.environ["ROS_DOMAIN_ID"] = str(fresh_domain())
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

from gap_tracking.camera.scenarios import get_scenario  # noqa: E402
from gap_tracking.camera.synth import write_scenario_bag  # noqa: E402
from gap_tracking.config import Config, load_config  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
CLI = [sys.executable, "-m", "gap_tracking.cli"]
# The probes: plain rclpy scripts run beside the nodes under test (probes/probe_lib.py: what
# they share).
PROBES = REPO / "test" / "probes"


def procs_on(domain: int) -> list[int]:
    """Pids of our node processes talking on ``domain``."""
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            cmd = (entry / "cmdline").read_bytes()
            env = (entry / "environ").read_bytes()
        except OSError:
            continue
        if b"gap_tracking.nodes" in cmd and f"ROS_DOMAIN_ID={domain}\0".encode() in env:
            pids.append(int(entry.name))
    return pids


def wait_gone(domain: int, timeout_s: float = 30.0) -> None:
    """Wait until no node process is left on ``domain`` (orphans drain and close their bags
    first); AssertionError naming them if some still are after ``timeout_s``."""
    end = time.monotonic() + timeout_s
    while procs_on(domain) and time.monotonic() < end:
        time.sleep(0.05)
    left = procs_on(domain)
    assert not left, f"processes left behind on domain {domain}: {left}"


def domain_env(domain: int, base: Mapping[str, str] | None = None) -> dict[str, str]:
    """``base`` (this process's environment by default) with ``domain`` as ROS_DOMAIN_ID,
    discovery on this host."""
    return dict(os.environ if base is None else base, ROS_DOMAIN_ID=str(domain),
                ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")


class Processes:
    """The processes one test starts. Each runs in a session of its own; ``reap`` (also
    at the test's end, whatever it did) sends SIGINT to the group of each one still
    running, SIGKILL after ``grace_s``, and waits until no node process is left on the
    domains the test took: a failed test leaves nothing behind and the next one never
    hears it."""

    def __init__(self, grace_s: float = 15.0) -> None:
        self.grace_s = grace_s
        self.started: list[subprocess.Popen] = []
        self.domains: list[int] = []
        self.outputs: dict[int, tuple[str, str]] = {}  # by pid, what reap read

    def domain(self) -> int:
        """A fresh ROS_DOMAIN_ID, waited on at the end."""
        self.domains.append(fresh_domain())
        return self.domains[-1]

    def start(self, argv: list[str], *, domain: int | None = None, stderr: int | None = None,
              **popen: Any) -> subprocess.Popen:
        """``argv`` started with its output piped (text; stderr piped too unless given,
        e.g. ``subprocess.STDOUT``), in the repository, on ``domain`` if given."""
        if domain is not None:
            popen["env"] = domain_env(domain, popen.get("env"))
        proc = subprocess.Popen([str(a) for a in argv], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE if stderr is None else stderr,
                                text=True, cwd=popen.pop("cwd", REPO),
                                start_new_session=True, **popen)
        self.started.append(proc)
        return proc

    def line(self, proc: subprocess.Popen) -> str:
        """The next line ``proc`` prints ("" once it ended)."""
        assert proc.stdout is not None
        return proc.stdout.readline()

    def interrupt(self, proc: subprocess.Popen, timeout_s: float = 60) -> tuple[str, str]:
        """SIGINT to ``proc`` alone (as a cell's supervisor stops it); its output once
        ended."""
        proc.send_signal(signal.SIGINT)
        return proc.communicate(timeout=timeout_s)

    def reap(self) -> None:
        """End whatever still runs and wait until the test's domains are empty; each
        process's output not read yet is kept in ``outputs``."""
        unread = [p for p in self.started if p.stdout is not None and not p.stdout.closed]
        for p in self.started:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGINT)
        end = time.monotonic() + self.grace_s
        for p in unread:
            try:
                self.outputs[p.pid] = p.communicate(timeout=max(0.1, end - time.monotonic()))
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                self.outputs[p.pid] = p.communicate()
        for p in self.started:
            if p.poll() is None:  # its output was read by the test: it may still run
                try:
                    p.wait(max(0.1, end - time.monotonic()))
                except subprocess.TimeoutExpired:
                    os.killpg(p.pid, signal.SIGKILL)
                    p.wait()
        for domain in self.domains:
            wait_gone(domain)


@pytest.fixture
def processes() -> Iterator[Processes]:
    """The processes a test starts (``processes.start``), ended and waited for at its end."""
    procs = Processes()
    try:
        yield procs
    finally:
        procs.reap()


def probe_beside_node(module: str, ros_args: list[str], probe: str,
                      *probe_args: str) -> subprocess.CompletedProcess:
    """``probe_beside_nodes`` with one node (``module``: gap_tracking.nodes.NAME); the
    probe's result."""
    result, _, _ = probe_beside_nodes([module.removeprefix("gap_tracking.nodes.")], ros_args,
                                      probe, *probe_args, timeout=60)
    return result


def expect_writers(node: str | None, *topics: str) -> list[str]:
    """The ros args telling ``node`` (None: every node of the process) to count these
    writers ("/topic:n") as matched before it says it is ready."""
    listed = ", ".join(f"'{t}'" for t in topics)
    return ["-p", f"{node + ':' if node else ''}expect_writers:=[{listed}]"]


def probe_beside_nodes(nodes: list[str], ros_args: list[str], probe: str, *probe_args: str,
                       timeout: float = 120) -> tuple[subprocess.CompletedProcess, list[bool],
                                                      list[str]]:
    """Start each of ``nodes`` (gap_tracking.nodes modules) in a process of its own on a
    fresh domain, run a probe script (``probe``: a file of PROBES, ``probe_args`` its argv)
    beside them, end them by SIGINT (SIGKILL after 15 s); the probe's result, whether
    each node was still alive when the probe ended, and each node's output (logs), once
    no process is left on the domain."""
    processes = Processes()
    domain = processes.domain()
    procs = [processes.start([sys.executable, "-m", f"gap_tracking.nodes.{n}", "--ros-args",
                              *ros_args], domain=domain, stderr=subprocess.STDOUT)
             for n in nodes]
    try:
        result = subprocess.run([sys.executable, probe, *probe_args], env=domain_env(domain),
                                capture_output=True, text=True, timeout=timeout, cwd=REPO)
        alive = [p.poll() is None for p in procs]
    finally:
        processes.reap()
    logs = [processes.outputs[p.pid][0] for p in procs]
    return result, alive, logs


def run_cli(*args: str, check: bool = False, timeout: float = 600) -> subprocess.CompletedProcess:
    """Run ``gap-tracking`` in a subprocess and capture its output."""
    proc = subprocess.run([*CLI, *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, cwd=REPO)
    if check and proc.returncode != 0:
        raise AssertionError(f"gap-tracking {' '.join(map(str, args))} failed "
                             f"({proc.returncode}):\n{proc.stderr}")
    return proc


@pytest.fixture(scope="session")
def config() -> Config:
    """The default config."""
    return load_config()


class BagFactory:
    """Renders scenario bags into a session folder, once per (scenario, seed)."""

    def __init__(self, root: Path, config: Config) -> None:
        self.root = root
        self.config = config

    def __call__(self, name: str, seed: int | None = None) -> Path:
        path = self.root / f"{name}_{'default' if seed is None else seed}"
        if not path.exists():
            write_scenario_bag(get_scenario(name), self.config, path, seed=seed, progress=False)
        return path


@pytest.fixture(scope="session")
def scenario_bag(tmp_path_factory: pytest.TempPathFactory, config: Config) -> BagFactory:
    """``scenario_bag("paper_ramp", seed)`` -> path of a rendered bag."""
    return BagFactory(tmp_path_factory.mktemp("bags"), config)


REAL_FRAMES = REPO / "test" / "data" / "meltpool_hs_mit"


def real_recording(out: Path, frames: int = 300) -> Path:
    """A rosbag2 of real mono16 512x512 frames (test/data, MIT licence) at 1 ms and no
    ground truth: a recording of a real process in which no seam is visible."""
    import cv2
    import numpy as np

    from gap_tracking import topics, wire
    from gap_tracking.bagio import BagWriter
    images = [cv2.imread(str(p), cv2.IMREAD_UNCHANGED) for p in sorted(REAL_FRAMES.glob("*.png"))]
    assert len(images) == 3 and all(i.dtype == np.uint16 for i in images)
    with BagWriter(out, {topics.IMAGE: topics.IMAGE_TYPE}) as bag:
        for k in range(frames):
            stamp = 1_700_000_000_000_000_000 + k * 1_000_000
            bag.write(topics.IMAGE, stamp, wire.image(stamp, "ir", "mono16", images[k % 3]))
    return out


def real_camera_config(out: Path) -> Path:
    """A config overlay for the real frames' camera (512x512, beam in the middle)."""
    out.write_text("/**:\n  ros__parameters:\n    camera:\n      width_px: 512\n"
                   "      height_px: 512\n      beam_row_px: 256\n      beam_col_px: 256\n"
                   "      p1_ahead_px: 45\n")
    return out


# The wall-clock tests that hold the graph to 1000 frames/s need a machine that runs the
# chain (measurement + PF + BP, frames in memory, one process) this fast: the graph adds
# DDS, the camera and the recorder on the same two cores. Measured: 11 400-12 900
# frames/s on machines that held 1000 frames/s with no frame lost; 2 600-2 900 on one
# that did not (per-node replay: 2 905 of 10 000 frames lost, 1.5 s behind).
REAL_TIME_CHAIN_FPS = 6000.0


@pytest.fixture(scope="session")
def chain_frames_per_s(scenario_bag: BagFactory, config: Config) -> float:
    """This machine's speed for the wall-clock tests: the chain over the ramp's 1000
    frames in memory, best of three passes (frames/s)."""
    import time

    from gap_tracking.camera.replay import iter_bag_frames
    from gap_tracking.estimation.compensator import BpCompensator
    from gap_tracking.pipeline import FrameTracker
    frames = list(iter_bag_frames(scenario_bag("paper_ramp"), config.camera))
    comp = BpCompensator.load(REPO / "config" / "bp_compensator.json")
    best = 0.0
    for _ in range(3):
        t0 = time.perf_counter()
        n = sum(1 for _ in FrameTracker(config, comp).track(iter(frames)))
        best = max(best, n / (time.perf_counter() - t0))
    return best


def real_time_capable(chain_frames_per_s: float) -> bool:
    """Whether this machine is fast enough to hold the graph to 1000 frames/s."""
    return chain_frames_per_s >= REAL_TIME_CHAIN_FPS
