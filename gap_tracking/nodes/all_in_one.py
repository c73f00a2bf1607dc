"""The whole graph in one process on one executor (the launcher's ``single`` deployment).

``python -m gap_tracking.nodes.all_in_one [camera_replay|weld_sim] --ros-args ...``:
servo, command, estimator, measurement and the frame source named (``camera_replay``,
a bag, by default; ``weld_sim``, a scenario in closed loop).
"""

from __future__ import annotations

import sys

from gap_tracking.nodes.group import NODE_CLASSES, named, run_group
from gap_tracking.run_spec import SOURCES


def main(args: list[str] | None = None) -> int:
    """Run servo, command, estimator, measurement and the frame source in this process."""
    sources = named(args)
    source = sources[0] if sources else "camera_replay"
    if len(sources) > 1 or source not in SOURCES:
        print(f"gap_tracking: all_in_one takes one frame source of {', '.join(SOURCES)}, "
              f"got {' '.join(sources)}", file=sys.stderr)
        return 2
    return run_group([n for n in NODE_CLASSES if n not in SOURCES] + [source], args)


if __name__ == "__main__":
    raise SystemExit(main())
