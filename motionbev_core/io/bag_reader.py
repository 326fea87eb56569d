"""Read rosbag2, ROS 1 ``.bag`` and ROS1-profile MCAP without a ROS install.

Every message leaves :class:`BagReader` as ROS 2 CDR:

- rosbag2 (a bag folder, or a bare ``.mcap`` / ``.db3`` file): the stored bytes, unchanged.
- ROS 1 ``.bag`` and MCAP files with the ``ros1`` profile: converted to CDR against the ROS 2
  Jazzy type store. ``std_msgs/Header`` loses ROS 1's ``seq``; types Jazzy lacks keep the bag's
  own definitions; types whose fields differ (e.g. ``CameraInfo``'s ``D`` vs ``d``) are
  migrated field by field; latched topics get a transient-local QoS profile.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from types import TracebackType
from typing import Any, BinaryIO

import apsw
from mcap.exceptions import McapError
from mcap.reader import make_reader
from rosbags.convert.converter import LATCH, is_same_wireformat, migrate_bytes
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.interfaces import (
    Connection,
    ConnectionExtRosbag1,
    ConnectionExtRosbag2,
    MessageDefinition,
    MessageDefinitionFormat,
)
from rosbags.rosbag1 import ReaderError as Reader1Error
from rosbags.rosbag2 import ReaderError as Reader2Error
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, TypesysError, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore
from zstandard import ZstdError

from motionbev_core.errors import BagError
from motionbev_core.io.bag_messages import HEADER, TopicSpec, jazzy_typestore

_IDL_SEPARATOR = "=" * 80 + "\n"
_MCAP_MAGIC = b"\x89MCAP0\r\n"

RawMessage = tuple[Connection, int, bytes | memoryview]


@dataclass(frozen=True)
class InputTopic:
    """One input connection and its ROS 2 ``spec``, what a copy writes (None: cannot be
    copied, because the bag has no definition of a type that Jazzy does not know)."""

    conn_id: int
    topic: str
    msgtype: str
    msgcount: int
    spec: TopicSpec | None


@dataclass(frozen=True)
class BagMessage:
    """One message as ROS 2 CDR, with its bag (log) time."""

    source: InputTopic
    timestamp: int
    data: bytes | memoryview


def _wrap_errors(path: Path, what: str) -> Callable[[Exception], BagError]:
    def wrap(exc: Exception) -> BagError:
        detail = str(exc).strip() or type(exc).__name__
        return BagError(f"{path}: {what}: {detail}")
    return wrap


# Everything the libraries (rosbags, its sqlite driver apsw, mcap and its chunk decompressors)
# raise on a damaged file; lz4 raises RuntimeError on a corrupt frame.
_READ_ERRORS = (AnyReaderError, Reader1Error, Reader2Error, McapError, SerdeError, TypesysError,
                apsw.Error, OSError, ValueError, KeyError, IndexError, AssertionError, EOFError,
                ZstdError, RuntimeError)


def detect_kind(path: Path) -> str:
    """``rosbag2``, ``rosbag1`` or ``mcap-ros1``; BagError for anything else."""
    if not path.exists():
        raise BagError(f"{path}: no such bag")
    if path.is_dir():
        if not (path / "metadata.yaml").is_file():
            raise BagError(f"{path}: a rosbag2 folder needs a metadata.yaml")
        return "rosbag2"
    if path.suffix == ".bag":
        return "rosbag1"
    if path.suffix == ".db3":
        return "rosbag2"
    if path.suffix == ".mcap":
        profile = _mcap_profile(path)
        if profile in ("ros1", "ros2"):
            return "mcap-ros1" if profile == "ros1" else "rosbag2"
        raise BagError(f"{path}: MCAP profile {profile!r} is neither 'ros1' nor 'ros2'")
    raise BagError(f"{path}: not a bag (expected a rosbag2 folder, .mcap, .db3 or .bag)")


def _mcap_profile(path: Path) -> str:
    with path.open("rb") as f:
        head = f.read(64)
    if not head.startswith(_MCAP_MAGIC) or len(head) < 22 or head[8] != 0x01:
        raise BagError(f"{path}: not an MCAP file (bad magic or header)")
    size = int.from_bytes(head[17:21], "little")
    return head[21:21 + size].decode("utf-8", "replace")


class _McapRos1Reader:
    """A ROS1-profile MCAP file read with the ``mcap`` package, shaped like AnyReader."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._file: BinaryIO = path.open("rb")
        self._reader = make_reader(self._file)
        summary = self._reader.get_summary()
        if summary is None:
            raise BagError(f"{path}: MCAP file has no summary section (truncated or unindexed?)")
        counts = summary.statistics.channel_message_counts if summary.statistics else {}
        self.typestore = get_typestore(Stores.EMPTY)
        self.connections: list[Connection] = []
        self._by_channel: dict[int, Connection] = {}
        for cid, channel in sorted(summary.channels.items()):
            schema = summary.schemas.get(channel.schema_id)
            if schema is None or schema.encoding != "ros1msg":
                raise BagError(f"{path}: topic {channel.topic} has no ros1msg schema")
            msgtype = _ros2_name(schema.name)
            if msgtype not in self.typestore.fielddefs:
                self.typestore.register(get_types_from_msg(schema.data.decode(), msgtype))
            conn = Connection(
                id=cid + 1, topic=channel.topic, msgtype=msgtype,
                msgdef=MessageDefinition(MessageDefinitionFormat.MSG, schema.data.decode()),
                digest=channel.metadata.get("md5sum", ""), msgcount=counts.get(cid, 0),
                ext=ConnectionExtRosbag1(channel.metadata.get("callerid"),
                                         int(channel.metadata.get("latching", "0") or 0)),
                owner=self,
            )
            self.connections.append(conn)
            self._by_channel[cid] = conn

    def messages(self, connections: Iterable[Connection] = ()) -> Iterator[RawMessage]:
        wanted = {c.id for c in connections}
        topics = sorted({c.topic for c in connections}) or None
        for _, channel, message in self._reader.iter_messages(topics=topics, log_time_order=True):
            conn = self._by_channel[channel.id]
            if not wanted or conn.id in wanted:
                yield conn, message.log_time, message.data

    def close(self) -> None:
        self._file.close()


