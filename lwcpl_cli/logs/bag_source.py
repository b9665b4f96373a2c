"""ROS bags: ROS 1 ``.bag`` (rosbags), ROS 2 storage files and ROS 2 bag directories.

ROS 2 bag directories are read from their storage files, not through metadata.yaml: rosbags
matches a directory's topics to its storage by QoS profile too, and yields 0 messages
without a word when they differ (as in rosbag2's own test bags). metadata.yaml only names
the files and gives counts, which are cross-checked (:attr:`Rosbag2Dir.mismatch`).
"""

from __future__ import annotations

import shutil
import sqlite3
import tempfile
import urllib.parse
import zlib
from collections.abc import Generator, Iterator, Sequence
from pathlib import Path
from typing import Any

from lwcpl_cli.logs.bag_salvage import Ros1Salvage
from lwcpl_cli.logs.decoders import DecodeTally, joint_source_adapter
from lwcpl_cli.logs.errors import NotALog
from lwcpl_cli.logs.files import require_regular_file
from lwcpl_cli.logs.mcap_source import McapSource
from lwcpl_cli.logs.model import ChannelInfo, DataLoss, RawMessage
from lwcpl_cli.logs.ros import typestore


class Ros1BagSource:
    """A ROS 1 bag (v2.0; any chunk compression rosbags reads: none, bz2, lz4), any file name.

    Types come from the definitions stored in the bag's connections (rosbags' AnyReader
    would do the same but decides ROS 1 vs 2 by the ``.bag`` suffix). A bag rosbags cannot
    open through its index (cut short, a ``.bag.active`` left by a killed recorder, a damaged
    index) is read record by record as far as it goes (:mod:`~lwcpl_cli.logs.bag_salvage`),
    and :attr:`loss` says what was lost.
    """

    container = "ros1 bag"

    def __init__(self, path: Path) -> None:
        from rosbags.rosbag1 import Reader, ReaderError
        from rosbags.typesys import Stores, TypesysError, get_types_from_msg, get_typestore

        self.path = path
        self.tally = DecodeTally()
        self._salvage: Ros1Salvage | None = None
        self._counts: dict[int, int] | None = None
        self._stopped: dict[tuple[int | None, int | None], str] = {}  # damage met while reading, by window
        self._reader = Reader(path)
        try:
            try:
                self._reader.open()
                defs = [(c.msgdef.data, c.msgtype) for c in self._reader.connections]
            except ReaderError as exc:
                if not _salvageable(exc):
                    raise
                self._salvage = Ros1Salvage(path)  # nothing readable: "holds no messages" with the loss
                self.container = "ros1 bag (no usable index: read record by record)"
                defs = [(c.msgdef, c.msgtype) for c in self._salvage.connections.values()]
            types: dict[str, Any] = {}
            for msgdef, msgtype in defs:
                types.update(get_types_from_msg(msgdef, msgtype))
            self._store = get_typestore(Stores.EMPTY)
            self._store.register(types)
            self._adapters = {t: a for _, t in defs if (a := joint_source_adapter(t)) is not None}
        except (ReaderError, TypesysError, OSError, ValueError) as exc:
            raise NotALog(f"cannot read ROS 1 bag {path}: {exc}", path=str(path)) from exc

    def mismatch(self) -> list[str]:
        """No second count to cross-check the storage against (see Rosbag2Dir.mismatch)."""
        return []

    def close(self) -> None:
        if self._salvage is None:
            self._reader.close()

    def channels(self) -> list[ChannelInfo]:
        counts: dict[tuple[str, str], int] = {}
        for topic, msgtype, n in self._connection_counts():
            counts[(topic, msgtype)] = counts.get((topic, msgtype), 0) + n
        return [ChannelInfo(t, typ, "ros1", n, "ros1msg") for (t, typ), n in counts.items()]

    def _connection_counts(self) -> list[tuple[str, str, int]]:
        if self._salvage is None:
            return [(c.topic, c.msgtype, c.msgcount) for c in self._reader.connections]
        if self._counts is None:
            self._counts = {}
            for c, _, _ in self._salvage.messages():
                self._counts[c.id] = self._counts.get(c.id, 0) + 1
        return [(c.topic, c.msgtype, self._counts.get(c.id, 0)) for c in self._salvage.connections.values()]

    def _raw(self, topics: Sequence[str] | None, start_ns: int | None, end_ns: int | None) -> Iterator[tuple[int, str, str, int, bytes]]:
        """(connection id, topic, type, time ns, serialized message) of the wanted messages."""
        if self._salvage is None:
            conns = [c for c in self._reader.connections if topics is None or c.topic in topics]
            if not conns:
                return
            last: int | None = None
            try:
                for c, t, raw in self._reader.messages(connections=conns, start=start_ns, stop=end_ns):
                    last = t
                    yield c.id, c.topic, c.msgtype, t, raw
            except Exception as exc:  # noqa: BLE001 (a damaged chunk in an indexed bag: keep what came before)
                where = f"after log time {(last - self._reader.start_time) / 1e9:.3f} s" if last is not None else "at its first chunk"
                self._stopped.setdefault((start_ns, end_ns), f"reading stopped {where}: a chunk is damaged ({type(exc).__name__}: {exc}); "
                                         "the messages after it are lost")
            return
        wanted = set(topics) if topics is not None else None
        for sc, t, raw in self._salvage.messages():
            if (wanted is None or sc.topic in wanted) and (start_ns is None or t >= start_ns) and (end_ns is None or t < end_ns):
                yield sc.id, sc.topic, sc.msgtype, t, raw

    def iter_messages(
        self, topics: Sequence[str] | None = None, start_ns: int | None = None, end_ns: int | None = None, decode: bool = True
    ) -> Generator[RawMessage, None, None]:
        tally, failing = self.tally, set()
        for cid, topic, msgtype, t, raw in self._raw(topics, start_ns, end_ns):
            if not decode:
                yield RawMessage(topic, t, raw)
                continue
            try:
                msg = self._store.deserialize_ros1(raw, msgtype)
                if msgtype in self._adapters:
                    msg = self._adapters[msgtype](msg)
            except Exception as exc:  # noqa: BLE001 (one bad message is counted, not fatal)
                tally.failure(topic, (cid, t, zlib.crc32(raw)), exc)
                failing.add(topic)
                continue
            if topic not in tally.decoded:
                tally.decoded.add(topic)
            yield RawMessage(topic, t, msg)
        tally.check_broken(failing)

    @property
    def loss(self) -> DataLoss | None:
        lost = self.tally.lost()
        cut = self._salvage.cut if self._salvage is not None else None
        orphans = self._salvage.orphans if self._salvage is not None else 0
        if not (lost or cut or orphans or self._stopped):
            return None
        loss = DataLoss(bytes_total=self.path.stat().st_size, undecodable=lost, undecodable_error=self.tally.error(),
                        notes=sorted(set(self._stopped.values())))
        if cut is not None:
            loss.bytes_intact, loss.cut_reason, loss.messages_salvaged = cut.offset, cut.reason, cut.salvaged
        if orphans:
            loss.notes.append(f"{orphans} messages of connections whose definition was in a damaged part are lost")
        return loss


