"""tracker: the tracker of a robot cell, measurement, estimator and command in one process.

``ros2 run gap_tracking tracker --ros-args --params-file config/gap_tracking.yaml
--params-file config/tracker.yaml [-r __ns:=/cell1]`` runs ``gap_measurement``,
``gap_estimator`` and ``offset_command`` on one executor, the nodes handing their
messages to each other in the process (``common.local_bus``) and on DDS to the cell:
the camera driver's /camera/ir/image_raw in, /welding_head/cmd_offset and
/welding_head/cmd_twist out. ``config/tracker.yaml`` holds the settings of a live
cell (what ``gap-tracking launch --nodes gap_measurement,gap_estimator,offset_command``
sets: frames older than 10 / 20 ms skipped, the command node activating itself);
``launch/cell.launch.py`` starts the same with ``ros2 launch``.
"""

from __future__ import annotations

from gap_tracking.nodes.group import run_group

TRACKER_NODES = ["offset_command", "gap_estimator", "gap_measurement"]  # downstream first


def main(args: list[str] | None = None) -> int:
    """Run measurement, estimator and command in this process until SIGINT / SIGTERM."""
    return run_group(list(TRACKER_NODES), args)


if __name__ == "__main__":
    raise SystemExit(main())