def _ros2_name(ros1_name: str) -> str:
    pkg, _, name = ros1_name.partition("/")
    return f"{pkg}/msg/{name}" if name and "/msg/" not in ros1_name else ros1_name


class _Ros1ToCdr:
    """Per-type converters from ROS 1 bytes to Jazzy CDR bytes."""

    def __init__(self, source: Typestore) -> None:
        self.source = source
        self.typestore = jazzy_typestore()
        missing = {name: fdef for name, fdef in source.fielddefs.items()
                   if name not in self.typestore.fielddefs and name != HEADER}
        self.typestore.register(missing)
        self._convert: dict[str, Callable[[bytes | memoryview], memoryview]] = {}
        self._cache: dict[str, object] = {}

    def __call__(self, msgtype: str, raw: bytes | memoryview) -> memoryview:
        convert = self._convert.get(msgtype)
        if convert is None:
            if is_same_wireformat(self.source, self.typestore, msgtype, msgtype):
                convert = partial(self.typestore.ros1_to_cdr, typename=msgtype)
            else:
                convert = partial(migrate_bytes, self.source, self.typestore, msgtype, msgtype,
                                  self._cache, src_is2=False, dst_is2=True)
            self._convert[msgtype] = convert
        return convert(raw)

    def spec(self, conn: Connection) -> TopicSpec:
        latched = isinstance(conn.ext, ConnectionExtRosbag1) and bool(conn.ext.latching)
        return TopicSpec.from_typestore(conn.topic, conn.msgtype, self.typestore,
                                        LATCH if latched else ())


def _rosbag2_spec(conn: Connection, typestore: Typestore) -> TopicSpec | None:
    """The input connection as it is: definition, hash, serialization and QoS."""
    assert isinstance(conn.ext, ConnectionExtRosbag2)
    qos = tuple(conn.ext.offered_qos_profiles)
    msgdef, fmt = conn.msgdef.data, conn.msgdef.format
    if fmt == MessageDefinitionFormat.NONE or not conn.digest:
        if conn.msgtype not in typestore.fielddefs:
            return None  # rosbags cannot write a connection without definition and hash
        generated = TopicSpec.from_typestore(conn.topic, conn.msgtype, typestore, qos)
        msgdef = msgdef if fmt != MessageDefinitionFormat.NONE else generated.msgdef
        return TopicSpec(conn.topic, conn.msgtype, msgdef, conn.digest or generated.rihs01,
                         conn.ext.serialization_format, qos)
    if fmt == MessageDefinitionFormat.IDL and not msgdef.startswith(_IDL_SEPARATOR):
        msgdef = f"{_IDL_SEPARATOR}IDL: {conn.msgtype}\n{msgdef}"
    return TopicSpec(conn.topic, conn.msgtype, msgdef, conn.digest,
                     conn.ext.serialization_format, qos)


