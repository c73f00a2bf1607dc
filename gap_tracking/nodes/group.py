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

import sys
from gap_tracking.errors import ConfigError
from gap_tracking.nodes.camera_replay import CameraReplayNode
from gap_tracking.nodes.common.process import NodeFactory, run_nodes
from gap_tracking.nodes.gap_estimator import GapEstimatorNode
from gap_tracking.nodes.gap_measurement import GapMeasurementNode
from gap_tracking.nodes.offset_command import OffsetCommandNode
from gap_tracking.nodes.servo_sim import ServoSimNode
from gap_tracking.nodes.weld_sim import WeldSimNode

NODE_CLASSES: dict[str, NodeFactory] = {
    "servo_sim": ServoSimNode, "offset_command": OffsetCommandNode,
    "gap_estimator": GapEstimatorNode, "gap_measurement": GapMeasurementNode,
    "weld_sim": WeldSimNode, "camera_replay": CameraReplayNode}


def run_group(names: list[str], args: list[str] | None = None) -> int:
    """Run the named nodes in this process until they stop; the run's exit code."""
    unknown = [n for n in names if n not in NODE_CLASSES]
    if unknown or not names:
        raise ConfigError(f"unknown node(s) {unknown}; known: {', '.join(NODE_CLASSES)}")
    return run_nodes([NODE_CLASSES[n] for n in names], args)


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
