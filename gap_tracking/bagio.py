"""Reading and writing rosbag2 bags (MCAP to write; MCAP or sqlite3 to read).

One module for every bag the package touches. Reading streams messages in
log-time order and never loads a whole bag; every problem with a bag becomes
a ``BagError`` that names the bag and what is wrong with it. Messages are
written as CDR bytes, encoded by ``gap_tracking.wire`` (the nodes' encoders:
one encoder set for the wire and the bags).
"""

from __future__ import annotations

import mmap
import struct
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, Iterable, Iterator

from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag2 import StoragePlugin, Writer, WriterError
from rosbags.typesys import Stores, get_typestore

from gap_tracking import topics
from gap_tracking.errors import BagError
from gap_tracking.units import NS

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
_T = TYPESTORE.types
Time = _T["builtin_interfaces/msg/Time"]
Header = _T["std_msgs/msg/Header"]
Image = _T["sensor_msgs/msg/Image"]
Point = _T["geometry_msgs/msg/Point"]
PointStamped = _T["geometry_msgs/msg/PointStamped"]
Pose = _T["geometry_msgs/msg/Pose"]
Quaternion = _T["geometry_msgs/msg/Quaternion"]
PoseWithCovariance = _T["geometry_msgs/msg/PoseWithCovariance"]
PoseWithCovarianceStamped = _T["geometry_msgs/msg/PoseWithCovarianceStamped"]


# ------------------------------------------------------------------ messages
def header(stamp_ns: int, frame_id: str) -> Any:
    """A std_msgs/Header for a stamp in integer nanoseconds."""
    return Header(stamp=Time(sec=stamp_ns // NS, nanosec=stamp_ns % NS), frame_id=frame_id)


def stamp_ns_of(msg: Any) -> int:
    """Header stamp of a deserialized message, integer nanoseconds."""
    return int(msg.header.stamp.sec) * NS + int(msg.header.stamp.nanosec)


def decode(raw: bytes, msgtype: str) -> Any:
    """A message object (rosbags) of CDR bytes, e.g. what ``gap_tracking.wire`` encodes."""
    return TYPESTORE.deserialize_cdr(raw, msgtype)


# ------------------------------------------------------------------- writing
class BagWriter:
    """Write a rosbag2 MCAP bag; ``with BagWriter(path, {topic: type}) as bag: bag.write(...)``.

    The bag is closed (complete and readable) when the ``with`` block ends,
    also on an exception or KeyboardInterrupt.
    """

    def __init__(self, path: str | Path, topic_types: dict[str, str]) -> None:
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f"{self.path}: output bag already exists")
        if not self.path.parent.is_dir():
            raise BagError(f"{self.path}: folder {self.path.parent} does not exist")
        self._writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        self._topic_types = topic_types
        self._connections: dict[str, Any] = {}

    def __enter__(self) -> "BagWriter":
        try:
            self._writer.open()
        except WriterError as exc:
            raise BagError(f"{self.path}: cannot create bag: {exc}") from None
        for topic, msgtype in self._topic_types.items():
            self._connections[topic] = self._writer.add_connection(topic, msgtype,
                                                                   typestore=TYPESTORE)
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self._writer.close()

    def write(self, topic: str, log_time_ns: int, msg: Any) -> None:
        """Serialize ``msg`` (or take CDR ``bytes`` as they are) and write it."""
        conn = self._connections[topic]
        raw = msg if isinstance(msg, (bytes, bytearray, memoryview)) else \
            TYPESTORE.serialize_cdr(msg, conn.msgtype)
        self._writer.write(conn, log_time_ns, bytes(raw))


# ------------------------------------------------------------------- reading
@dataclass(frozen=True)
class BagMessage:
    """One message: topic, log time (ns), the message type and its CDR bytes."""

    topic: str
    log_time_ns: int
    msgtype: str
    raw: bytes | memoryview  # a view into the mapped file from ``messages_in_place``

    def decode(self) -> Any:
        """Deserialize the CDR bytes."""
        return TYPESTORE.deserialize_cdr(self.raw, self.msgtype)


class BagReader:
    """Open a rosbag2 bag (folder with metadata.yaml; MCAP or sqlite3 storage).

    ``path`` may also name the .mcap / .db3 file inside the bag folder.
    """

    def __init__(self, path: str | Path) -> None:
        path = Path(path)
        if not path.exists():
            raise BagError(f"{path}: no such bag")
        if path.is_file() and (path.parent / "metadata.yaml").is_file():
            path = path.parent
        if path.is_dir() and not (path / "metadata.yaml").is_file():
            raise BagError(f"{path}: not a rosbag2 bag (no metadata.yaml)")
        self.path = path
        self._reader = AnyReader([path], default_typestore=TYPESTORE)
        try:
            self._reader.open()
        except (AnyReaderError, Exception) as exc:  # noqa: BLE001 - any failure = unusable bag
            raise BagError(f"{path}: cannot open bag: {_one_line(exc)}") from None

    def __enter__(self) -> "BagReader":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Release the bag's files."""
        self._reader.close()

    @property
    def topics(self) -> dict[str, str]:
        """Topic name -> message type of every connection in the bag."""
        return {c.topic: c.msgtype for c in self._reader.connections}

    @property
    def size_bytes(self) -> int:
        """The bag's size on disk (every file of its folder)."""
        return sum(f.stat().st_size for f in self.path.iterdir() if f.is_file()) \
            if self.path.is_dir() else self.path.stat().st_size

    def count(self, topic: str) -> int:
        """Number of messages on ``topic`` according to the bag's index."""
        return sum(c.msgcount for c in self._reader.connections if c.topic == topic)

    def require(self, topic: str, msgtype: str) -> None:
        """BagError unless ``topic`` exists with ``msgtype`` and holds messages."""
        found = self.topics
        if topic not in found:
            raise BagError(f"{self.path}: no topic {topic} (bag has: "
                           f"{', '.join(sorted(found)) or 'no topics'})")
        if found[topic] != msgtype:
            raise BagError(f"{self.path}: topic {topic} is {found[topic]}, expected {msgtype}")
        if self.count(topic) == 0:
            raise BagError(f"{self.path}: topic {topic} holds no messages")

    def messages(self, wanted: Iterable[str]) -> Iterator[BagMessage]:
        """Stream the messages of the ``wanted`` topics in log-time order."""
        names = set(wanted)
        conns = [c for c in self._reader.connections if c.topic in names]
        try:
            for conn, log_time, raw in self._reader.messages(connections=conns):
                yield BagMessage(conn.topic, int(log_time), conn.msgtype, bytes(raw))
        except BagError:
            raise
        except Exception as exc:  # noqa: BLE001 - a truncated or corrupt chunk
            raise BagError(f"{self.path}: bag is truncated or corrupt: {_one_line(exc)}") from None

    def messages_in_place(self, wanted: Iterable[str]) -> Iterator[BagMessage]:
        """As ``messages``, each message's bytes a view into the file, mapped and never
        copied, where the bag is one MCAP file of uncompressed chunks one after the other
        in time (as this package and ``ros2 bag record`` write by default): reading an
        image then costs what reading its header does. Else as ``messages``. The views
        keep the mapping alive as long as they live."""
        plan = _chunk_plan(self.path)
        if plan is None:
            yield from self.messages(wanted)
            return
        path, chunks, channels = plan
        kinds = self.topics
        ids = {cid: (topic, kinds[topic]) for cid, topic in channels.items()
               if topic in set(wanted)}
        with open(path, "rb") as f:
            view = memoryview(mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ))
        try:
            for offset in chunks:
                yield from _chunk_messages(view, offset, ids)
        except (struct.error, IndexError, ValueError) as exc:
            raise BagError(f"{self.path}: bag is truncated or corrupt: {_one_line(exc)}") \
                from None


