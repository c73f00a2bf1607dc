"""Scheduling classes for the graph's processes: SCHED_FIFO + mlockall, or nice (no ROS).

The launcher gives each process its class through the environment
(``SCHED_ENV``); the process applies it before it starts any thread, so
the DDS threads it creates afterwards inherit it.
"""

from __future__ import annotations

import ctypes
import os
import sys

SCHED_ENV = "GAP_TRACKING_SCHED"  # "fifo:PRIORITY" or "nice:N", set per process by the launcher


def apply_scheduling(spec: str) -> str:
    """Put this process (and the threads it starts afterwards) on a scheduling class.

    ``fifo:P``: SCHED_FIFO at priority P with all memory locked (``mlockall``), as the
    ROS 2 real-time guides do for a control loop; ``nice:N``: normal scheduling at
    nice N (a recorder below the critical path). "" leaves it alone. Needs root or
    CAP_SYS_NICE for fifo; what could not be applied is returned (and printed), not
    raised: the node still runs.
    """
    if not spec:
        return ""
    kind, _, value = spec.partition(":")
    try:
        if kind == "fifo":
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(value)))
            libc = ctypes.CDLL(None, use_errno=True)
            if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
                raise OSError(ctypes.get_errno(), "mlockall failed")
        elif kind == "nice":
            os.setpriority(os.PRIO_PROCESS, 0, int(value))
        else:
            raise ValueError(f"{SCHED_ENV}={spec!r}: expected fifo:P or nice:N")
    except (OSError, ValueError) as exc:
        message = f"gap_tracking: scheduling {spec!r} not applied: {exc}"
        print(message, file=sys.stderr, flush=True)
        return message
    return ""


MCL_CURRENT, MCL_FUTURE = 1, 2  # <sys/mman.h>
