"""MCAP files, read in file order, every chunk checked against its CRC.

Two ways through a file, the same verdict for the same content:

- **indexed** (intact summary, its CRC checked): the chunks the summary lists, in file order
  (not log-time order: a clock jump backwards must reach the order check as it would from
  a file without a summary), only those a time window or topic set needs. Chunks are
  independent here (the summary holds every schema and channel), so a chunk that fails
  its CRC, does not decompress or is malformed is skipped and reported by its byte offset,
  with the messages and log-time span the index says it held; the others are read.
- **streaming** (no summary: a truncated or still-written file, or a damaged summary): the
  records in file order up to the data-end record. A chunk that fails its check is skipped
  the same way and reading goes on after it (its channels' later messages are counted as
  lost); the data section's CRC is checked too. A cut file is read up to the cut, and the
  incomplete chunk at the cut is salvaged as far as its compressed bytes decompress
  (mcap itself would drop the whole chunk).

A message whose payload does not decode is counted and skipped (:class:`DecodeTally`).
What could not be read is :attr:`McapSource.loss`. The file is opened for reading only.
"""

from __future__ import annotations

import io
import os
import struct
import zlib
from collections.abc import Generator, Iterator, Sequence
from pathlib import Path
from typing import Any, BinaryIO

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import Channel, ChunkIndex, Schema
from mcap.summary import Summary

from lwcpl_cli.logs.decoders import DecoderTable, DecodeTally
from lwcpl_cli.logs.model import ChannelInfo, DataLoss, Damage, RawMessage

MAGIC = b"\x89MCAP0\r\n"
# plain ints: compared per record in the scan loops, where an enum member's lookup costs
_SCHEMA, _CHANNEL, _MESSAGE, _CHUNK, _MESSAGE_INDEX, _DATA_END, _FOOTER = (
    int(op) for op in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE, Opcode.CHUNK, Opcode.MESSAGE_INDEX, Opcode.DATA_END, Opcode.FOOTER)
)
_HEAD = struct.Struct("<BQ")  # opcode, record length
_MSG = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
# a Chunk record's fields up to its compression string: message_start_time, message_end_time,
# uncompressed_size, uncompressed_crc, and the compression string's length (then the string,
# then records as a u64 length and the bytes)
_CHUNK_HEAD = struct.Struct("<QQQII")
_CHUNK_TIMES = struct.Struct("<QQ")  # message_start_time, message_end_time: the first 16 bytes
_FOOTER_LEN = 9 + 8 + 8 + 4
_MAX_NS = 1 << 63  # a log time at or beyond this (year 2262) is damage in a chunk without CRC
_PARSE_ERRORS = (McapError, struct.error, EOFError, ValueError, UnicodeDecodeError, IndexError, OverflowError)
_READ_ERRORS = (*_PARSE_ERRORS, OSError, RuntimeError)

VALIDATE_CRCS = True  # chunk, data-section and summary CRCs (False: trust the bytes, as mcap's default does)


class _Damaged(Exception):
    """A chunk that cannot be used; the message says why."""


