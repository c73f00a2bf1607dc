"""In-process delivery between the nodes of one process (ROS 2's intra-process
communication, which rclpy lacks)."""

from __future__ import annotations

from collections import deque
from typing import TYPE_CHECKING, Any, Callable

from rclpy.clock import ClockType
from rclpy.duration import Duration
from rclpy.time import Time

if TYPE_CHECKING:
    from gap_tracking.nodes.common.readiness import Readiness


class LocalBus:
    """Delivery between the nodes of one process without DDS: ROS 2's intra-process
    communication, which rclpy lacks.

    In a process that runs several nodes (``nodes.group``: the cell and single
    deployments), a subscription to a topic that a node of the same process writes
    is served in the process: the writer's ``publish`` calls the reader's callback
    with the same CDR bytes, then sends the message on DDS to the other processes
    (the recorder, a robot cell). Frame -> measurement -> estimate -> command then
    runs inside one callback, and the command leaves after one DDS write instead of
    four round trips through the executor.

    A writer made with ``out_first`` (the commands: they leave for the robot) sends
    on DDS first and serves the readers of its process after the delivery under way
    has returned. A reader served in the process hears only the writers of its
    process on that topic. A callback is never re-entered: a message for a callback that is still
    running waits until the outermost delivery returns. Subscriptions created with
    ``local=False`` always stay on DDS (the frame source's: it paces itself on its
    executor's timers).

    A process has one bus, made by ``run_nodes`` and handed to each node it builds;
    a node built alone (a test's) has a bus of its own.
    """

    def __init__(self) -> None:
        self.enabled = False
        self.writers: dict[str, list["LocalPublisher"]] = {}
        # By resolved topic name; each reader with the topic's name in the code.
        self.readers: dict[str, list[tuple["Readiness", Any, Callable[[bytes], None],
                                           str]]] = {}
        self._active: set[Callable[[bytes], None]] = set()
        self._deferred: deque[tuple[Callable[[bytes], None], bytes]] = deque()
        self.sim_nodes: list[Any] = []  # the process's nodes on use_sim_time, once bound

    def bind(self) -> list[str]:
        """Serve in the process every local subscription whose topic a node of this
        process writes; the topics so bound."""
        bound = []
        for topic, readers in self.readers.items():
            writers = self.writers.get(topic)
            if not writers:
                continue
            for readiness, sub, callback, name in readers:
                on_sim = getattr(readiness.node, "sim_time", None)  # a GapTrackingNode's
                if on_sim is not None and on_sim() and readiness.node not in self.sim_nodes:
                    self.sim_nodes.append(readiness.node)
                readiness.node.destroy_subscription(sub)
                readiness.local_writers[name] = len(writers)
                for w in writers:
                    w.local.append(callback)
                    w.readiness.local_readers[w.topic] = \
                        w.readiness.local_readers.get(w.topic, 0) + 1
            bound.append(topic)
        self.readers.clear()
        return sorted(bound)

    def tick_clock(self, stamp_ns: int) -> None:
        """A frame at ``stamp_ns`` is about to be served in the process: its nodes on
        ``use_sim_time`` take that time now, as /clock would give it, since they hear the
        frame inside the publish, before their executor runs the /clock callback."""
        if self.sim_nodes:
            now = Time(nanoseconds=stamp_ns, clock_type=ClockType.ROS_TIME)
            for node in self.sim_nodes:
                node.get_clock().set_ros_time_override(now)

    def deliver(self, callbacks: list[Callable[[bytes], None]], raw: bytes) -> None:
        """Call each callback with the message, depth first, none re-entered."""
        for callback in callbacks:
            if callback in self._active:
                self._deferred.append((callback, raw))
                continue
            self._active.add(callback)
            try:
                callback(raw)
            finally:
                self._active.discard(callback)
        while self._deferred and not self._active:
            callback, raw = self._deferred.popleft()
            self.deliver([callback], raw)

    def later(self, callbacks: list[Callable[[bytes], None]], raw: bytes) -> None:
        """Call each callback with the message once the delivery under way has returned
        (now, if none is)."""
        self._deferred.extend((callback, raw) for callback in callbacks)
        if not self._active:
            self.deliver([], raw)


class LocalPublisher:
    """A DDS publisher of CDR bytes that first serves the readers of its process
    (``bus``); ``pub`` is the rclpy publisher."""

    __slots__ = ("pub", "topic", "readiness", "local", "out_first", "bus")

    def __init__(self, pub: Any, topic: str, readiness: "Readiness", out_first: bool,
                 bus: LocalBus) -> None:
        self.bus = bus
        self.pub = pub
        self.topic = topic
        self.readiness = readiness
        self.out_first = out_first
        self.local: list[Callable[[bytes], None]] = []

    def delivered(self, timeout_s: float) -> bool:
        """Wait until every reliable reader has acknowledged what was sent (at most
        ``timeout_s``): a last message before the process exits is not lost with it."""
        return bool(self.pub.wait_for_all_acked(Duration(nanoseconds=int(timeout_s * 1e9))))

    def publish(self, raw: bytes) -> None:
        """Deliver to the process's readers, then send on DDS (``out_first``: send,
        then deliver once the delivery under way has returned)."""
        if not self.local:
            self.pub.publish(raw)
        elif self.out_first:
            self.pub.publish(raw)
            self.bus.later(self.local, raw)
        else:
            self.bus.deliver(self.local, raw)
            self.pub.publish(raw)
