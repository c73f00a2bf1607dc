"""The whole graph in one process on one executor (the launcher's ``single`` deployment).

``python -m gap_tracking.nodes.all_in_one [camera_replay|weld_sim] --ros-args ...``:
servo, command, estimator, measurement and the frame source named (``camera_replay``,
a bag, by default; ``weld_sim``, a scenario in closed loop).
"""

from __future__ import annotations

import sys

from gap_tracking.nodes.group import NODE_CLASSES, run_group
from gap_tracking.run_spec import SOURCES


def main(args: list[str] | None = None) -> int:
    """Run servo, command, estimator, measurement and the frame source in this process."""
    argv = sys.argv[1:] if args is None else args
    named = argv[:argv.index("--ros-args")] if "--ros-args" in argv else argv
    source = named[0] if named else "camera_replay"
    if len(named) > 1 or source not in SOURCES:
        print(f"gap_tracking: all_in_one takes one frame source of {', '.join(SOURCES)}, "
              f"got {' '.join(named)}", file=sys.stderr)
        return 2
    return run_group([n for n in NODE_CLASSES if n not in SOURCES] + [source], args)


if __name__ == "__main__":
    raise SystemExit(main())