class McapSource:
    """One MCAP file. ``iter_messages`` yields decoded messages; ``loss`` says what was lost."""

    container = "mcap"

    def __init__(self, path: Path, validate_crcs: bool | None = None) -> None:
        self.path = path
        self._fh: BinaryIO = open(path, "rb")  # noqa: SIM115 (closed by close())
        self.size = os.fstat(self._fh.fileno()).st_size
        self.validate_crcs = VALIDATE_CRCS if validate_crcs is None else validate_crcs
        self._notes: list[str] = []
        self.warnings: list[str] = []  # findings that lose no data (a damaged summary)
        self.summary: Summary | None = self._read_summary()
        self.decoders = DecoderTable()
        self.tally = DecodeTally()
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        if self.summary is not None:
            self._schemas.update(self.summary.schemas)
            self._channels.update(self.summary.channels)
        self._channel_infos: list[ChannelInfo] | None = None
        self._damage: dict[int, Damage] = {}  # by offset: a chunk read twice is lost once
        self._cut: tuple[int, str, int] | None = None  # (bytes intact, reason, messages salvaged)
        self._orphans: dict[int, set[Any]] = {}  # channel id -> offsets of messages of an unknown channel
        self._bad_times: set[Any] = set()  # messages with an impossible log time
        self._origin: int | None = None
        if self.summary is not None and self.summary.statistics is not None and self.summary.statistics.message_count:
            self._origin = self.summary.statistics.message_start_time
        elif self.indexed and self.summary is not None:  # indexed implies a summary
            self._origin = min(ci.message_start_time for ci in self.summary.chunk_indexes)

    def close(self) -> None:
        self._fh.close()

    def mismatch(self) -> list[str]:
        """No second count to cross-check the storage against (see Rosbag2Dir.mismatch)."""
        return []

    @property
    def indexed(self) -> bool:
        return self.summary is not None and bool(self.summary.chunk_indexes)

    # ------------------------------------------------------------ summary

    def _read_summary(self) -> Summary | None:
        """The summary when the file ends with an intact footer and summary, else None (stream).

        A file without its closing magic is cut or still being written: streaming finds out
        what is missing. A footer whose summary fails its CRC or does not parse is a damaged
        index over data that may be intact: a warning, then streaming.
        """
        if self.size < len(MAGIC) + _FOOTER_LEN + len(MAGIC):
            return None
        self._fh.seek(self.size - len(MAGIC))
        if self._fh.read(len(MAGIC)) != MAGIC:
            return None
        if self.validate_crcs and not self._summary_crc_ok():
            self.warnings.append("the summary section fails its CRC (the index is damaged, not the data): read in full by streaming")
            return None
        try:
            self._fh.seek(0)
            return SeekingReader(self._fh).get_summary()
        except _READ_ERRORS as exc:
            self.warnings.append(f"the summary section does not parse ({type(exc).__name__}): read in full by streaming")
            return None

    def _summary_crc_ok(self) -> bool:
        """The footer's CRC over the summary section (0: not recorded, nothing to check)."""
        self._fh.seek(self.size - len(MAGIC) - _FOOTER_LEN)
        footer = self._fh.read(_FOOTER_LEN)
        opcode, _, summary_start, _, crc = struct.unpack("<BQQQI", footer)
        if opcode != _FOOTER or summary_start > self.size:
            return False
        if crc == 0 or summary_start == 0:
            return True
        self._fh.seek(summary_start)
        return zlib.crc32(self._fh.read(self.size - len(MAGIC) - 4 - summary_start)) == crc

    # ------------------------------------------------------------ loss

    @property
    def loss(self) -> DataLoss | None:
        """What the reads so far could not get (None: nothing lost)."""
        undecodable = self.tally.lost()
        orphans = sum(len(v) for v in self._orphans.values())
        notes = list(self._notes)
        if orphans:
            ids = ", ".join(str(c) for c in sorted(self._orphans))
            notes.append(f"{orphans} messages of channel{'s' if len(self._orphans) > 1 else ''} {ids} are lost: "
                         "the channel's definition was in a damaged part")
        if self._bad_times:
            notes.append(f"skipped {len(self._bad_times)} messages with an impossible log time (at or after 2262): "
                         "damaged bytes in a chunk that carries no CRC")
        if not (self._damage or self._cut or undecodable or notes):
            return None
        loss = DataLoss(
            bytes_total=self.size, damaged=sorted(self._damage.values(), key=lambda d: d.offset),
            undecodable=undecodable, undecodable_error=self.tally.error(), notes=notes, origin_ns=self._origin,
        )
        if self._cut is not None:
            loss.bytes_intact, loss.cut_reason, loss.messages_salvaged = self._cut
        return loss

    def _damaged(self, offset: int, length: int, why: str, messages: int | None = None,
                 start_ns: int | None = None, end_ns: int | None = None) -> None:
        if offset not in self._damage:
            self._damage[offset] = Damage(offset, length, why, messages, start_ns, end_ns)

    def _seen_time(self, t: int) -> None:
        if self._origin is None or t < self._origin:
            self._origin = t

    # ------------------------------------------------------------ channels

    def channels(self) -> list[ChannelInfo]:
        """Channels with their message counts (from statistics, or from one streaming pass)."""
        if self._channel_infos is None:
            self._channel_infos = self._summary_channels() if self._has_stats() else self._scan_channels()
        return self._channel_infos

    def _has_stats(self) -> bool:
        return self.summary is not None and self.summary.statistics is not None and bool(self.summary.channels)

    def _summary_channels(self) -> list[ChannelInfo]:
        if self.summary is None or self.summary.statistics is None:  # callers check _has_stats first
            raise RuntimeError("_summary_channels needs the summary's statistics")
        counts = self.summary.statistics.channel_message_counts
        return [self._info(c, counts.get(c.id, 0)) for c in self.summary.channels.values()]

    def _scan_channels(self) -> list[ChannelInfo]:
        counts: dict[int, int] = {}
        for channel, _, _, _ in self._iter_raw(None, None, None):
            counts[channel.id] = counts.get(channel.id, 0) + 1
        return [self._info(c, counts.get(c.id, 0)) for c in self._channels.values()]

    def _info(self, c: Channel, count: int) -> ChannelInfo:
        schema = self._schemas.get(c.schema_id)
        return ChannelInfo(
            topic=c.topic,
            type=schema.name if schema else "",
            encoding=c.message_encoding,
            count=count,
            schema_encoding=schema.encoding if schema else "",
        )

    # ------------------------------------------------------------ messages

    def iter_messages(
        self, topics: Sequence[str] | None = None, start_ns: int | None = None, end_ns: int | None = None, decode: bool = True
    ) -> Generator[RawMessage, None, None]:
        """Messages of ``topics`` with ``start_ns <= log time < end_ns`` in file order, decoded if asked.

        A message that does not decode is counted in :attr:`loss` and skipped.
        """
        tally, failing = self.tally, set()
        for channel, log_ns, data, key in self._iter_raw(topics, start_ns, end_ns):
            if decode:
                decoder = self.decoders.get(channel.message_encoding, self._schemas.get(channel.schema_id))
                try:
                    msg = decoder(data)
                except Exception as exc:  # noqa: BLE001 (any decoder failure is one bad message)
                    tally.failure(channel.topic, key, exc)
                    failing.add(channel.topic)
                    continue
                if channel.topic not in tally.decoded:
                    tally.decoded.add(channel.topic)
                yield RawMessage(channel.topic, log_ns, msg)
            else:
                yield RawMessage(channel.topic, log_ns, data)
        tally.check_broken(failing)

    def _iter_raw(
        self, topics: Sequence[str] | None, start_ns: int | None, end_ns: int | None
    ) -> Iterator[tuple[Channel, int, bytes, Any]]:
        """(channel, log time, payload, place in the file) of the wanted messages, in file order."""
        wanted = set(topics) if topics is not None else None
        source = self._indexed_messages(wanted, start_ns, end_ns) if self.indexed else self._streamed_messages()
        for cid, log_ns, data, key in source:
            if (start_ns is not None and log_ns < start_ns) or (end_ns is not None and log_ns >= end_ns):
                continue
            channel = self._channels.get(cid)
            if channel is None:
                self._orphans.setdefault(cid, set()).add(key)
                continue
            if wanted is not None and channel.topic not in wanted:
                continue
            yield channel, log_ns, data, key

    # ------------------------------------------------------------ indexed

    def _indexed_messages(self, wanted: set[str] | None, start_ns: int | None, end_ns: int | None) -> Iterator[tuple[int, int, bytes, Any]]:
        if self.summary is None:  # only called when the file is indexed
            raise RuntimeError("_indexed_messages needs the summary")
        ids = {c.id for c in self.summary.channels.values() if c.topic in wanted} if wanted is not None else None
        for ci in sorted(self.summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
            if start_ns is not None and ci.message_end_time < start_ns:
                continue
            if end_ns is not None and ci.message_start_time >= end_ns:
                continue
            if ids is not None and ci.message_index_offsets and ids.isdisjoint(ci.message_index_offsets):
                continue
            data = self._indexed_chunk(ci)
            if data is not None:
                yield from self._chunk_messages(data, ci.chunk_start_offset)

    def _indexed_chunk(self, ci: ChunkIndex) -> bytes | None:
        """The decompressed records of the chunk ``ci`` points to, or None (damage recorded)."""
        try:
            if ci.chunk_start_offset + ci.chunk_length > self.size:
                raise _Damaged("the index points past the end of the file")
            self._fh.seek(ci.chunk_start_offset)
            raw = self._fh.read(ci.chunk_length)
            if len(raw) < ci.chunk_length:
                raise _Damaged("the file ends inside it")
            opcode, length = _HEAD.unpack_from(raw)
            if opcode != _CHUNK or 9 + length > len(raw):
                raise _Damaged("no chunk record at the offset the index gives")
            return self._chunk_data(memoryview(raw)[9 : 9 + length])
        except _Damaged as exc:
            self._damaged(ci.chunk_start_offset, ci.chunk_length, str(exc), self._indexed_count(ci), ci.message_start_time, ci.message_end_time)
            return None

    def _indexed_count(self, ci: ChunkIndex) -> int | None:
        """Messages in a chunk by its message-index records (None when they cannot be read)."""
        total = 0
        try:
            for offset in ci.message_index_offsets.values():
                self._fh.seek(offset)
                opcode, _, _, nbytes = struct.unpack("<BQHI", self._fh.read(15))
                if opcode != _MESSAGE_INDEX:
                    return None
                total += nbytes // 16
        except (struct.error, OSError, OverflowError, ValueError):
            return None
        return total if ci.message_index_offsets else None

    # ------------------------------------------------------------ chunks

    def _chunk_data(self, body: memoryview) -> bytes:
        """Decompress a chunk record's body and check its CRC; raise _Damaged."""
        try:
            start, end, size, crc, compression, records_at = _chunk_header(body)
            (rlen,) = struct.unpack_from("<Q", body, records_at)
        except _PARSE_ERRORS as exc:
            raise _Damaged("its header is malformed") from exc
        self._seen_time(start)
        comp = body[records_at + 8 : records_at + 8 + rlen]
        if len(comp) < rlen:
            raise _Damaged("its records run past its end")
        data = _decompress(compression, comp, size)
        if len(data) != size:
            raise _Damaged(f"it decompresses to {len(data)} bytes, its header says {size}")
        if self.validate_crcs and crc != 0 and zlib.crc32(data) != crc:
            raise _Damaged(f"CRC mismatch (stored {crc:#010x}, computed {zlib.crc32(data):#010x})")
        return data

    def _chunk_messages(self, data: bytes, chunk_offset: int) -> Iterator[tuple[int, int, bytes, Any]]:
        """Messages of a decompressed chunk (schemas and channels registered on the way)."""
        pos, n, idx = 0, len(data), 0
        head, msg = _HEAD.unpack_from, _MSG.unpack_from
        while pos + 9 <= n:
            opcode, length = head(data, pos)
            end = pos + 9 + length
            if end > n:
                self._malformed_chunk(chunk_offset, pos)
                return
            if opcode == _MESSAGE:
                if length < _MSG.size:
                    self._malformed_chunk(chunk_offset, pos)
                    return
                cid, _, log_ns, _ = msg(data, pos + 9)
                if log_ns >= _MAX_NS:
                    self._bad_times.add((chunk_offset, idx))
                else:
                    yield cid, log_ns, data[pos + 31 : end], (chunk_offset, idx)
                idx += 1
            elif opcode in (_SCHEMA, _CHANNEL) and not self._register(opcode, data[pos + 9 : end]):
                self._malformed_chunk(chunk_offset, pos)
                return
            pos = end

    def _malformed_chunk(self, chunk_offset: int, pos: int) -> None:
        # a chunk that passed its CRC (or has none) but whose records do not parse: the records
        # before the bad one were read; count the rest as damage of this chunk
        self._notes_once(f"the chunk at byte {chunk_offset} holds a malformed record at its byte {pos}: its later records are lost")

    def _notes_once(self, note: str) -> None:
        if note not in self._notes:
            self._notes.append(note)

    def _register(self, opcode: int, payload: bytes) -> bool:
        try:
            stream = ReadDataStream(io.BytesIO(payload))
            if opcode == _SCHEMA:
                s = Schema.read(stream)
                self._schemas.setdefault(s.id, s)
            else:
                c = Channel.read(stream)
                self._channels.setdefault(c.id, c)
        except _PARSE_ERRORS:
            return False
        return True

    # ------------------------------------------------------------ streaming

    def _streamed_messages(self) -> Iterator[tuple[int, int, bytes, Any]]:
        """Records in file order up to the data-end record, the damage or the cut."""
        fh, size = self._fh, self.size
        fh.seek(0)
        crc = zlib.crc32(fh.read(len(MAGIC))) if self.validate_crcs else 0
        pos = len(MAGIC)
        skipped_chunk = False
        while True:
            head = fh.read(9)
            if len(head) < 9:
                self._cut = self._cut or (pos, "truncated", 0)
                return
            opcode, length = _HEAD.unpack(head)
            if opcode in (_DATA_END, _FOOTER):
                if opcode == _DATA_END and self.validate_crcs:
                    self._check_data_section(fh.read(min(length, 4)), crc, pos, skipped_chunk)
                return  # the summary after it is no data
            if length > size - pos - 9:  # the record runs past the end of the file
                if opcode == _CHUNK:
                    yield from self._salvage(pos, fh.read())
                else:
                    self._cut = self._cut or (pos, "truncated", 0)
                return
            if opcode == 0:
                self._cut = self._cut or (pos, "damaged (an invalid record header)", 0)
                return
            if opcode not in (_CHUNK, _MESSAGE, _SCHEMA, _CHANNEL):  # attachments, indexes, metadata: no data
                crc = self._skip(head, length, crc)
                pos += 9 + length
                continue
            body = fh.read(length)
            if self.validate_crcs:
                crc = zlib.crc32(body, zlib.crc32(head, crc))
            if opcode == _CHUNK:
                try:
                    data = self._chunk_data(memoryview(body))
                except _Damaged as exc:
                    skipped_chunk = True
                    self._damaged(pos, 9 + length, str(exc), None, *_chunk_span(body))
                else:
                    yield from self._chunk_messages(data, pos)
            elif opcode == _MESSAGE:
                try:
                    cid, _, log_ns, _ = _MSG.unpack_from(body)
                except struct.error:
                    self._cut = self._cut or (pos, "damaged (a malformed message record)", 0)
                    return
                if log_ns >= _MAX_NS:
                    self._bad_times.add((pos, 0))
                else:
                    self._seen_time(log_ns)
                    yield cid, log_ns, body[22:], (pos, 0)
            elif opcode in (_SCHEMA, _CHANNEL) and not self._register(opcode, body):
                self._cut = self._cut or (pos, f"damaged (a malformed {'schema' if opcode == _SCHEMA else 'channel'} record)", 0)
                return
            pos += 9 + length

    def _skip(self, head: bytes, length: int, crc: int) -> int:
        """Pass over a record that holds no messages (read in blocks only to keep the CRC)."""
        if not self.validate_crcs:
            self._fh.seek(length, os.SEEK_CUR)
            return crc
        crc = zlib.crc32(head, crc)
        while length > 0:
            block = self._fh.read(min(length, 1 << 20))
            crc = zlib.crc32(block, crc)
            length -= len(block)
        return crc

    def _check_data_section(self, raw: bytes, crc: int, pos: int, skipped_chunk: bool) -> None:
        if len(raw) < 4:
            return
        (stored,) = struct.unpack("<I", raw)
        if stored != 0 and stored != crc and not skipped_chunk:  # a skipped chunk already explains it
            self._notes_once(
                f"the data section (bytes 0–{pos}) fails its CRC although every chunk passes its own: "
                "a record outside the chunks is damaged and was read as it is"
            )

    def _salvage(self, offset: int, body: bytes) -> Iterator[tuple[int, int, bytes, Any]]:
        """Messages of the incomplete chunk at ``offset`` (``body``: what follows its header)."""
        salvaged = 0
        try:
            *_, compression, records_at = _chunk_header(body)
            data = _decompress_partial(compression, body[records_at + 8 :])
        except (struct.error, UnicodeDecodeError, ValueError, RuntimeError):
            data = b""
        try:
            for m in self._chunk_messages(data[: _complete_length(data)], offset):
                salvaged += 1
                yield m
        finally:
            self._cut = self._cut or (offset, "truncated", salvaged)


def _chunk_header(body: bytes | memoryview) -> tuple[int, int, int, int, str, int]:
    """(message_start_time, message_end_time, uncompressed_size, uncompressed_crc, compression,
    offset of the records' u64 length) of a Chunk record's ``body``; struct.error or
    UnicodeDecodeError when it is too short or garbled."""
    start, end, size, crc, clen = _CHUNK_HEAD.unpack_from(body)
    at = _CHUNK_HEAD.size + clen
    if at > len(body):
        raise struct.error("chunk header cut inside its compression string")
    return start, end, size, crc, bytes(body[_CHUNK_HEAD.size : at]).decode(), at


def _chunk_span(body: bytes) -> tuple[int | None, int | None]:
    try:
        start, end = _CHUNK_TIMES.unpack_from(body)
    except struct.error:
        return None, None
    return start, end


def _complete_length(data: bytes) -> int:
    """Bytes of ``data`` up to the end of its last complete record (what a cut chunk still holds)."""
    pos = 0
    while pos + 9 <= len(data):
        end = pos + 9 + _HEAD.unpack_from(data, pos)[1]
        if end > len(data):
            break
        pos = end
    return pos


def _decompress(compression: str, data: memoryview, size: int) -> bytes:
    """A whole chunk's records; raises _Damaged when they do not decompress."""
    try:
        if compression == "zstd":
            import zstandard

            return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
        if compression == "lz4":
            import lz4.frame

            return bytes(lz4.frame.decompress(data))
    except Exception as exc:  # noqa: BLE001 (zstandard.ZstdError, lz4's RuntimeError, ...)
        raise _Damaged(f"it does not decompress ({compression}: {exc})") from exc
    if compression == "":
        return bytes(data)
    raise _Damaged(f"unknown compression {compression!r}")


def _decompress_partial(compression: str, data: bytes) -> bytes:
    """As much of a cut-off compressed chunk as decompresses."""
    if compression == "zstd":
        import zstandard

        out = io.BytesIO()
        dec = zstandard.ZstdDecompressor().decompressobj()
        try:
            out.write(dec.decompress(data))
        except zstandard.ZstdError:
            pass
        return out.getvalue()
    if compression == "lz4":
        import lz4.frame

        try:
            return bytes(lz4.frame.LZ4FrameDecompressor().decompress(data))
        except RuntimeError:
            return b""
    return data
