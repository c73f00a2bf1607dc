"""package.xml declares every ROS package the code imports (rosdep installs what it names)."""

from __future__ import annotations

import ast
import importlib.metadata
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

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
    # launch/cell.launch.py's: ros2 launch is not on the package index here, so these are
    # not installed to be recognised; they are ROS packages all the same.
    imported |= _imports(REPO / "launch") & {"launch", "launch_ros"}
    ros_declared = {d for d in _declared("depend", "exec_depend", "test_depend")
                    if not d.startswith("python3-") and not d.startswith("ament_")
                    and d not in ROSDEP_KEYS_FOR_NOBLE}
    assert not ros_declared - imported, sorted(ros_declared - imported)


# The non-ROS rosdep keys package.xml may use: each has a rule for Ubuntu noble in
# ros/rosdistro rosdep/python.yaml (read at commit 000730dc5f91). A key outside this
# list must be looked up there before it is added; one without a noble rule breaks
# `rosdep install` for every user.
ROSDEP_KEYS_FOR_NOBLE = {"python3-numpy", "python3-opencv", "python3-yaml", "python3-tqdm",
                         "python3-matplotlib", "python3-pytest", "python3-pytest-benchmark",
                         "python3-pytest-timeout", "mcap-ros2-support",
                         "python3-pytest-xdist"}  # ubuntu: every release (at 8468e88ccd)


def test_every_python_rosdep_key_has_a_rule_for_jazzys_platform() -> None:
    declared = _declared("depend", "exec_depend", "test_depend")
    python_keys = {d for d in declared if d.startswith("python3-") or d.endswith("-pip")
                   or d == "mcap-ros2-support"}
    assert python_keys, "the scan sees no Python keys"
    assert python_keys <= ROSDEP_KEYS_FOR_NOBLE, sorted(python_keys - ROSDEP_KEYS_FOR_NOBLE)


def test_every_library_without_a_rosdep_key_is_an_install_requirement() -> None:
    """What rosdep cannot install, pip must: the package's own install_requires."""
    setup = (REPO / "setup.py").read_text()
    for dist in ("numba", "torch", "rosbags", "mcap"):
        assert f'"{dist}>=' in setup, dist


def test_compiled_linear_algebra_has_scipy_among_the_install_requirements() -> None:
    """numba's np.linalg in a compiled kernel calls SciPy's LAPACK: without scipy the
    process aborts at the kernel's first call (no Python exception), and nothing else of
    the package's requirements brings it."""
    kernels = [p for p in (REPO / "gap_tracking").rglob("*.py")
               if "@njit" in p.read_text() and "np.linalg." in p.read_text()]
    assert kernels, "the scan sees no compiled kernel with np.linalg"
    assert '"scipy>=' in (REPO / "setup.py").read_text(), [str(p) for p in kernels]


@pytest.mark.slow
def test_make_tests_two_passes_run_every_test_exactly_once() -> None:
    """``make test`` runs the suite in two passes chosen by marker (the lock-step ones on
    two workers, the wall-clock ones alone): together they collect every test, and none
    twice."""
    import re
    import subprocess
    import sys
    recipe = (REPO / "Makefile").read_text().split("\ntest: setup\n", 1)[1].split("\n\n")[0]
    passes = re.findall(r'pytest -q (?:-n \d+ )?(?:--dist \w+ )?-m "([^"]+)"', recipe)
    assert len(passes) == 2, recipe

    def collected(mark: str) -> tuple[set[str], int]:
        """The tests a pass selects, and how many the suite has in all."""
        out = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q",
                              "-p", "no:cacheprovider", "-m", mark], cwd=REPO, text=True,
                             capture_output=True, check=True).stdout
        total = re.search(r"(\d+)/(\d+) tests collected", out)
        assert total, out[-500:]
        return {line for line in out.splitlines() if "::" in line}, int(total[2])
    (first, every), (second, every_again) = (collected(m) for m in passes)
    assert first and second and not first & second
    assert len(first) + len(second) == every == every_again
