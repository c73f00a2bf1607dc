"""A node process: its nodes, their executor, the stop, the drain and the exit code."""

from __future__ import annotations

import gc
import os
import sys
import time
from typing import Any, Callable, Sequence

import rclpy
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException

from gap_tracking.errors import GapTrackingError
from gap_tracking.nodes.common.diagnostics import Diagnostics
from gap_tracking.nodes.common.local_bus import LocalBus
from gap_tracking.nodes.common.middleware import (ack_wait_s, make_executor, spin,
                                                  use_package_profile)
from gap_tracking.realtime import SCHED_ENV, TailAccount, apply_scheduling
from gap_tracking.nodes.common.report import write_reports
from gap_tracking.run_plan import REPORT_ENV


INTRA_PROCESS_ENV = "GAP_TRACKING_INTRA_PROCESS"  # "0": every message through DDS
DRAIN_MAX_S = 10.0  # on stop, a node works off its queues for at most this long
QUIET_S = 0.3  # ... and is done once no message has come for this long
NodeFactory = Callable[[LocalBus], Any]  # a node class: built with the process's bus


class GapTrackingNode:
    """The contract between a node of this package and ``run_nodes``: a mixin, listed
    before rclpy's ``Node`` (or ``LifecycleNode``) among a node class's bases.

    ``diag`` (Diagnostics) tells when the node's input has gone quiet; ``on_stop()``
    runs once when the spin ends, before the drain, ``on_drained()`` after it;
    ``exit_code`` is what the process exits with (0 unless a node sets another, e.g. a
    replay that failed); ``request_stop()`` ends the process's spin (a replay at the
    end of its bag).
    """

    diag: Diagnostics
    exit_code: int = 0
    stop_flag: list[bool] = [False]  # the process's (run_nodes gives each node its own)

    def request_stop(self) -> None:
        """End the spin of this process's nodes (after they have worked off their
        queues)."""
        self.stop_flag[0] = True

    def on_stop(self) -> None:
        """Called once when the spin ends (nothing by default)."""

    def on_drained(self) -> None:
        """Called once after the drain, when the node has taken its last message (nothing
        by default; e.g. a last report of what it did)."""

    def report(self) -> dict[str, Any]:
        """The node's end-of-run figures, as data (what ``run_nodes`` writes to the run
        report): its counters and its own compute time; nodes add their own."""
        return {"counts": dict(self.diag.counts), "values": dict(self.diag.values),
                "stage": self.diag.stage_figures()}

    def drained(self) -> bool:
        """Nothing left to do: no input message for QUIET_S."""
        return self.diag.quiet(QUIET_S)

    def now_ns(self) -> int:
        """Now on this node's clock (ns): the system clock, or with ``use_sim_time`` the
        ROS time of /clock (a replay's bag time). The frames' ages, the command node's
        watchdog and latency figures, the simulated axis and the recorder's log times read
        it."""
        if not self.sim_time():
            return time.time_ns()
        return self.get_clock().now().nanoseconds  # type: ignore[attr-defined]

    def steady_s(self) -> float:
        """A clock for intervals (s): monotonic, or with ``use_sim_time`` the ROS time, so
        a paused replay is no silence."""
        if not self.sim_time():
            return time.monotonic()
        return self.now_ns() * 1e-9

    def sim_time(self) -> bool:
        """Whether this node runs on /clock (``use_sim_time``, read once)."""
        known = self.__dict__.get("_sim_time")
        if known is None:
            known = bool(self.get_parameter("use_sim_time").value)  # type: ignore[attr-defined]
            self.__dict__["_sim_time"] = known
        return known


def run_nodes(factories: Sequence[NodeFactory], args: list[str] | None = None) -> int:
    """Create nodes, spin them on one executor until stopped; the Jazzy main() pattern.

    The process owns one ``LocalBus`` and hands it to each node it builds; with more
    than one node (and ``GAP_TRACKING_INTRA_PROCESS`` not "0") their topics are served
    in the process. A parameter rclpy refuses, or one of the package's own errors while
    constructing (a parameter out of range, a bad bag), logs one line and exits with
    code 2. SIGINT, SIGTERM or a node's ``request_stop()`` end the spin gracefully: each
    node's ``on_stop()`` (if any) runs, then the executor goes on until every node is
    ``drained`` (at most ``DRAIN_MAX_S``): what upstream had sent is still measured,
    filtered, commanded and recorded. Fast DDS starts with ``middleware.PROFILE`` if unset."""
    import signal
    from rclpy.signals import SignalHandlerOptions
    apply_scheduling(os.environ.get(SCHED_ENV, ""))  # before rclpy starts its threads
    use_package_profile()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = [False]  # a signal or a node's request_stop(); read between callbacks
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: stop.__setitem__(0, True))
    nodes: list[Any] = []  # GapTrackingNode and rclpy Node both
    code = 0
    try:
        bus = LocalBus()
        for make in factories:
            nodes.append(make(bus))
            nodes[-1].stop_flag = stop
        if len(nodes) > 1 and os.environ.get(INTRA_PROCESS_ENV, "1") != "0":
            bus.bind()
        else:
            bus.readers.clear()
        executor = make_executor()
        for n in nodes:
            executor.add_node(n)
        _spin_drain_and_report(executor, nodes, lambda: stop[0])
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ParameterException as exc:  # rclpy refused a parameter (type, range, name)
        print(f"gap_tracking: refused parameter: {exc}", file=sys.stderr, flush=True)
        code = 2
    except GapTrackingError as exc:  # our own checks: a bad parameter value, bag, weights
        print(f"gap_tracking: cannot start: {exc}", file=sys.stderr, flush=True)
        code = 2
    finally:
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown()
    return code or max((n.exit_code for n in nodes), default=0)


def _spin_drain_and_report(executor: Any, nodes: list[Any], stop: Callable[[], bool]) -> None:
    """Spin until ``stop()``, let every node work off its queues, log the run's stage
    times and the process's scheduling tail, and wait until what was sent has arrived."""
    # What start-up built lives as long as the node: take it out of the
    # collector's sight, so a full collection never walks it mid-stream.
    gc.collect()
    gc.freeze()
    tail = TailAccount()
    tail.start()
    spin(executor, stop)
    tail.stop()
    for n in nodes:
        n.on_stop()
    deadline = time.monotonic() + DRAIN_MAX_S
    while rclpy.ok() and not all(n.drained() for n in nodes) and \
            time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    for n in nodes:
        n.on_drained()
        line = n.diag.stage_summary() if hasattr(n, "diag") else None
        if line:
            n.get_logger().info(line)
    write_reports(nodes, os.environ.get(REPORT_ENV, ""), {"tail": tail.figures()})
    if nodes:
        nodes[0].get_logger().info(f"{'+'.join(n.get_name() for n in nodes)}: "
                                   f"{tail.line()}")
    # A reliable writer that goes away takes what its readers have not yet acknowledged
    # with it (a lagging recorder lost the last 100 ms of frames): wait until every
    # message sent has reached every matched reader, for a bounded time (ack_wait_s).
    deadline = time.monotonic() + ack_wait_s()
    for pub in [pub for n in nodes for pub in n.publishers]:
        pub.wait_for_all_acked(Duration(seconds=max(deadline - time.monotonic(), 0.05)))
