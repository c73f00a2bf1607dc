"""The package builds in a colcon workspace like any ament_python package."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
COLCON = Path(sys.executable).parent / "colcon"


@pytest.mark.slow
@pytest.mark.skipif(not COLCON.exists(), reason="colcon-common-extensions not installed")
def test_colcon_build_installs_console_scripts(tmp_path: Path) -> None:
    src = tmp_path / "src" / "gap_tracking"
    src.mkdir(parents=True)
    for name in ("package.xml", "setup.py", "setup.cfg"):
        shutil.copy(REPO / name, src / name)
    for name in ("resource", "config", "gap_tracking"):
        shutil.copytree(REPO / name, src / name,
                        ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    proc = subprocess.run([str(COLCON), "build", "--event-handlers", "console_direct-"],
                          cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    lib = tmp_path / "install" / "gap_tracking" / "lib" / "gap_tracking"
    for script in ("gap-tracking", "camera_replay", "gap_measurement", "gap_estimator",
                   "offset_command", "servo_sim", "recorder"):
        assert (lib / script).is_file(), script
    share = tmp_path / "install" / "gap_tracking" / "share" / "gap_tracking"
    assert (share / "package.xml").is_file()
    assert (share / "config" / "gap_tracking.yaml").is_file()
    marker = tmp_path / "install" / "gap_tracking" / "share" / "ament_index" / \
        "resource_index" / "packages" / "gap_tracking"
    assert marker.is_file()
