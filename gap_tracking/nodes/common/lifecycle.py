"""The lifecycle of the tracker's managed nodes (configure, activate, deactivate)."""

from __future__ import annotations

from typing import Any

from gap_tracking.nodes.common.diagnostics import Diagnostics
from gap_tracking.nodes.common.params import declare_read_only


class ManagedWork:
    """The lifecycle of a tracker node whose config is read and kernels warmed when it is
    built (a bad parameter fails the start, naming it), a mixin before rclpy's
    ``LifecycleNode``: configure and cleanup have nothing left to do, activate starts the
    work (the node then publishes), deactivate stops it (what comes meanwhile is counted
    as ``inactive_inputs`` and dropped). ``autostart`` (true: a plain ``ros2 run``)
    configures and activates it at start; false leaves that to a lifecycle manager
    (``~/change_state``)."""

    active = False

    def manage(self, what: str) -> None:
        """Declare ``autostart`` and, if set, bring the node up now."""
        self._work = what
        if declare_read_only(self, "autostart", True, "configure and activate at start "
                             "(false: a lifecycle manager does)").value:
            self.trigger_configure()  # type: ignore[attr-defined]
            self.trigger_activate()  # type: ignore[attr-defined]

    def on_configure(self, state: Any) -> Any:
        """Built and warmed already: nothing to load."""
        from rclpy.lifecycle import TransitionCallbackReturn
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: Any) -> Any:
        """Take inputs and publish from now on."""
        from rclpy.lifecycle import TransitionCallbackReturn
        self.active = True
        self.get_logger().info(f"active: {self._work}")  # type: ignore[attr-defined]
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: Any) -> Any:
        """Publish nothing until activated again."""
        from rclpy.lifecycle import TransitionCallbackReturn
        self.active = False
        self.get_logger().info(f"inactive: no {self._work}")  # type: ignore[attr-defined]
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: Any) -> Any:
        """Back to unconfigured."""
        from rclpy.lifecycle import TransitionCallbackReturn
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: Any) -> Any:
        """Finalized."""
        from rclpy.lifecycle import TransitionCallbackReturn
        self.active = False
        return TransitionCallbackReturn.SUCCESS

    def inactive(self, diag: "Diagnostics") -> bool:
        """Whether an input must be dropped (the node is not active): counted."""
        if self.active:
            return False
        diag.count("inactive_inputs")
        return True
