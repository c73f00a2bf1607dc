"""The DDS profile a node process starts with: used unless the user has one, valid for
Fast DDS, and what it is for (a stopping node's last messages acknowledged in
milliseconds, not Fast DDS's default heartbeat of 3 s)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from conftest import PROBES, Processes, domain_env, fresh_domain
from gap_tracking.nodes.common.middleware import (CWD_PROFILE, PROFILE, ack_wait_s,
                                                  use_package_profile)

WRITER = PROFILE.read_text()


def test_the_package_profile_is_used_unless_the_user_has_a_profile_or_another_middleware(
        tmp_path: Path) -> None:
    env: dict[str, str] = {}
    assert use_package_profile(env, tmp_path)
    assert env == {"FASTRTPS_DEFAULT_PROFILES_FILE": str(PROFILE)} and ack_wait_s(env) == 1.0
    for own in ({"FASTRTPS_DEFAULT_PROFILES_FILE": "/etc/cell/dds.xml"},
                {"FASTDDS_DEFAULT_PROFILES_FILE": "/etc/cell/dds.xml"},
                {"RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"}):
        env = dict(own)
        assert not use_package_profile(env, tmp_path) and env == own
    assert ack_wait_s({"FASTRTPS_DEFAULT_PROFILES_FILE": "/etc/cell/dds.xml"}) == 3.5
    (tmp_path / CWD_PROFILE).write_text(WRITER)  # Fast DDS reads this one by itself
    env = {}
    assert not use_package_profile(env, tmp_path) and env == {}


def _create_a_publisher(profile: Path) -> str:
    """What rclpy and Fast DDS print (Fast DDS's log goes to stdout) when a node with a
    publisher starts with ``profile``."""
    code = ("import rclpy; from std_msgs.msg import String; rclpy.init(); "
            "n = rclpy.create_node('profile_check'); n.create_publisher(String, 't', 10); "
            "n.destroy_node(); rclpy.shutdown()")
    env = dict(domain_env(fresh_domain()), FASTRTPS_DEFAULT_PROFILES_FILE=str(profile))
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    return done.stdout + done.stderr


def test_fast_dds_takes_the_package_profile_without_an_error(tmp_path: Path) -> None:
    assert "XMLPARSER" not in _create_a_publisher(PROFILE)
    bad = tmp_path / "bad.xml"  # the check can fail: a value Fast DDS refuses
    bad.write_text(WRITER.replace("<nanosec>200000000</nanosec>", "<nanosec>soon</nanosec>"))
    assert "XMLPARSER" in _create_a_publisher(bad)


@pytest.mark.graph
def test_a_reader_acknowledges_each_message_within_a_fraction_of_a_second(
        processes: Processes) -> None:
    """Five messages, each waited for until acknowledged: each wait is one heartbeat
    period, 3.00 s with Fast DDS's default (measured with a profile of one's own that sets
    none), 0.20 s with the package's."""
    domain = processes.domain()
    reader = processes.start([sys.executable, PROBES / "acks.py", "reader"], domain=domain)
    assert processes.line(reader).strip() == "listening"
    writer = processes.start([sys.executable, PROBES / "acks.py", "writer", "5"],
                             domain=domain)
    out, err = writer.communicate(timeout=60)
    assert writer.returncode == 0, err
    longest, *waits = out.split()
    assert float(longest) < 1.0, waits
