"""recorder: chosen topics -> a rosbag2 MCAP bag (readable by rosbags and the mcap reader).

Subscribes to each topic raw (the CDR bytes, never decoded) and writes them
with the receive time as log time. On SIGINT or SIGTERM the bag is closed
complete and readable, after recording what was still queued (until
nothing has come for ``QUIET_S``). Parameters: ``output`` (bag folder, must not exist),
``topics`` (names; their types come from gap_tracking.topics).
"""

from __future__ import annotations

import importlib
import time

from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from std_msgs.msg import Header

from gap_tracking import topics
from gap_tracking.bagio import BagWriter
from gap_tracking.errors import ConfigError
from gap_tracking.nodes.common import CAMERA_QOS, STREAM_QOS, run_nodes

QUIET_S = 0.3  # after SIGINT, record until nothing has come for this long
DEFAULT_TOPICS = [topics.GROUND_TRUTH, topics.MEASUREMENT, topics.ESTIMATE, topics.ESTIMATE_PF,
                  topics.ESTIMATE_KF, topics.CMD_TWIST, topics.CMD_OFFSET, topics.HEAD_POSITION,
                  topics.FRAME_SENT, topics.CMD_SENT]


def message_class(type_name: str) -> type:
    """The rclpy class of 'pkg/msg/Type'."""
    pkg, _, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


class RecorderNode(Node):
    """Records topics to MCAP."""

    def __init__(self) -> None:
        super().__init__("recorder")
        output = self.declare_parameter("output", "").value
        wanted = list(self.declare_parameter("topics", DEFAULT_TOPICS).value)
        if not output:
            raise ConfigError("recorder needs the parameter output (a new bag folder)")
        unknown = [t for t in wanted if t not in topics.TYPES]
        if unknown:
            raise ConfigError(f"recorder: unknown topic(s) {', '.join(unknown)}")
        self.writer = BagWriter(output, {t: topics.TYPES[t] for t in wanted})
        self.writer.__enter__()
        self.counts = {t: 0 for t in wanted}
        self.last_write = time.monotonic()
        # Readiness from DDS matching (not the ROS graph): the replay starts only
        # once every expected writer is matched with our readers.
        expect = {}
        for item in self.declare_parameter("expect_publishers", [""]).value:
            name, _, n = item.rpartition(":")
            if name:
                expect[name] = int(n)
        self.expected = expect
        self.matched = {t: 0 for t in wanted}
        for t in wanted:
            qos = CAMERA_QOS if t == topics.IMAGE else STREAM_QOS
            events = SubscriptionEventCallbacks(
                matched=lambda info, t=t: self.matched.__setitem__(t, info.current_count))
            self.create_subscription(message_class(topics.TYPES[t]), t,
                                     lambda raw, t=t: self.on_message(t, raw), qos, raw=True,
                                     event_callbacks=events)
        self.pub_ready = self.create_publisher(Header, topics.RECORDER_READY, 10)
        self.create_timer(0.1, self.on_ready_check)
        self.get_logger().info(f"recording {len(wanted)} topics to {output}")

    def on_ready_check(self) -> None:
        """Announce readiness while every expected writer is matched."""
        if all(self.matched.get(t, 0) >= n for t, n in self.expected.items()):
            self.pub_ready.publish(Header(frame_id="ready"))

    def on_message(self, topic: str, raw: bytes) -> None:
        """Write one serialized message."""
        self.writer.write(topic, time.time_ns(), raw)
        self.counts[topic] += 1
        self.last_write = time.monotonic()

    def drained(self) -> bool:
        """Nothing written for QUIET_S: the queues are empty (used after SIGINT)."""
        return time.monotonic() - self.last_write > QUIET_S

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
    holder: list[RecorderNode] = []

    def make() -> RecorderNode:
        holder.append(RecorderNode())
        return holder[0]
    return run_nodes([make], args, drained=lambda: not holder or holder[0].drained())


if __name__ == "__main__":
    raise SystemExit(main())
