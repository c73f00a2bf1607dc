"""Scheduling classes for the graph's processes: SCHED_FIFO + mlockall, or nice (no ROS).

The launcher gives each process its class through the environment
(``SCHED_ENV``); the process applies it before it starts any thread, so
the DDS threads it creates afterwards inherit it.
"""

from __future__ import annotations

import ctypes
import os
import sys
from typing import Any

RT_PRIORITY = 40  # --realtime: SCHED_FIFO priority of the critical path (world: one below)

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


def realtime_refused(priority: int) -> str | None:
    """Why this process may not run SCHED_FIFO at ``priority`` (None: it may: root or
    CAP_SYS_NICE, or an rtprio limit that high). Tried on the calling thread, which is
    put back on normal scheduling at once; a container without the capability refuses
    root too."""
    try:
        before = os.sched_getscheduler(0), os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        os.sched_setscheduler(0, before[0], before[1])
    except AttributeError:
        return "no SCHED_FIFO on this system"
    except OSError as exc:
        return f"SCHED_FIFO {priority} refused ({exc.strerror}: needs root, CAP_SYS_NICE " \
               "or an rtprio limit)"
    return None


def realtime_by_default(asked: bool | None, beside_a_camera: bool) -> bool:
    """Whether a launch runs real-time: as asked (``--realtime`` / ``--no-realtime``);
    by default beside a cell's own camera where this machine allows it: a tracker that
    shares its cores with a camera driver and a robot interface skips frames it took too
    late otherwise (docs/deployment.md has the figures)."""
    if asked is not None:
        return asked
    return beside_a_camera and realtime_refused(RT_PRIORITY) is None


def realtime_line(asked: bool, by_default: bool = False) -> str:
    """How a launch is scheduled, one line: real-time (asked or by default), whether this
    process may use SCHED_FIFO; else, whether it could."""
    refused = realtime_refused(RT_PRIORITY)
    if not asked:
        could = "not allowed here" if refused else "allowed here"
        return f"launch: normal scheduling (--realtime: SCHED_FIFO {RT_PRIORITY}, {could})"
    if refused:
        return f"launch: --realtime asked, but {refused}; the nodes say what they could apply"
    why = ": the default beside a cell's camera, --no-realtime turns it off" if by_default \
        else ""
    return f"launch: real-time scheduling (SCHED_FIFO {RT_PRIORITY}, memory locked{why})"


def wakeup_floor(seconds: float, period_s: float = 0.001) -> dict[str, float]:
    """The machine's own floor under this process's scheduling: a bare loop waking every
    ``period_s`` on absolute deadlines for ``seconds``, how late each wake-up was (ms:
    p50, p99, p99.9, max; and the wake-ups). What no graph on this machine can beat."""
    import time

    import numpy as np
    n = max(1, int(round(seconds / period_s)))
    late = np.empty(n)
    deadline = time.monotonic() + period_s
    for k in range(n):
        pause = deadline - time.monotonic()
        if pause > 0:
            time.sleep(pause)
        late[k] = max(time.monotonic() - deadline, 0.0)
        deadline += period_s
    ms = late * 1e3
    return {"wakeups": n, "p50_ms": float(np.percentile(ms, 50)),
            "p99_ms": float(np.percentile(ms, 99)), "p999_ms": float(np.percentile(ms, 99.9)),
            "max_ms": float(ms.max())}


class TailAccount:
    """What a process spent outside its own work while it streamed, the tail's usual
    causes: the garbage collector's passes (each one timed, by generation), page faults
    (minor: memory touched for the first time; major: read from disk) and context
    switches (involuntary: the scheduler took the core away) between ``start`` and
    ``stop``; ``line`` says it in one line."""

    def __init__(self) -> None:
        self._t0 = 0.0
        self.passes = [0, 0, 0]  # collections per generation
        self.gc_ms: list[float] = []
        self._usage = None
        self.usage: dict[str, int] = {}

    def _on_gc(self, phase: str, info: dict) -> None:
        import time
        if phase == "start":
            self._t0 = time.perf_counter()
        else:
            self.passes[info["generation"]] += 1
            self.gc_ms.append((time.perf_counter() - self._t0) * 1e3)

    def start(self) -> None:
        """Begin counting."""
        import gc
        import resource
        self._usage = resource.getrusage(resource.RUSAGE_SELF)
        gc.callbacks.append(self._on_gc)

    def stop(self) -> None:
        """End counting."""
        import gc
        import resource
        if self._on_gc in gc.callbacks:
            gc.callbacks.remove(self._on_gc)
        if self._usage is not None:
            now, then = resource.getrusage(resource.RUSAGE_SELF), self._usage
            self.usage = {k: getattr(now, f"ru_{k}") - getattr(then, f"ru_{k}")
                          for k in ("minflt", "majflt", "nvcsw", "nivcsw")}

    def figures(self) -> dict[str, Any]:
        """The counts as data: gc passes by generation, their total and longest time (ms),
        page faults (minor, major), context switches (voluntary, involuntary)."""
        return {"gc_passes": list(self.passes), "gc_ms": sum(self.gc_ms),
                "gc_longest_ms": max(self.gc_ms, default=0.0), **self.usage}

    def line(self) -> str:
        """One line: the passes, their total and longest time, the faults, the
        switches."""
        gc_part = (f"gc {sum(self.passes)} passes (generation 2: {self.passes[2]}), "
                   f"{sum(self.gc_ms):.1f} ms in all, longest {max(self.gc_ms):.2f} ms"
                   if self.gc_ms else "gc 0 passes")
        u = self.usage
        return (f"tail causes while streaming: {gc_part}; page faults {u.get('minflt', 0)} "
                f"minor, {u.get('majflt', 0)} major; context switches {u.get('nvcsw', 0)} "
                f"voluntary, {u.get('nivcsw', 0)} involuntary")


def main(argv: list[str] | None = None) -> int:
    """``python -m gap_tracking.realtime floor SECONDS [SPEC]``: the wake-up floor under
    scheduling SPEC (``apply_scheduling``), one JSON line."""
    import json
    args = sys.argv[1:] if argv is None else argv
    if len(args) not in (2, 3) or args[0] != "floor":
        print("usage: python -m gap_tracking.realtime floor SECONDS [fifo:P|nice:N]",
              file=sys.stderr)
        return 2
    not_applied = apply_scheduling(args[2] if len(args) == 3 else "")
    out: dict[str, object] = dict(wakeup_floor(float(args[1])))
    out["scheduling"] = args[2] if len(args) == 3 and not not_applied else "normal"
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
