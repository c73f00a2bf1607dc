"""In-process delivery between the nodes of one process (nodes.common.local_bus.LocalBus)."""

from __future__ import annotations

from typing import Callable, Iterator

import pytest
import rclpy
from geometry_msgs.msg import PointStamped
from rclpy.node import Node
from rclpy.parameter import Parameter

from gap_tracking import wire
from gap_tracking.nodes.common.local_bus import LocalBus
from gap_tracking.nodes.common.qos import STREAM_QOS
from gap_tracking.nodes.common.readiness import Readiness


def test_delivery_is_depth_first_and_never_re_enters_a_callback() -> None:
    bus = LocalBus()
    calls: list[str] = []

    def a(raw: bytes) -> None:
        calls.append(f"a{raw.decode()}")
        if raw == b"1":
            bus.deliver([b_, a], b"2")  # a is running: its message waits
            calls.append("a1 done")

    def b_(raw: bytes) -> None:
        calls.append(f"b{raw.decode()}")

    bus.deliver([a], b"1")
    assert calls == ["a1", "b2", "a1 done", "a2"]


def test_later_runs_after_the_delivery_under_way() -> None:
    bus = LocalBus()
    calls: list[str] = []

    def servo(raw: bytes) -> None:
        calls.append("servo")

    def command(raw: bytes) -> None:
        bus.later([servo], raw)  # the command has left; the servo hears it afterwards
        calls.append("command sent")

    def estimator(raw: bytes) -> None:
        bus.deliver([command], raw)
        calls.append("estimate sent")

    bus.deliver([estimator], b"x")
    assert calls == ["command sent", "estimate sent", "servo"]
    bus.later([servo], b"y")  # nothing under way: at once
    assert calls[-1] == "servo" and len(calls) == 4


@pytest.fixture
def ros() -> Iterator[None]:
    rclpy.init()
    try:
        yield
    finally:
        rclpy.try_shutdown()


def _node(name: str, **expect: list[str]) -> Node:
    return Node(name, parameter_overrides=[
        Parameter(k, Parameter.Type.STRING_ARRAY, v) for k, v in expect.items()])


def test_a_bound_topic_is_served_in_the_process_and_counts_as_matched(
        ros: None) -> None:
    bus = LocalBus()
    writer = _node("writer", expect_readers=["/t:1"])
    reader = _node("reader", expect_writers=["/t:1"])
    try:
        w, r = Readiness(writer, bus=bus), Readiness(reader, bus=bus)
        pub = w.publisher(PointStamped, "/t", STREAM_QOS)
        got: list[tuple[int, str, float]] = []
        take: Callable[[bytes], None] = lambda raw: got.append(wire.read_point_stamped(raw))
        r.subscription(PointStamped, "/t", take, STREAM_QOS)
        away = r.subscription(PointStamped, "/t", take, STREAM_QOS, local=False)
        assert w.missing() and r.missing()  # nothing matched in DDS yet
        assert bus.bind() == ["/t"]
        assert list(reader.subscriptions) == [away]  # the DDS one stays
        assert w.missing() == [] and r.missing() == []
        pub.publish(wire.point_stamped(7, "cam", 0.25))
        assert got == [(7, "cam", 0.25)]  # delivered in the call, before DDS
    finally:
        writer.destroy_node()
        reader.destroy_node()
