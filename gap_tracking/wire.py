"""The few ROS 2 messages of the graph, to and from their CDR bytes, without rclpy.

Why by hand: at 1000 frames/s a Python node spends much of its time turning
messages into Python objects and back (``make bench``: a
PoseWithCovarianceStamped through rclpy's message object 22 us each way,
through this module 1-1.4 us; test_bench.py). The nodes therefore
subscribe with ``raw=True`` and publish bytes, and this module reads and
writes exactly the fields they use. Only fixed layouts are handled: the
little-endian plain CDR (XCDR1) that rclpy, rosbag2 and rosbags write, with
a std_msgs/Header first. ``test_wire.py`` checks that rclpy reads back what
every encoder writes (same length, same message; rclpy's own padding bytes
are uninitialised, ours zero) and every decoder on rclpy's bytes.

Layout reminders: a 4-byte encapsulation header (00 01 00 00), then the
fields; a value is aligned to its size relative to the end of that header;
a string is a uint32 length counting its NUL, the bytes, the NUL.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from gap_tracking.errors import FrameError
from gap_tracking.units import NS

if TYPE_CHECKING:
    import numpy as np

ENCAPSULATION = b"\x00\x01\x00\x00"
_STAMP = struct.Struct("<iI")
_U32 = struct.Struct("<I")
_D = struct.Struct("<d")
_D3 = struct.Struct("<3d")
_D6 = struct.Struct("<6d")
_POSE = struct.Struct("<7d36d")  # position, orientation, covariance (row-major 6x6)
# The estimate's covariance (row-major 6x6: x y z, rotations about x y z): only y-y is
# estimated; the other axes are unknown, said as ROS messages say it, by a variance far
# beyond any that could be meant (1e6 m^2, rad^2), not a zero that would claim certainty.
UNKNOWN_VARIANCE = 1e6
_COV_HEAD = (UNKNOWN_VARIANCE,) + (0.0,) * 6  # covariance[0..6]; [7] is the y-y entry
_COV_TAIL = tuple(UNKNOWN_VARIANCE if i % 7 == 0 else 0.0 for i in range(8, 36))
_IMAGE_DIMS = struct.Struct("<II")


def _pad(n: int, align: int) -> int:
    """Bytes of padding before a value of ``align`` bytes at payload offset ``n``."""
    return -n % align


# ------------------------------------------------------------------ headers
def stamp_of(raw: bytes | memoryview) -> int:
    """Header stamp (integer ns) of a serialized stamped message."""
    sec, nsec = _STAMP.unpack_from(raw, 4)
    return sec * NS + nsec


def with_stamp(raw: bytes, ns: int) -> bytes:
    """The same serialized message with its header stamp replaced."""
    out = bytearray(raw)
    _STAMP.pack_into(out, 4, ns // NS, ns % NS)
    return bytes(out)


def _header(ns: int, frame_id: str) -> bytes:
    fid = frame_id.encode()
    return ENCAPSULATION + _STAMP.pack(ns // NS, ns % NS) + _U32.pack(len(fid) + 1) + fid \
        + b"\x00"


def _read_header(raw: bytes | memoryview) -> tuple[int, str, int]:
    """(stamp ns, frame_id, offset just after the header)."""
    if len(raw) < 16 or bytes(raw[:2]) != ENCAPSULATION[:2]:
        raise FrameError("not a little-endian CDR message")
    sec, nsec = _STAMP.unpack_from(raw, 4)
    (n,) = _U32.unpack_from(raw, 12)
    end = 16 + n
    if n < 1 or end > len(raw):
        raise FrameError("truncated message header")
    return sec * NS + nsec, bytes(raw[16:end - 1]).decode(errors="replace"), end


def _aligned(head: bytes, align: int) -> bytes:
    return head + b"\x00" * _pad(len(head) - 4, align)


# -------------------------------------------------------------- encoders
def point_stamped(ns: int, frame_id: str, y: float, x: float = 0.0, z: float = 0.0) -> bytes:
    """geometry_msgs/PointStamped."""
    return _aligned(_header(ns, frame_id), 8) + _D3.pack(x, y, z)


def pose_with_covariance_stamped(ns: int, frame_id: str, y: float, var_y: float) -> bytes:
    """geometry_msgs/PoseWithCovarianceStamped: position.y, identity orientation,
    covariance[7] (the y-y entry) = ``var_y``, the other variances ``UNKNOWN_VARIANCE``,
    no correlations."""
    return _aligned(_header(ns, frame_id), 8) + _POSE.pack(0.0, y, 0.0, 0.0, 0.0, 0.0, 1.0,
                                                           *_COV_HEAD, var_y, *_COV_TAIL)


def twist_stamped(ns: int, frame_id: str, linear_y: float) -> bytes:
    """geometry_msgs/TwistStamped with only linear.y set."""
    return _aligned(_header(ns, frame_id), 8) + _D6.pack(0.0, linear_y, 0.0, 0.0, 0.0, 0.0)


def time_reference(ns: int, frame_id: str, time_ref_ns: int, source: str) -> bytes:
    """sensor_msgs/TimeReference."""
    head = _aligned(_header(ns, frame_id), 4)
    src = source.encode()
    return head + _STAMP.pack(time_ref_ns // NS, time_ref_ns % NS) + _U32.pack(len(src) + 1) \
        + src + b"\x00"


def image(ns: int, frame_id: str, encoding: str, pixels: "np.ndarray") -> bytes:
    """sensor_msgs/Image of a (height, width) little-endian array (mono8: uint8, mono16:
    uint16) or a (height, width, 3) uint8 one (rgb8, bgr8), one row per ``step``."""
    height, width = pixels.shape[:2]
    channels = pixels.shape[2] if pixels.ndim == 3 else 1
    head = _aligned(_header(ns, frame_id), 4) + _IMAGE_DIMS.pack(height, width)
    enc = encoding.encode()
    head += _U32.pack(len(enc) + 1) + enc + b"\x00"
    head += b"\x00"  # is_bigendian
    head = _aligned(head, 4)
    data = pixels.tobytes()
    return head + _U32.pack(width * channels * pixels.itemsize) + _U32.pack(len(data)) + data


# -------------------------------------------------------------- decoders
def _after(raw: bytes | memoryview, offset: int, align: int, size: int) -> int:
    start = offset + _pad(offset - 4, align)
    if start + size > len(raw):
        raise FrameError("truncated message")
    return start


def read_point_stamped(raw: bytes | memoryview) -> tuple[int, str, float]:
    """(stamp ns, frame_id, point.y) of a geometry_msgs/PointStamped."""
    ns, frame_id, off = _read_header(raw)
    return ns, frame_id, _D3.unpack_from(raw, _after(raw, off, 8, 24))[1]


def read_pose_y(raw: bytes | memoryview) -> tuple[int, str, float]:
    """(stamp ns, frame_id, pose.position.y) of a PoseWithCovarianceStamped."""
    ns, frame_id, off = _read_header(raw)
    return ns, frame_id, _D.unpack_from(raw, _after(raw, off, 8, 8 * 43) + 8)[0]


def read_twist_y(raw: bytes | memoryview) -> tuple[int, str, float]:
    """(stamp ns, frame_id, twist.linear.y) of a geometry_msgs/TwistStamped."""
    ns, frame_id, off = _read_header(raw)
    return ns, frame_id, _D6.unpack_from(raw, _after(raw, off, 8, 48))[1]


@dataclass(frozen=True)
class RawImage:
    """The fields of a sensor_msgs/Image that frames.image_to_array reads; data is a view."""

    stamp_ns: int
    frame_id: str
    height: int
    width: int
    encoding: str
    is_bigendian: int
    step: int
    data: memoryview


def read_image(raw: bytes | memoryview) -> RawImage:
    """A sensor_msgs/Image's fields, the pixel data a view into ``raw`` (no copy)."""
    view = memoryview(raw)
    ns, frame_id, off = _read_header(view)
    off = _after(view, off, 4, 12)
    height, width = _IMAGE_DIMS.unpack_from(view, off)
    (n,) = _U32.unpack_from(view, off + 8)
    enc_end = off + 12 + n
    if n < 1 or enc_end + 1 > len(view):
        raise FrameError("truncated image message")
    encoding = bytes(view[off + 12:enc_end - 1]).decode(errors="replace")
    is_bigendian = view[enc_end]
    off = _after(view, enc_end + 1, 4, 8)
    (step,) = _U32.unpack_from(view, off)
    (size,) = _U32.unpack_from(view, off + 4)
    data = view[off + 8:off + 8 + size]
    if len(data) != size:
        raise FrameError(f"image message holds {len(data)} of its {size} data bytes")
    return RawImage(ns, frame_id, height, width, encoding, is_bigendian, step, data)


def set_stamp(header: Any, ns: int, frame_id: str) -> None:
    """Fill a std_msgs/Header from integer nanoseconds."""
    header.stamp.sec = ns // NS
    header.stamp.nanosec = ns % NS
    header.frame_id = frame_id


def wire_stamp_ns(stamp: Any) -> int:
    """Integer nanoseconds of a builtin_interfaces/Time."""
    return int(stamp.sec) * NS + int(stamp.nanosec)
