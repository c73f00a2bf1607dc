"""All five nodes in one process on one executor (the launcher's ``single`` deployment)."""

from __future__ import annotations

from gap_tracking.nodes.group import NODE_CLASSES, run_group


def main(args: list[str] | None = None) -> int:
    """Run servo, command, estimator, measurement and camera in this process."""
    return run_group(list(NODE_CLASSES), args)


if __name__ == "__main__":
    raise SystemExit(main())
