"""Write rosbag2 atomically: into a temporary folder next to the target, renamed into place only
when writing succeeded, so a failure leaves nothing behind."""

from __future__ import annotations

import shutil
from collections.abc import Collection, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any

import apsw
from rosbags.interfaces import (
    Connection,
)
from rosbags.rosbag2 import Writer, WriterError

from motionbev_core.errors import BagError
from motionbev_core.io.bag_messages import STORAGES, TopicSpec
from motionbev_core.io.bag_reader import BagReader
from motionbev_core.io.paths import check_writable, hidden_temp_path

_WRITE_ERRORS = (WriterError, apsw.Error, OSError)
# What a rosbag2 folder we wrote holds, besides metadata.yaml (sqlite3 side files included).
BAG_FILE_SUFFIXES = (".mcap", ".db3", ".db3-shm", ".db3-wal", ".db3-journal")


def check_output_path(out: Path, overwrite: bool, inputs: Sequence[Path] = ()) -> None:
    """BagError if ``out`` exists (unless ``overwrite``) or would overlap an input."""
    out_abs = out.resolve()
    for src in inputs:
        src_abs = Path(src).resolve()
        if out_abs == src_abs or out_abs in src_abs.parents or src_abs in out_abs.parents:
            raise BagError(f"output {out} overlaps input {src}; choose another output path")
    if out.exists() or out.is_symlink():
        if not overwrite:
            raise BagError(f"output {out} exists; pass --force to overwrite it")
        if not looks_like_rosbag2(out):
            raise BagError(f"output {out} exists and is not a rosbag2 folder (metadata.yaml and "
                           "bag files only); --force replaces only such a folder")
    if not out.parent.is_dir():
        raise BagError(f"output folder {out.parent} does not exist")
    check_writable(out.parent)


def looks_like_rosbag2(path: Path) -> bool:
    """True for a real folder holding metadata.yaml and otherwise only bag files: what
    ``--force`` may replace (never a symlink, a file or a folder with anything else in it)."""
    if path.is_symlink() or not path.is_dir():
        return False
    entries = list(path.iterdir())
    return (path / "metadata.yaml").is_file() and all(
        e.is_file() and not e.is_symlink()
        and (e.name == "metadata.yaml" or e.name.endswith(BAG_FILE_SUFFIXES)) for e in entries)


@dataclass
class BagWriter:
    """A rosbag2 writer that only ever leaves a complete bag at ``out``.

    Writes into ``.<name>.tmp-*/<name>`` next to ``out``; on a clean exit it replaces ``out``
    (when ``overwrite``) by a rename, on an exception it deletes everything it wrote.
    """

    out: Path
    storage: str = "mcap"
    overwrite: bool = False
    custom_data: dict[str, str] = field(default_factory=dict)
    _tmp: Path | None = field(default=None, init=False, repr=False)
    _writer: Writer | None = field(default=None, init=False, repr=False)
    _conns: dict[tuple[Any, ...], Connection] = field(default_factory=dict, init=False,
                                                      repr=False)

    def __post_init__(self) -> None:
        self.out = Path(self.out)
        if self.storage not in STORAGES:
            raise BagError(f"unknown storage {self.storage!r}; use one of {', '.join(STORAGES)}")

    def __enter__(self) -> BagWriter:
        check_output_path(self.out, self.overwrite)
        try:
            # named before it exists, so that a Ctrl-C at any point from here on removes it
            self._tmp = hidden_temp_path(self.out.parent, self.out.name)
            self._tmp.mkdir()
            self._writer = Writer(self._tmp / self.out.name, version=9,
                                  storage_plugin=STORAGES[self.storage])
            for key, value in self.custom_data.items():
                self._writer.set_custom_data(key, value)
            self._writer.open()
        except BaseException as exc:
            self._discard()
            if isinstance(exc, _WRITE_ERRORS):
                raise BagError(f"{self.out}: cannot create the bag: {exc}") from exc
            raise
        return self

    def connection(self, spec: TopicSpec) -> Connection:
        """The output connection for ``spec`` (specs with equal topic/type/QoS share one)."""
        if self._writer is None:
            raise BagError("bag writer is not open")
        key = (spec.topic, spec.msgtype, spec.serialization_format, spec.offered_qos_profiles)
        if key not in self._conns:
            try:
                self._conns[key] = self._writer.add_connection(
                    spec.topic, spec.msgtype, msgdef=spec.msgdef, rihs01=spec.rihs01,
                    serialization_format=spec.serialization_format,
                    offered_qos_profiles=list(spec.offered_qos_profiles))
            except _WRITE_ERRORS as exc:
                raise BagError(f"{self.out}: cannot add topic {spec.topic}: {exc}") from exc
        return self._conns[key]

    def write(self, conn: Connection, timestamp: int, data: bytes | memoryview) -> None:
        if self._writer is None:
            raise BagError("bag writer is not open")
        try:
            self._writer.write(conn, int(timestamp), data)
        except _WRITE_ERRORS as exc:
            raise BagError(f"{self.out}: cannot write to {conn.topic}: {exc}") from exc

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if exc_type is not None:
            self._discard()
            return
        try:
            assert self._writer is not None and self._tmp is not None
            self._writer.close()
            self._writer = None
            if self.out.exists() and self.overwrite:
                check_output_path(self.out, self.overwrite)  # still a bag we may replace
                shutil.rmtree(self.out)
            (self._tmp / self.out.name).rename(self.out)
        except _WRITE_ERRORS as exc:
            raise BagError(f"{self.out}: cannot finish the bag: {exc}") from exc
        finally:
            self._discard()

    def _discard(self) -> None:
        writer, self._writer = self._writer, None
        if writer is not None and writer.storage is not None:
            try:
                writer.abort()
            except Exception:  # noqa: BLE001 - the original error is the one to report
                pass
        tmp, self._tmp = self._tmp, None
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)


def copy_connections(reader: BagReader, writer: BagWriter,
                     skip: Collection[str] = ()) -> dict[int, Connection]:
    """An output connection for every copyable input topic not in ``skip``, keyed by
    ``InputTopic.conn_id``."""
    return {t.conn_id: writer.connection(t.spec) for t in reader.topics
            if t.spec is not None and t.topic not in skip}


def uncopyable_warning(reader: BagReader) -> str | None:
    """The warning to print when some input topics cannot be copied (see InputTopic.spec)."""
    lost = [f"{t.topic} ({t.msgtype}, {t.msgcount} messages)"
            for t in reader.topics if t.spec is None]
    if not lost:
        return None
    return ("not copied, the bag has no definition of their type and ROS 2 Jazzy does not "
            f"know it: {', '.join(lost)}")