def _salvageable(exc: Exception) -> bool:
    """A bag rosbags refuses for its index (not for its version, magic or encryption)."""
    text = str(exc)
    return not any(w in text for w in ("magic", "version", "encryption", "empty", "Could not open"))


def sqlite_uri(path: Path) -> str:
    """A read-only SQLite URI for ``path`` that never creates or changes a file beside it.

    ``mode=ro`` alone is not enough: a WAL-mode database (rosbag2 writes them) opened
    read-only still creates ``-shm`` and ``-wal`` files. ``immutable=1`` makes SQLite read
    the file as it is, with no locks and no side files, which is right unless a ``-wal``
    beside it holds committed data (a bag being recorded, or a recorder that was killed):
    then the WAL must be read through its ``-shm`` index, so that case gets ``mode=ro``
    only, and only when the ``-shm`` exists already (the recorder made it); otherwise
    :class:`Db3Source` reads a private copy. rosbags itself opens with ``immutable=1``
    (``rosbags.rosbag2.storage_sqlite3``), which ignores such a WAL.
    """
    quoted = urllib.parse.quote(str(path.resolve()))
    return f"file:{quoted}?mode=ro" + ("" if _live_wal(path) else "&immutable=1")


def _live_wal(path: Path) -> bool:
    wal = path.with_name(path.name + "-wal")
    return wal.is_file() and wal.stat().st_size > 0


