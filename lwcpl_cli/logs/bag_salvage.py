"""ROS 1 bags that rosbags cannot open: truncated, unindexed (``.bag.active``), damaged index.

rosbags reads a bag through its index (connection and chunk-info records at the end), so a
bag cut short, or left by a killed ``rosbag record`` with ``index_pos = 0``, is refused. This
reads the records of a v2.0 bag in file order instead: connection and message-data records,
inside chunks (none, bz2, lz4) or not, up to the end of the file or the first record that is
incomplete or malformed. The chunk cut by the end of the file is salvaged as far as its
bytes decompress; an open chunk of a killed recorder (its sizes still 0) is read from what
follows it. Nothing here sorts by time: messages come in the order they were recorded.
"""

from __future__ import annotations

import bz2
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

from rosbags.rosbag1.reader import normalize
from rosbags.typesys.msg import normalize_msgtype

_MSG_DATA, _BAG_HEADER, _CHUNK, _CONNECTION = 0x02, 0x03, 0x05, 0x07
_U32 = struct.Struct("<I")
MAGIC = b"#ROSBAG V2.0\n"


class _Bad(Exception):
    """A record that is incomplete ("truncated") or malformed ("damaged ...")."""


@dataclass
class Connection:
    id: int
    topic: str
    msgtype: str
    msgdef: str


@dataclass
class SalvageCut:
    """Where reading stopped: bytes up to the end of the last complete record, and why."""

    offset: int
    reason: str
    salvaged: int = 0  # messages recovered from the incomplete chunk after ``offset``


def _fields(raw: bytes) -> dict[str, bytes]:
    out, pos = {}, 0
    while pos < len(raw):
        if pos + 4 > len(raw):
            raise _Bad("damaged (a malformed record header)")
        (n,) = _U32.unpack_from(raw, pos)
        name, sep, value = raw[pos + 4 : pos + 4 + n].partition(b"=")
        if pos + 4 + n > len(raw) or not sep:
            raise _Bad("damaged (a malformed record header)")
        out[name.decode("ascii", "replace")] = value
        pos += 4 + n
    return out


def _records(buf: bytes) -> Iterator[tuple[int, dict[str, bytes], bytes, int]]:
    """(offset, header, data, end) of the complete records in ``buf``; stops at an incomplete one."""
    pos = 0
    while pos + 4 <= len(buf):
        (hlen,) = _U32.unpack_from(buf, pos)
        if pos + 8 + hlen > len(buf):
            return
        header = _fields(buf[pos + 4 : pos + 4 + hlen])
        (dlen,) = _U32.unpack_from(buf, pos + 4 + hlen)
        end = pos + 8 + hlen + dlen
        if end > len(buf):
            return
        yield pos, header, buf[pos + 8 + hlen : end], end
        pos = end


def _decompress(compression: str, data: bytes, partial: bool) -> bytes:
    if compression == "none":
        return data
    try:
        if compression == "bz2":
            return bz2.BZ2Decompressor().decompress(data) if partial else bz2.decompress(data)
        if compression == "lz4":
            import lz4.frame

            return bytes(lz4.frame.LZ4FrameDecompressor().decompress(data) if partial else lz4.frame.decompress(data))
    except (OSError, ValueError, RuntimeError, EOFError) as exc:
        if partial:
            return b""
        raise _Bad(f"damaged (a {compression} chunk that does not decompress)") from exc
    raise _Bad(f"damaged (unknown chunk compression {compression!r})")


