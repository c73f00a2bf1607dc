"""A live tracker skips inputs too old to act on (``max_frame_age_s``): real node
processes over DDS, fed by a probe that stamps on the system clock."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from conftest import PROBES, expect_writers, fresh_domain, probe_beside_nodes
from gap_tracking.nodes.common.frame_age import CLOCK_OFF_NS
from gap_tracking.units import NS

pytestmark = pytest.mark.graph

# The nodes' limit here: far above any delivery delay on a loaded machine (0.2 s was
# exceeded once by a fresh frame in CI). A late frame is older than it but not so old
# that its stamp is taken for another clock.
MAX_AGE_S = 0.6
LATE_NS = int(0.9 * CLOCK_OFF_NS)
assert MAX_AGE_S * NS < LATE_NS < CLOCK_OFF_NS

PROBE = str(PROBES / "frame_age.py")


def test_a_live_tracker_skips_frames_older_than_max_frame_age() -> None:
    """Frames stamped now are measured; frames 0.9 s old are skipped and counted; frames
    10 s old too, with an error line that names the cause (a camera stamping on another
    clock). The estimator skips old measurements the same way."""
    params = ["-p", f"max_frame_age_s:={MAX_AGE_S}",
              "-p", "camera_qos:=reliable",  # every frame counted: none may be lost
              *expect_writers("gap_measurement", "/camera/ir/image_raw:1"),
              *expect_writers("gap_estimator", "/gap/measurement:2")]
    probe, alive, logs = probe_beside_nodes(["gap_measurement", "gap_estimator"], params,
                                            PROBE, str(LATE_NS))
    assert probe.returncode == 0, probe.stderr[-2000:]
    assert all(alive), logs
    fresh, stale, stale_count, est_fresh, est_stale, est_count = map(int, probe.stdout.split())
    assert (fresh, stale, stale_count) == (20, 0, 40), logs[0]
    assert (est_fresh, est_stale, est_count) == (10, 0, 10), logs[1]
    assert "the camera does not stamp on this clock" in logs[0]
    assert "skipped 40 of 61 frames, older than max_frame_age_s (600 ms)" in logs[0]
    assert "skipped 10 of 41 measurements" in logs[1]  # 20 from the probe, 21 measured


@pytest.mark.lockstep  # a refusal before anything starts
def test_max_frame_age_must_not_be_negative() -> None:
    env = dict(os.environ, ROS_DOMAIN_ID=str(fresh_domain()),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    proc = subprocess.run([sys.executable, "-m", "gap_tracking.nodes.gap_measurement",
                           "--ros-args", "-p", "max_frame_age_s:=-1.0"], env=env,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "max_frame_age_s must be >= 0, got -1.0" in proc.stderr
    assert "Traceback" not in proc.stderr