class Db3Source:
    """A rosbag2 sqlite3 storage file, read with sqlite3 (read-only) and deserialised with rosbags.

    Messages come in insertion order (the order they were recorded), not sorted by
    timestamp, so that a clock jump backwards reaches the order check as it does in MCAP.
    """

    container = "ros2 bag (sqlite3)"

    def __init__(self, path: Path) -> None:
        self.path = path
        self.tally = DecodeTally()
        self._stopped: set[str] = set()
        self._bad_rows: set[int] = set()
        self._tmp: tempfile.TemporaryDirectory[str] | None = None
        try:
            self._db = self._connect(path)
            rows = self._db.execute("SELECT id, name, type, serialization_format FROM topics").fetchall()
        except sqlite3.DatabaseError as exc:
            self.close()
            what = "damaged or truncated" if "malformed" in str(exc) else "not a"
            raise NotALog(f"{what} rosbag2 sqlite3 file: {path} ({exc})", path=str(path)) from exc
        self._topics = {r[0]: (r[1], r[2], r[3]) for r in rows}
        self._stores: dict[str, Any] = {}

    def _connect(self, path: Path) -> sqlite3.Connection:
        shm = path.with_name(path.name + "-shm")
        if _live_wal(path) and not shm.exists():
            # committed data in a WAL without its index: SQLite would create the -shm beside
            # the user's file; read a private copy of the database and its WAL instead
            self._tmp = tempfile.TemporaryDirectory(prefix="lwcpl-db3-")
            copy = Path(self._tmp.name) / path.name
            shutil.copyfile(path, copy)
            shutil.copyfile(path.with_name(path.name + "-wal"), copy.with_name(copy.name + "-wal"))
            path = copy
        db = sqlite3.connect(sqlite_uri(path), uri=True)
        db.text_factory = lambda b: b.decode("utf-8", "replace")  # damaged text is read, not fatal
        return db

    @property
    def loss(self) -> DataLoss | None:
        lost = self.tally.lost()
        notes = sorted(self._stopped)
        if self._bad_rows:
            notes.append(f"skipped {len(self._bad_rows)} damaged message rows (unknown topic id, or a time or payload of the wrong type)")
        if not (lost or notes):
            return None
        return DataLoss(bytes_total=self.path.stat().st_size, undecodable=lost, undecodable_error=self.tally.error(), notes=notes)

    def mismatch(self) -> list[str]:
        """No second count to cross-check the storage against (see Rosbag2Dir.mismatch)."""
        return []

    def close(self) -> None:
        db = getattr(self, "_db", None)
        if db is not None:
            db.close()
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None

    def channels(self) -> list[ChannelInfo]:
        try:
            counts = dict(self._db.execute("SELECT topic_id, COUNT(*) FROM messages GROUP BY topic_id").fetchall())
        except sqlite3.DatabaseError as exc:
            raise NotALog(f"damaged rosbag2 sqlite3 file: {self.path} ({exc})", path=str(self.path)) from exc
        return [ChannelInfo(name, typ, fmt, counts.get(i, 0), "ros2msg") for i, (name, typ, fmt) in self._topics.items()]

    def iter_messages(
        self, topics: Sequence[str] | None = None, start_ns: int | None = None, end_ns: int | None = None, decode: bool = True
    ) -> Generator[RawMessage, None, None]:
        ids = [i for i, (name, _, _) in self._topics.items() if topics is None or name in topics]
        if not ids:
            return
        # every topic: no topic filter, so that rows of a damaged topic id are seen (and counted)
        sql = "SELECT id, topic_id, timestamp, data FROM messages WHERE 1"
        args: list[int] = []
        if topics is not None:
            sql, args = sql + f" AND topic_id IN ({','.join('?' * len(ids))})", list(ids)
        if start_ns is not None:
            sql, args = sql + " AND timestamp >= ?", [*args, start_ns]
        if end_ns is not None:
            sql, args = sql + " AND timestamp < ?", [*args, end_ns]
        tally, failing = self.tally, set()
        for mid, tid, ts, data in self._rows(sql + " ORDER BY id", args):
            if tid not in self._topics or not isinstance(ts, int) or not isinstance(data, bytes):
                self._bad_rows.add(mid)
                continue
            name, typ, _ = self._topics[tid]
            if not decode:
                yield RawMessage(name, int(ts), data)
                continue
            try:
                msg = self._store(typ).deserialize_cdr(data, typ)
                adapt = joint_source_adapter(typ)
                if adapt is not None:
                    msg = adapt(msg)
            except Exception as exc:  # noqa: BLE001 (one bad message is counted, not fatal)
                tally.failure(name, mid, exc)
                failing.add(name)
                continue
            if name not in tally.decoded:
                tally.decoded.add(name)
            yield RawMessage(name, int(ts), msg)
        tally.check_broken(failing)

    def _rows(self, sql: str, args: list[int]) -> Iterator[tuple[Any, ...]]:
        """The rows of ``sql``; a damaged page stops the read with a note instead of an exception."""
        last = None
        try:
            for row in self._db.execute(sql, args):
                last = row[0]
                yield row
        except sqlite3.DatabaseError as exc:
            where = f"after message id {last}" if last is not None else "before the first message"
            self._stopped.add(f"reading stopped {where}: the database is damaged ({exc}); the messages after it are lost")

    def _store(self, typename: str) -> Any:
        """The typestore for ``typename``: embedded definition when it parses, else ROS 2 Humble."""
        if typename not in self._stores:
            self._stores[typename] = _embedded_store(self._db, typename) or typestore(2)
        return self._stores[typename]



