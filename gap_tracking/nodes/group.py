"""Several nodes of the graph in one process, on one executor.

``python -m gap_tracking.nodes.group NODE [NODE ...] --ros-args ...`` runs the
named nodes together: what the launcher's deployment modes start (``cell``:
measurement, estimator and command in one process, as beside a real camera
driver and robot interface, and the frame source and servo sim in another;
``single``: all five). Nodes of one process hand their messages to each
other in the process (``common.local_bus``) and send them on DDS to the other
processes. The exit code is the frame source's when it is among them.
"""

from __future__ import annotations

import importlib
import sys
from gap_tracking.errors import ConfigError
from gap_tracking.nodes.common.process import NodeFactory, run_nodes

# Each node's class, in the module of the node's name (gap_tracking.nodes.NAME),
# imported only by a process that runs it: a tracker process never loads the bag reader
# and the renderer's world, a frame source's process never the estimator (0.1-0.2 s of
# CPU less at each start).
NODE_CLASSES: dict[str, str] = {
    "servo_sim": "ServoSimNode", "offset_command": "OffsetCommandNode",
    "gap_estimator": "GapEstimatorNode", "gap_measurement": "GapMeasurementNode",
    "weld_sim": "WeldSimNode", "camera_replay": "CameraReplayNode"}


def node_class(name: str) -> NodeFactory:
    """The class of the node ``name`` (a key of ``NODE_CLASSES``), its module imported."""
    return getattr(importlib.import_module(f"gap_tracking.nodes.{name}"), NODE_CLASSES[name])


def run_group(names: list[str], args: list[str] | None = None) -> int:
    """Run the named nodes in this process until they stop; the run's exit code."""
    unknown = [n for n in names if n not in NODE_CLASSES]
    if unknown or not names:
        raise ConfigError(f"unknown node(s) {unknown}; known: {', '.join(NODE_CLASSES)}")
    return run_nodes([node_class(n) for n in names], args)


def named(args: list[str] | None) -> list[str]:
    """The arguments before ``--ros-args`` (``sys.argv``'s for None)."""
    argv = sys.argv[1:] if args is None else args
    return argv[:argv.index("--ros-args")] if "--ros-args" in argv else list(argv)


def main(args: list[str] | None = None) -> int:
    """Run the nodes named before ``--ros-args``."""
    names = named(args)
    try:
        return run_group(list(names), args)
    except ConfigError as exc:
        print(f"gap_tracking: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
