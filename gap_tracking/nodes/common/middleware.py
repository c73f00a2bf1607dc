"""What a node process runs on: its executor, and the DDS settings ROS has no QoS for."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Callable, Mapping, MutableMapping

import rclpy

PROFILE = Path(__file__).with_name("fastdds.xml")
PROFILE_ENVS = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")
CWD_PROFILE = "DEFAULT_FASTRTPS_PROFILES.xml"  # what Fast DDS also reads by itself


def use_package_profile(env: MutableMapping[str, str] = os.environ,
                        cwd: Path | None = None) -> bool:
    """Point Fast DDS at this package's profile (``fastdds.xml``: a reliable writer's
    heartbeat every 200 ms and a participant's announcement every 250 ms instead of every
    3 s, so a stopping node's last messages are acknowledged, and a starting one matched
    with those already running, in a fraction of a second) unless another middleware is
    chosen or a Fast DDS profile of the user's own is set; whether it did. Before
    ``rclpy.init``."""
    rmw = env.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    if not rmw.startswith("rmw_fastrtps") or any(env.get(name) for name in PROFILE_ENVS) \
            or not PROFILE.is_file():
        return False
    if ((cwd or Path.cwd()) / CWD_PROFILE).is_file():
        return False
    env[PROFILE_ENVS[0]] = str(PROFILE)
    return True


def ack_wait_s(env: Mapping[str, str] = os.environ) -> float:
    """How long a stopping node waits at most for its readers to acknowledge its last
    messages (s): a reader acknowledges on a heartbeat, every 200 ms with the package's
    profile (1 s), every 3 s by Fast DDS's default (3.5 s). A reader whose process died
    stays matched, never acknowledging, until its lease (20 s) runs out: hence a bound."""
    return 1.0 if env.get(PROFILE_ENVS[0]) == str(PROFILE) else 3.5


def make_executor() -> Any:
    """The executor of a node process: rclpy's EventsExecutor by default.

    Measured here on the whole graph at 1000 frames/s (docs/benchmarks.md):
    the SingleThreadedExecutor's per-callback cost made the graph fall
    behind and drop frames; the EventsExecutor keeps up.
    ``GAP_TRACKING_EXECUTOR=single`` picks the SingleThreadedExecutor.
    """
    if os.environ.get("GAP_TRACKING_EXECUTOR", "events") == "single":
        from rclpy.executors import SingleThreadedExecutor
        return SingleThreadedExecutor()
    from rclpy.experimental import EventsExecutor
    return EventsExecutor()


def spin(executor: Any, stop: Callable[[], bool] = lambda: False) -> None:
    """Spin until the context shuts down (or ``stop()`` says so).

    A loop of ``spin_once`` rather than ``spin()``: the EventsExecutor of the
    Jazzy wheels never dispatches anything from ``spin()`` (a bare timer
    never fires), while ``spin_once`` works; the loop is the same for both executors.
    """
    while rclpy.ok() and not stop():
        executor.spin_once(timeout_sec=0.1)
