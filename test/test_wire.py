"""The hand-written CDR of gap_tracking.wire against rclpy's own serialization."""

from __future__ import annotations

import math

import numpy as np
import pytest
from geometry_msgs.msg import PointStamped, PoseWithCovarianceStamped, TwistStamped
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Image, TimeReference

from gap_tracking import wire
from gap_tracking.errors import FrameError
from gap_tracking.measurement.frames import image_to_array

# Frame ids of every length modulo 8, so every padding case is met.
FRAME_IDS = ["", "a", "ab", "abc", "tool0", "camera", "ir_cam7", "welding_head_ir"]
STAMP = 1_700_000_123_456_789_012


def _stamp(header: object, ns: int, frame_id: str) -> None:
    header.stamp.sec, header.stamp.nanosec = ns // wire.NS, ns % wire.NS  # type: ignore
    header.frame_id = frame_id  # type: ignore[attr-defined]


def _same(ours: bytes, msg: object) -> bool:
    """Same length as rclpy's bytes and the same message when rclpy reads ours.

    (Not byte for byte: rclpy leaves its alignment padding uninitialised.)
    """
    return len(ours) == len(serialize_message(msg)) and \
        deserialize_message(ours, type(msg)) == msg


@pytest.mark.parametrize("frame_id", FRAME_IDS)
def test_encoders_match_rclpy(frame_id: str) -> None:
    p = PointStamped()
    _stamp(p.header, STAMP, frame_id)
    p.point.y = -1.25e-4
    assert _same(wire.point_stamped(STAMP, frame_id, -1.25e-4), p)

    q = PoseWithCovarianceStamped()
    _stamp(q.header, STAMP, frame_id)
    q.pose.pose.position.y = 3.5e-5
    q.pose.pose.orientation.w = 1.0
    cov = [0.0] * 36
    for i in (0, 14, 21, 28, 35):  # x, z and the rotations: not estimated, unknown
        cov[i] = 1e6
    cov[7] = 2.5e-11
    q.pose.covariance = cov
    assert _same(wire.pose_with_covariance_stamped(STAMP, frame_id, 3.5e-5, 2.5e-11), q)

    t = TwistStamped()
    _stamp(t.header, STAMP, frame_id)
    t.twist.linear.y = -0.004
    assert _same(wire.twist_stamped(STAMP, frame_id, -0.004), t)

    r = TimeReference(source="camera_replay" + frame_id)
    _stamp(r.header, STAMP, frame_id)
    r.time_ref.sec, r.time_ref.nanosec = 1_797_000_000, 123_456_789
    assert _same(wire.time_reference(STAMP, frame_id, 1_797_000_000_123_456_789,
                                     "camera_replay" + frame_id), r)


@pytest.mark.parametrize("frame_id", FRAME_IDS)
def test_decoders_read_what_rclpy_wrote(frame_id: str) -> None:
    p = PointStamped()
    _stamp(p.header, STAMP, frame_id)
    p.point.y = 7.5e-5
    assert wire.read_point_stamped(serialize_message(p)) == (STAMP, frame_id, 7.5e-5)
    p.point.y = math.nan
    assert math.isnan(wire.read_point_stamped(serialize_message(p))[2])

    q = PoseWithCovarianceStamped()
    _stamp(q.header, STAMP, frame_id)
    q.pose.pose.position.x, q.pose.pose.position.y = 9.0, -2.0e-5
    assert wire.read_pose_y(serialize_message(q)) == (STAMP, frame_id, -2.0e-5)

    t = TwistStamped()
    _stamp(t.header, STAMP, frame_id)
    t.twist.linear.x, t.twist.linear.y = 5.0, 1.5e-3
    assert wire.read_twist_y(serialize_message(t)) == (STAMP, frame_id, 1.5e-3)
    assert wire.stamp_of(serialize_message(t)) == STAMP
    assert wire.stamp_of(wire.with_stamp(serialize_message(t), 42)) == 42


@pytest.mark.parametrize("encoding,frame_id", [("mono8", "ir"), ("mono16", "camera"),
                                               ("bgr8", ""), ("8UC1", "abcdefg")])
def test_image_view_equals_the_decoded_message(encoding: str, frame_id: str) -> None:
    rng = np.random.default_rng(3)
    channels, dtype = (3, np.uint8) if encoding == "bgr8" else \
        (1, np.uint16 if encoding == "mono16" else np.uint8)
    pixels = rng.integers(0, 250, (6, 5, channels)).astype(dtype)
    msg = Image(height=6, width=5, encoding=encoding, is_bigendian=0,
                step=5 * channels * pixels.itemsize, data=pixels.tobytes())
    _stamp(msg.header, STAMP, frame_id)
    raw = serialize_message(msg)
    view = wire.read_image(raw)
    assert (view.stamp_ns, view.frame_id, view.height, view.width, view.encoding, view.step) \
        == (STAMP, frame_id, 6, 5, encoding, msg.step)
    assert np.array_equal(image_to_array(view), image_to_array(deserialize_message(raw, Image)))


def test_truncated_or_foreign_bytes_raise_frame_error() -> None:
    msg = Image(height=4, width=4, encoding="mono8", step=4, data=bytes(16))
    raw = serialize_message(msg)
    with pytest.raises(FrameError):
        wire.read_image(raw[:-3])
    with pytest.raises(FrameError):
        wire.read_point_stamped(b"\x01\x00\x00\x00" + bytes(40))  # big-endian encapsulation
    with pytest.raises(FrameError):
        wire.read_pose_y(wire.point_stamped(STAMP, "x", 1.0))  # too short for a pose


@pytest.mark.parametrize("frame_id", FRAME_IDS)
@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
def test_image_encoder_matches_rclpy(frame_id: str, dtype: type) -> None:
    pixels = (np.arange(12 * 7) * 601 % 65536).astype(dtype).reshape(12, 7)
    encoding = "mono8" if dtype == np.uint8 else "mono16"
    msg = Image(height=12, width=7, encoding=encoding, is_bigendian=0,
                step=7 * pixels.itemsize, data=pixels.tobytes())
    _stamp(msg.header, STAMP, frame_id)
    ours = wire.image(STAMP, frame_id, encoding, pixels)
    assert _same(ours, msg)
    assert np.array_equal(image_to_array(wire.read_image(ours)), pixels)