class Ros1Salvage:
    """The records of a ROS 1 v2.0 bag in file order, as far as they go (see the module doc)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.size = path.stat().st_size
        self.connections: dict[int, Connection] = {}
        self.cut: SalvageCut | None = None
        self.orphans = 0
        self.connections = {c.id: c for c in self._scan_connections()}

    def _scan_connections(self) -> list[Connection]:
        return [c for c in self._walk(messages=False) if isinstance(c, Connection)]

    def messages(self) -> Iterator[tuple[Connection, int, bytes]]:
        """(connection, time ns, serialized message) in file order."""
        for item in self._walk(messages=True):
            if isinstance(item, tuple):
                conn = self.connections.get(item[0])
                if conn is None:
                    self.orphans += 1
                    continue
                yield conn, item[1], item[2]

    def _walk(self, messages: bool) -> Iterator[Connection | tuple[int, int, bytes]]:
        with open(self.path, "rb") as fh:
            if fh.read(len(MAGIC)) != MAGIC:
                self.cut = SalvageCut(0, "damaged (no ROS 1 v2.0 magic)")
                return
            yield from self._walk_file(fh, messages)

    def _walk_file(self, fh: BinaryIO, messages: bool) -> Iterator[Connection | tuple[int, int, bytes]]:
        pos = len(MAGIC)
        while True:
            fh.seek(pos)
            head = fh.read(4)
            if len(head) < 4:
                if head or pos < self.size:
                    self._stop(pos, "truncated")
                return
            (hlen,) = _U32.unpack(head)
            try:
                if hlen > self.size - pos - 4:
                    raise _Bad("truncated")
                header = _fields(fh.read(hlen))
                dlen_raw = fh.read(4)
                if len(dlen_raw) < 4:
                    raise _Bad("truncated")
                (dlen,) = _U32.unpack(dlen_raw)
                op = header.get("op", b"\xff")[0]
                if op == _CHUNK and dlen > self.size - pos - 8 - hlen:  # the chunk the end of the file cut
                    yield from self._partial_chunk(header, fh.read(), pos, messages)
                    return
                if dlen > self.size - pos - 8 - hlen:
                    raise _Bad("truncated")
                data = fh.read(dlen)
                if op == _CHUNK:
                    compression = header.get("compression", b"none").decode()
                    if dlen == 0 and compression != "none" and pos + 8 + hlen < self.size:
                        # an open chunk of a killed recorder: its stream runs to the end of the file
                        yield from self._partial_chunk(header, fh.read(), pos, messages)
                        return
                    for _, h, d, _ in _records(_decompress(compression, data, partial=False)):
                        yield from self._item(h, d, messages)
                else:
                    yield from self._item(header, data, messages)
            except _Bad as exc:
                self._stop(pos, str(exc))
                return
            except (struct.error, IndexError, UnicodeDecodeError) as exc:
                self._stop(pos, f"damaged ({type(exc).__name__})")
                return
            pos += 8 + hlen + dlen
            if pos >= self.size:
                self._stop(pos, "truncated")  # complete records, but no index: never finished
                return

    def _partial_chunk(self, header: dict[str, bytes], rest: bytes, pos: int, messages: bool) -> Iterator[Connection | tuple[int, int, bytes]]:
        compression = header.get("compression", b"none").decode()
        salvaged = 0
        try:
            data = _decompress(compression, rest, partial=True)
            for _, h, d, _ in _records(data):
                for item in self._item(h, d, messages):
                    salvaged += isinstance(item, tuple)
                    yield item
        except (_Bad, struct.error, IndexError, UnicodeDecodeError):
            pass
        self._stop(pos, "truncated", salvaged)

    def _item(self, header: dict[str, bytes], data: bytes, messages: bool) -> Iterator[Connection | tuple[int, int, bytes]]:
        op = header.get("op", b"\xff")[0]
        if op == _CONNECTION:
            conn = _U32.unpack(header["conn"])[0]
            fields = _fields(data)
            msgtype = normalize_msgtype(fields["type"].decode())  # the names rosbags registers types under
            yield Connection(conn, normalize(header["topic"].decode()), msgtype, fields.get("message_definition", b"").decode())
        elif op == _MSG_DATA and messages:
            sec, nsec = struct.unpack("<II", header["time"])
            yield _U32.unpack(header["conn"])[0], sec * 1_000_000_000 + nsec, data

    def _stop(self, offset: int, reason: str, salvaged: int = 0) -> None:
        if self.cut is None or offset < self.cut.offset or (offset == self.cut.offset and salvaged > self.cut.salvaged):
            self.cut = SalvageCut(offset, reason, salvaged)
