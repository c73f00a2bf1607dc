"""recorder: chosen topics -> a rosbag2 MCAP bag (readable by rosbags and the mcap reader).

Subscribes to each topic raw (the CDR bytes, never decoded) and writes them
with the receive time on the node's clock as log time (bag time under
``use_sim_time``). On SIGINT or SIGTERM the bag is closed complete and
readable, after recording what was still queued (until nothing has come for
``common.QUIET_S``). Parameters: ``output`` (bag
folder, must not exist), ``topics`` (names; their types come from
gap_tracking.topics).
"""

from __future__ import annotations

import importlib
import socket
from typing import Any

from rclpy.context import Context
from rclpy.node import Node

from gap_tracking import topics
from gap_tracking.bagio import BagWriter
from gap_tracking.errors import ConfigError
from gap_tracking.nodes.common.diagnostics import Diagnostics
from gap_tracking.nodes.common.local_bus import LocalBus
from gap_tracking.nodes.common.params import declare_read_only
from gap_tracking.nodes.common.process import GapTrackingNode, run_nodes
from gap_tracking.nodes.common.qos import STREAM_QOS, camera_qos
from gap_tracking.nodes.common.readiness import Readiness


def message_class(type_name: str) -> type:
    """The rclpy class of 'pkg/msg/Type'."""
    pkg, _, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


# The recorder's parameters (name: default, description).
PARAMETERS: dict[str, tuple[Any, str]] = {
    "output": ("", "the run bag to write (a new folder; MCAP)"),
    "topics": (list(topics.RECORDED), "the topics to record besides the frames' "
                                      "(/camera/ir/image_raw: add it to record the frames)"),
}


class RecorderNode(GapTrackingNode, Node):
    """Records topics to MCAP."""

    def __init__(self, bus: LocalBus | None = None, context: Context | None = None) -> None:
        super().__init__("recorder", context=context)
        p = {name: declare_read_only(self, name, default, doc).value
             for name, (default, doc) in PARAMETERS.items()}
        output, wanted = p["output"], list(p["topics"])
        if not output:
            raise ConfigError("recorder needs the parameter output (a new bag folder)")
        unknown = [t for t in wanted if t not in topics.TYPES]
        if unknown:
            raise ConfigError(f"recorder: unknown topic(s) {', '.join(unknown)}")
        self.writer = BagWriter(output, {t: topics.TYPES[t] for t in wanted})
        self.writer.__enter__()
        self.counts = {t: 0 for t in wanted}
        # Diagnostics is also what tells, after SIGINT, that the queues are empty.
        self.diag = Diagnostics(self, "recording", socket.gethostname())  # the disk's host
        # Readiness from DDS matching (common.readiness.Readiness, ``expect_writers``): the
        # replay starts only once every expected writer is matched with our readers.
        self.ready = Readiness(self, bus=bus)
        image_qos = camera_qos(self)  # a live driver's stream, or the replay's lossless one
        for t in wanted:
            qos = image_qos if t == topics.IMAGE else STREAM_QOS
            self.ready.subscription(message_class(topics.TYPES[t]), t,
                                    lambda raw, t=t: self.on_message(t, raw), qos,
                                    local=False)  # every writer, in any process
        self.get_logger().info(f"recording {len(wanted)} topics to {output}")

    def report(self) -> dict[str, Any]:
        """The run report: the node's counters and the messages recorded per topic."""
        return {**super().report(), "recorded": dict(self.counts)}

    def on_message(self, topic: str, raw: bytes) -> None:
        """Write one serialized message."""
        self.diag.received()
        self.writer.write(topic, self.now_ns(), raw)
        self.counts[topic] += 1
        self.diag.count("messages")

    def destroy_node(self) -> None:
        """Close the bag (complete and readable) before the node goes."""
        writer, self.writer = getattr(self, "writer", None), None
        if writer is not None:
            writer.__exit__(None, None, None)
            self.get_logger().info("bag closed: " + ", ".join(
                f"{t} {n}" for t, n in self.counts.items()))
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """Run the node until SIGINT/SIGTERM, then record what is still queued and close."""
    return run_nodes([RecorderNode], args)


if __name__ == "__main__":
    raise SystemExit(main())