# MCAP records (https://mcap.dev/spec): an opcode byte, a u64 length, the body.
MCAP_MESSAGE, MCAP_CHUNK = 0x05, 0x06
_U64 = struct.Struct("<Q")
_CHUNK_HEAD = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, compression len
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time


def _chunk_plan(folder: Path) -> tuple[Path, list[int], dict[int, str]] | None:
    """(the MCAP file, its chunks' offsets in order, channel id -> topic) of a bag that
    ``messages_in_place`` can map; None for any other (several files, no summary, a
    compressed chunk, chunks that overlap in time)."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader
    files = sorted(folder.glob("*.mcap")) if folder.is_dir() else []
    if len(files) != 1:
        return None
    try:
        with open(files[0], "rb") as f:
            summary = make_reader(f).get_summary()
    except (McapError, OSError, ValueError, struct.error):
        return None
    if summary is None or not summary.chunk_indexes:
        return None
    chunks = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    if any(c.compression for c in chunks) or any(
            b.message_start_time < a.message_end_time for a, b in zip(chunks, chunks[1:])):
        return None
    return (files[0], [c.chunk_start_offset for c in chunks],
            {cid: ch.topic for cid, ch in summary.channels.items()})


def _chunk_messages(view: memoryview, offset: int, ids: dict[int, tuple[str, str]]
                    ) -> Iterator[BagMessage]:
    """The messages of the wanted channels (``ids``: id -> (topic, type)) in the
    uncompressed chunk record at ``offset``, their bytes views of ``view``."""
    if view[offset] != MCAP_CHUNK:
        raise ValueError(f"no chunk record at offset {offset}")
    head = offset + 9
    compression_len = _CHUNK_HEAD.unpack_from(view, head)[4]
    at = head + _CHUNK_HEAD.size + compression_len
    end = at + 8 + _U64.unpack_from(view, at)[0]
    at += 8
    while at < end:
        op, length = view[at], _U64.unpack_from(view, at + 1)[0]
        body = at + 9
        at = body + length
        if op != MCAP_MESSAGE:
            continue
        channel, _, log_time, _ = _MESSAGE_HEAD.unpack_from(view, body)
        if channel in ids:
            topic, msgtype = ids[channel]
            yield BagMessage(topic, log_time, msgtype, view[body + _MESSAGE_HEAD.size:at])


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


def read_truth_mm(path: str | Path, topic: str = topics.GROUND_TRUTH) -> dict[int, float]:
    """Ground truth of a bag: {header stamp (ns): true deviation (mm)} (``topic``
    GROUND_TRUTH_WIDTH: the true width, mm; {} when the bag has none)."""
    with BagReader(path) as bag:
        if topic != topics.GROUND_TRUTH and topic not in bag.topics:
            return {}
        bag.require(topic, topics.POINT_TYPE)
        out: dict[int, float] = {}
        for m in bag.messages([topic]):
            msg = m.decode()
            out[stamp_ns_of(msg)] = float(msg.point.y) * 1e3
        return out
