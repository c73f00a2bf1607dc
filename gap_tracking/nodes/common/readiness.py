"""Each node's data endpoints, counted as matched in DDS before the replay starts."""

from __future__ import annotations

from typing import Any, Callable, Mapping, Sequence

from rclpy.clock import Clock, ClockType
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import QoSProfile
from std_msgs.msg import Header

from gap_tracking import graph, topics
from gap_tracking.nodes.common.local_bus import LocalBus, LocalPublisher
from gap_tracking.nodes.common.params import declare_read_only
from gap_tracking.nodes.common.qos import QOS_OVERRIDES


class Readiness:
    """Says on topics.GRAPH_READY when this node's endpoints are matched in DDS.

    The ROS graph (``count_subscribers``) knows an endpoint exists before the
    writer and the reader have matched each other in DDS; a frame published
    in between is lost to that reader. So each node counts DDS matches itself:
    readers per publisher (``expect_readers``, "topic:n") and writers per
    subscription (``expect_writers``), both set by the launcher, and while
    all are met it publishes its name on GRAPH_READY, ten times a second. The
    replay starts once every node it waits for (``wait_ready``) has said so.
    """

    def __init__(self, node: Node, role: str | None = None, modes: graph.Modes = None,
                 bus: LocalBus | None = None) -> None:
        self.node = node
        self.bus = LocalBus() if bus is None else bus  # the process's in-process delivery
        # A node of the graph (``role``: its name in gap_tracking.graph) creates a data
        # endpoint only where the graph's table says, in its ``modes`` (graph.MODES).
        self.role = role
        self.modes = graph.modes_of(role, modes if modes is not None else {}) \
            if role is not None else None
        self.readers = topic_counts(declare_read_only(node, "expect_readers", [""]).value)
        self.writers = topic_counts(declare_read_only(node, "expect_writers", [""]).value)
        self.matched_readers: dict[str, int] = {}
        self.matched_writers: dict[str, int] = {}
        self.local_readers: dict[str, int] = {}  # served in the process (LocalBus)
        self.local_writers: dict[str, int] = {}
        self.pub = node.create_publisher(Header, topics.relative(topics.GRAPH_READY), 10)
        self.gate: Callable[[], bool] | None = None  # a further condition of the node's own
        # On the steady clock: under use_sim_time no /clock comes before the first frame,
        # and the first frame waits for this.
        self._timer = node.create_timer(0.1, self._announce,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))

    def publisher(self, msg_type: type, topic: str, qos: QoSProfile,
                  out_first: bool = False,
                  deadline_missed: Callable[[Any], None] | None = None
                  ) -> LocalPublisher | None:
        """A publisher of CDR bytes whose matched readers are counted; it also serves
        the readers of its process (``LocalBus``), after DDS with ``out_first``;
        ``deadline_missed`` is called when a deadline of ``qos`` passed without a message.
        None when the graph's table has this node not publish the topic in its modes."""
        if not self._in_graph(topic, True):
            return None
        events = PublisherEventCallbacks(
            matched=lambda info: self.matched_readers.__setitem__(topic, info.current_count),
            deadline=deadline_missed)
        dds = self.node.create_publisher(msg_type, topics.relative(topic), qos,
                                         event_callbacks=events,
                                         qos_overriding_options=QOS_OVERRIDES)
        pub = LocalPublisher(dds, topic, self, out_first, self.bus)
        # In-process delivery by the resolved name: namespaces and remaps apply to it too.
        self.bus.writers.setdefault(dds.topic_name, []).append(pub)
        return pub

    def subscription(self, msg_type: type, topic: str, callback: Callable[[bytes], None],
                     qos: QoSProfile, local: bool = True) -> Any:
        """A raw (CDR bytes) subscription whose matched writers are counted; with
        ``local``, served in the process when a node of it writes the topic. None when
        the graph's table has this node not subscribe the topic in its modes."""
        if not self._in_graph(topic, False):
            return None
        events = SubscriptionEventCallbacks(
            matched=lambda info: self.matched_writers.__setitem__(topic, info.current_count))
        sub = self.node.create_subscription(msg_type, topics.relative(topic), callback, qos,
                                            raw=True, event_callbacks=events,
                                            qos_overriding_options=QOS_OVERRIDES)
        if local:
            self.bus.readers.setdefault(sub.topic_name, []).append((self, sub, callback,
                                                                    topic))
        return sub

    def _in_graph(self, topic: str, publishes: bool) -> bool:
        return self.role is None or graph.creates(self.role, topic, publishes, self.modes)

    def missing(self) -> list[str]:
        """What is not matched yet, e.g. ['/gap/measurement readers 1/2']; a reader or
        writer served in the process counts as matched."""
        def have(matched: dict[str, int], local: dict[str, int], t: str) -> int:
            return matched.get(t, 0) + local.get(t, 0)
        out = [f"{t} readers {have(self.matched_readers, self.local_readers, t)}/{n}"
               for t, n in self.readers.items()
               if have(self.matched_readers, self.local_readers, t) < n]
        return out + [f"{t} writers {have(self.matched_writers, self.local_writers, t)}/{n}"
                      for t, n in self.writers.items()
                      if have(self.matched_writers, self.local_writers, t) < n]

    def _announce(self) -> None:
        if not self.missing() and (self.gate is None or self.gate()):
            self.pub.publish(Header(frame_id=self.node.get_name()))


class StartGate:
    """What a frame source waits for before its first frame: ``wait_topics`` ({topic: n}
    subscribers in the ROS graph or served in the process), its own ``Readiness`` (its
    writers matched in DDS) and the nodes named in ``wait_ready`` having said on
    topics.GRAPH_READY that theirs are."""

    def __init__(self, ready: Readiness, wait_topics: Mapping[str, int],
                 wait_ready: Sequence[str]) -> None:
        self.ready = ready
        self.wait_topics = dict(wait_topics)
        self.wait_ready = [n for n in wait_ready if n]
        self.ready_nodes: set[str] = set()
        ready.node.create_subscription(Header, topics.relative(topics.GRAPH_READY),
                                       self._on_ready, 10)

    def _on_ready(self, msg: Header) -> None:
        self.ready_nodes.add(msg.frame_id)

    def _subscribers(self, topic: str) -> int:
        return (self.ready.node.count_subscribers(topics.relative(topic))
                + self.ready.local_readers.get(topic, 0))

    def missing(self) -> list[str]:
        """What is not there yet, e.g. ['/camera/ir/image_raw subscribers (0/1)']."""
        out = [f"{t} subscribers ({self._subscribers(t)}/{n})"
               for t, n in self.wait_topics.items() if self._subscribers(t) < n]
        return out + self.ready.missing() + [f"{name} not ready" for name in self.wait_ready
                                             if name not in self.ready_nodes]


def topic_counts(items: Sequence[str]) -> dict[str, int]:
    """{topic: n} from parameters like "/topic:n" ("/topic" alone: n = 1; "" skipped)."""
    out = {}
    for item in items:
        name, sep, n = item.rpartition(":")
        if item:
            out[name if sep else item] = int(n) if sep else 1
    return out
