"""A node's diagnostics (nodes.common.diagnostics): what counts as input, what as work."""

from __future__ import annotations

import time

import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.context import Context
from rclpy.node import Node

from gap_tracking.nodes.common.diagnostics import Diagnostics


def test_a_repeated_state_is_input_but_no_work_to_drain() -> None:
    """A held setpoint that keeps coming: the node is not warned of a stopped input, yet
    its process may stop draining (``quiet``); once nothing comes, the warning says so."""
    context = Context()
    rclpy.init(context=context)
    try:
        node = Node("diagnostics_test", context=context)
        diag = Diagnostics(node, "test", "device", period_s=60.0, stale_s=0.05)
        sent: list[DiagnosticStatus] = []
        diag.pub.publish = lambda array: sent.extend(array.status)  # type: ignore
        diag.received()  # work: a new command
        end = time.monotonic() + 0.12
        while time.monotonic() < end:  # the same command, again and again
            diag.received(work=False)
            time.sleep(0.01)
        assert diag.quiet(0.05)
        diag.publish()
        assert sent[-1].level == DiagnosticStatus.OK and "no input" not in sent[-1].message
        time.sleep(0.1)  # now nothing comes
        diag.publish()
        assert sent[-1].level == DiagnosticStatus.WARN
        assert sent[-1].message.startswith("no input for")
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
