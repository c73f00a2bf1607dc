"""lifecycle_manager: bring managed nodes up through their lifecycle services, then exit.

``python -m gap_tracking.nodes.lifecycle_manager NODE [NODE ...] [--timeout S]
[--ros-args ...]`` waits for each node's ``~/get_state`` and ``~/change_state``
(lifecycle_msgs; names relative to the namespace it runs in), configures the ones
that are unconfigured and activates the inactive ones, in the order given, as a
cell's lifecycle manager (nav2's) would; exits 0 once every one answers
``active``, 1 naming the first that did not within the timeout. ``gap-tracking
launch --nodes`` runs it for the tracker's nodes, which it starts with
``autostart`` false.
"""

from __future__ import annotations

import argparse
import sys
import time

import rclpy
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState

DEFAULT_TIMEOUT_S = 60.0
UP = {"unconfigured": Transition.TRANSITION_CONFIGURE, "inactive": Transition.TRANSITION_ACTIVATE}


def bring_up(node: rclpy.node.Node, names: list[str], deadline: float) -> str | None:
    """Configure and activate each of ``names``; the first that is not active by
    ``deadline`` (monotonic s) with its last state, or None when all are."""
    def call(client: rclpy.client.Client, request: object) -> object:
        future = client.call_async(request)
        rclpy.spin_until_future_complete(node, future,
                                         timeout_sec=max(deadline - time.monotonic(), 0.1))
        return future.result()

    for name in names:
        get = node.create_client(GetState, f"{name}/get_state")
        change = node.create_client(ChangeState, f"{name}/change_state")
        state = "unknown"
        while time.monotonic() < deadline:
            if not (get.service_is_ready() and change.service_is_ready()):
                rclpy.spin_once(node, timeout_sec=0.05)
                continue
            answer = call(get, GetState.Request())
            state = answer.current_state.label if answer is not None else "unknown"
            if state == "active":
                break
            if state in UP:
                call(change, ChangeState.Request(transition=Transition(id=UP[state])))
            else:
                rclpy.spin_once(node, timeout_sec=0.05)
        if state != "active":
            return f"{name} ({state})"
    return None


def main(args: list[str] | None = None) -> int:
    """Bring the named nodes up; 0 when all are active, 1 otherwise."""
    argv = sys.argv[1:] if args is None else args
    ours = argv[:argv.index("--ros-args")] if "--ros-args" in argv else argv
    parser = argparse.ArgumentParser(prog="lifecycle_manager")
    parser.add_argument("nodes", nargs="+")
    parser.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT_S)
    a = parser.parse_args(ours)
    rclpy.init(args=["lifecycle_manager", *argv[len(ours):]])
    node = rclpy.create_node("lifecycle_manager")
    try:
        late = bring_up(node, a.nodes, time.monotonic() + a.timeout)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    if late is not None:
        print(f"lifecycle_manager: {late} not active within {a.timeout:g} s", file=sys.stderr)
        return 1
    print(f"lifecycle_manager: {', '.join(a.nodes)} active", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
