"""package.xml declares every ROS package the code imports (rosdep installs what it names)."""

from __future__ import annotations

import ast
import importlib.metadata
import xml.etree.ElementTree as ET
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def _imports(folder: Path) -> set[str]:
    """The top-level modules imported anywhere under ``folder`` (in functions too)."""
    names: set[str] = set()
    for path in folder.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names.update(a.name.split(".")[0] for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
    return names


def _ros_packages(modules: set[str]) -> set[str]:
    """Those of ``modules`` that come from ROS 2 packages (distributions named ros-*)."""
    dists = importlib.metadata.packages_distributions()
    return {m for m in modules if any(d.startswith("ros-") for d in dists.get(m, []))}


def _declared(*tags: str) -> set[str]:
    root = ET.parse(REPO / "package.xml").getroot()
    return {e.text.strip() for tag in tags for e in root.iter(tag) if e.text}


def test_every_ros_package_the_code_imports_is_declared() -> None:
    runtime = _ros_packages(_imports(REPO / "gap_tracking"))
    assert {"rclpy", "sensor_msgs", "geometry_msgs"} <= runtime  # the scan sees them
    missing = runtime - _declared("depend", "exec_depend")
    assert not missing, f"imported by gap_tracking/, not in package.xml: {sorted(missing)}"
    tests = _ros_packages(_imports(REPO / "test")) - runtime
    missing = tests - _declared("depend", "exec_depend", "test_depend")
    assert not missing, f"imported by test/, not in package.xml: {sorted(missing)}"


def test_no_ros_package_is_declared_that_nothing_imports() -> None:
    """A declared ROS dependency nothing uses is a stale line (rosdep would install it)."""
    imported = _ros_packages(_imports(REPO / "gap_tracking") | _imports(REPO / "test"))
    ros_declared = {d for d in _declared("depend", "exec_depend", "test_depend")
                    if not d.startswith("python3-") and not d.startswith("ament_")}
    assert not ros_declared - imported, sorted(ros_declared - imported)
