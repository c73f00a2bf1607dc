"""All five nodes in one process on one executor (the low-latency deployment mode)."""

from __future__ import annotations

from gap_tracking.nodes.camera_replay import CameraReplayNode
from gap_tracking.nodes.common import run_nodes
from gap_tracking.nodes.gap_estimator import GapEstimatorNode
from gap_tracking.nodes.gap_measurement import GapMeasurementNode
from gap_tracking.nodes.offset_command import OffsetCommandNode
from gap_tracking.nodes.servo_sim import ServoSimNode


def main(args: list[str] | None = None) -> int:
    """Run servo, command, estimator, measurement and camera in this process."""
    holder: list[CameraReplayNode] = []

    def camera() -> CameraReplayNode:
        holder.append(CameraReplayNode())
        return holder[0]
    code = run_nodes([ServoSimNode, OffsetCommandNode, GapEstimatorNode, GapMeasurementNode,
                      camera], args)
    return code or (getattr(holder[0], "exit_code", 0) if holder else 0)


if __name__ == "__main__":
    raise SystemExit(main())