def _embedded_store(db: sqlite3.Connection, typename: str) -> Any:
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    try:
        row = db.execute(
            "SELECT encoded_message_definition FROM message_definitions WHERE topic_type = ? AND encoding = 'ros2msg'",
            (typename,),
        ).fetchone()
    except sqlite3.DatabaseError:
        return None  # older storage without embedded definitions
    if not row or not row[0].strip():
        return None
    store = get_typestore(Stores.ROS2_HUMBLE)
    try:
        store.register(get_types_from_msg(row[0], typename))
    except Exception:  # a stub or unparsable definition: fall back to the built-in types
        return None
    return store


class Rosbag2Dir:
    """A ROS 2 bag directory: metadata.yaml plus one or more storage files (sqlite3 or MCAP)."""

    def __init__(self, path: Path) -> None:
        import yaml

        self.path = path
        try:
            meta = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        except (OSError, yaml.YAMLError, KeyError, TypeError) as exc:
            raise NotALog(f"unreadable rosbag2 metadata.yaml in {path}: {exc}", path=str(path)) from exc
        self.storage = str(meta.get("storage_identifier", ""))
        self.container = f"ros2 bag ({self.storage})"
        files = [path / f for f in meta.get("relative_file_paths", [])]
        missing = [f.name for f in files if not f.exists()]
        if not files or missing:
            raise NotALog(f"rosbag2 directory {path} lists missing storage files: {', '.join(missing) or '(none listed)'}", path=str(path))
        for f in files:
            require_regular_file(f)
        self.parts: list[McapSource | Db3Source] = [McapSource(f) if self.storage == "mcap" else Db3Source(f) for f in files]
        self.meta_counts = {
            t["topic_metadata"]["name"]: int(t.get("message_count", 0)) for t in meta.get("topics_with_message_count", [])
        }

    @property
    def loss(self) -> DataLoss | None:
        return next((p.loss for p in self.parts if p.loss is not None), None)

    def close(self) -> None:
        for p in self.parts:
            p.close()

    def channels(self) -> list[ChannelInfo]:
        merged: dict[str, ChannelInfo] = {}
        for part in self.parts:
            for c in part.channels():
                if c.topic in merged:
                    merged[c.topic].count += c.count
                else:
                    merged[c.topic] = ChannelInfo(c.topic, c.type, c.encoding, c.count, c.schema_encoding)
        return list(merged.values())

    def mismatch(self) -> list[str]:
        """Topics whose storage count differs from metadata.yaml's, as 'topic: a vs b'."""
        stored = {c.topic: c.count for c in self.channels()}
        return [f"{t}: metadata {n}, storage {stored.get(t, 0)}" for t, n in self.meta_counts.items() if stored.get(t, 0) != n]

    def iter_messages(
        self, topics: Sequence[str] | None = None, start_ns: int | None = None, end_ns: int | None = None, decode: bool = True
    ) -> Generator[RawMessage, None, None]:
        for part in self.parts:
            yield from part.iter_messages(topics, start_ns, end_ns, decode)