class BagReader:
    """Read any supported bag (see the module doc); use as a context manager.

    ``topics`` lists the input connections in bag order; ``messages()`` streams them in
    bag-time order as ROS 2 CDR; ``deserialize()`` decodes CDR bytes of any input type.
    """

    def __init__(self, path: Path | str) -> None:
        self.path = Path(path)
        self.kind = detect_kind(self.path)
        self._wrap = _wrap_errors(self.path, "cannot read bag")
        self._reader: AnyReader | _McapRos1Reader | None = None
        self._ros1: _Ros1ToCdr | None = None
        self._conns: dict[int, Connection] = {}
        self.typestore: Typestore = jazzy_typestore()
        self.topics: list[InputTopic] = []

    def __enter__(self) -> BagReader:
        try:
            self._open()
        except BagError:
            self.close()
            raise
        except _READ_ERRORS as exc:
            self.close()
            raise self._wrap(exc) from exc
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def _open(self) -> None:
        if self.kind == "mcap-ros1":
            self._reader = _McapRos1Reader(self.path)
        else:
            self._reader = AnyReader([self.path], default_typestore=jazzy_typestore())
            self._reader.open()
        connections = self._reader.connections
        if self.kind == "rosbag2":
            self.typestore = self._reader.typestore
            fallback = self._fallback_typestore()
            specs = [_rosbag2_spec(c, fallback) for c in connections]
        else:
            self._ros1 = _Ros1ToCdr(self._reader.typestore)
            self.typestore = self._ros1.typestore
            specs = [self._ros1.spec(c) for c in connections]
        self.topics = [InputTopic(i, c.topic, c.msgtype, c.msgcount, spec)
                       for i, (c, spec) in enumerate(zip(connections, specs, strict=True))]
        self._conns = dict(enumerate(connections))

    def _fallback_typestore(self) -> Typestore:
        store = jazzy_typestore()
        store.register({k: v for k, v in self.typestore.fielddefs.items()
                        if k not in store.fielddefs})
        return store

    def close(self) -> None:
        reader, self._reader = self._reader, None
        if isinstance(reader, AnyReader) and reader.stack is not None:
            reader.close()
        elif isinstance(reader, _McapRos1Reader):
            reader.close()

    def topics_of_type(self, msgtype: str) -> list[str]:
        """Distinct topic names carrying ``msgtype``, in bag order."""
        return list(dict.fromkeys(t.topic for t in self.topics if t.msgtype == msgtype))

    def message_count(self, topic: str) -> int:
        return sum(t.msgcount for t in self.topics if t.topic == topic)

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
        """Messages of ``topics`` (all when None) in bag-time order, as ROS 2 CDR."""
        if self._reader is None:
            raise BagError(f"{self.path}: reader is not open")
        wanted = None if topics is None else set(topics)
        selected = [t for t in self.topics if wanted is None or t.topic in wanted]
        if not selected:
            return
        conns = [self._conns[t.conn_id] for t in selected]
        by_conn = {_conn_key(c): t for c, t in zip(conns, selected, strict=True)}
        try:
            for conn, timestamp, raw in self._reader.messages(connections=conns):
                source = by_conn[_conn_key(conn)]
                data = raw if self._ros1 is None else self._ros1(conn.msgtype, raw)
                yield BagMessage(source, timestamp, data)
        except BagError:
            raise
        except _READ_ERRORS as exc:
            raise self._wrap(exc) from exc

    def deserialize(self, data: bytes | memoryview, msgtype: str) -> Any:
        """Decode ROS 2 CDR bytes; BagError when they do not match the type."""
        try:
            return self.typestore.deserialize_cdr(data, msgtype)
        except _READ_ERRORS as exc:
            raise BagError(f"{self.path}: cannot decode a {msgtype} message: {exc}") from exc




def _conn_key(conn: Connection) -> tuple[int, int]:
    return conn.id, id(conn.owner)
