"""MCAP files: the indexed reader when the summary is intact, the streaming reader otherwise.

A truncated file has no footer, so no summary: it is read linearly with mcap's
``StreamReader`` up to the damage, and the incomplete chunk at the damage is salvaged as far
as its compressed bytes decompress (mcap itself would drop the whole chunk). What could not
be read is recorded in :attr:`McapSource.loss`.
"""

from __future__ import annotations

import io
import struct
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any, BinaryIO

from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Channel, Chunk, Footer, Message, Schema
from mcap.summary import Summary
from mcap.stream_reader import StreamReader, breakup_chunk

from lwcpl_cli.logs.decoders import DecoderTable
from lwcpl_cli.logs.model import ChannelInfo, DataLoss, RawMessage

MAGIC = b"\x89MCAP0\r\n"
_CHUNK_OPCODE, _MESSAGE_OPCODE, _SCHEMA_OPCODE, _CHANNEL_OPCODE = 0x06, 0x05, 0x03, 0x04
_READ_ERRORS = (McapError, struct.error, EOFError, ValueError, OSError, UnicodeDecodeError, RuntimeError)


class McapSource:
    """One MCAP file. ``iter_messages`` yields decoded messages; ``loss`` is set on damage."""

    container = "mcap"

    def __init__(self, path: Path) -> None:
        self.path = path
        self._fh: BinaryIO = open(path, "rb")
        self.size = path.stat().st_size
        self.summary: Summary | None = self._read_summary()
        self.loss: DataLoss | None = None
        self.decoders = DecoderTable()
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._channel_infos: list[ChannelInfo] | None = None

    def close(self) -> None:
        self._fh.close()

    @property
    def indexed(self) -> bool:
        return self.summary is not None and bool(self.summary.chunk_indexes)

    def _read_summary(self) -> Summary | None:
        try:
            self._fh.seek(0)
            return SeekingReader(self._fh).get_summary()
        except _READ_ERRORS:  # no footer (truncated) or a damaged summary: read by streaming
            return None

    # ------------------------------------------------------------ channels

    def channels(self) -> list[ChannelInfo]:
        """Channels with their message counts (from statistics, or from one streaming pass)."""
        if self._channel_infos is None:
            self._channel_infos = self._summary_channels() if self._has_stats() else self._scan_channels()
        return self._channel_infos

    def _has_stats(self) -> bool:
        return self.summary is not None and self.summary.statistics is not None and bool(self.summary.channels)

    def _summary_channels(self) -> list[ChannelInfo]:
        assert self.summary is not None and self.summary.statistics is not None
        counts = self.summary.statistics.channel_message_counts
        self._schemas.update(self.summary.schemas)
        self._channels.update(self.summary.channels)
        return [self._info(c, counts.get(c.id, 0)) for c in self.summary.channels.values()]

    def _scan_channels(self) -> list[ChannelInfo]:
        counts: dict[int, int] = {}
        for rec in self._stream_records():
            if isinstance(rec, Message):
                counts[rec.channel_id] = counts.get(rec.channel_id, 0) + 1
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
    ) -> Iterator[RawMessage]:
        """Messages of ``topics`` with ``start_ns <= log time < end_ns``, decoded if asked."""
        wanted = set(topics) if topics is not None else None
        for schema, channel, msg in self._iter_records(topics, start_ns, end_ns):
            if wanted is not None and channel.topic not in wanted:
                continue
            if (start_ns is not None and msg.log_time < start_ns) or (end_ns is not None and msg.log_time >= end_ns):
                continue
            data: Any = msg.data
            if decode:
                data = self.decoders.get(channel.message_encoding, schema)(msg.data)
            yield RawMessage(channel.topic, msg.log_time, data)


    def _iter_records(
        self, topics: Sequence[str] | None, start_ns: int | None, end_ns: int | None
    ) -> Iterator[tuple[Schema | None, Channel, Message]]:
        if self.indexed:
            yield from self._iter_indexed(topics, start_ns, end_ns)
            return
        for rec in self._stream_records():
            if isinstance(rec, Message):
                channel = self._channels[rec.channel_id]
                yield self._schemas.get(channel.schema_id), channel, rec

    def _iter_indexed(
        self, topics: Sequence[str] | None, start_ns: int | None, end_ns: int | None
    ) -> Iterator[tuple[Schema | None, Channel, Message]]:
        self._fh.seek(0)
        reader = SeekingReader(self._fh, validate_crcs=False)
        try:
            yield from reader.iter_messages(topics=topics, starting_at=start_ns, ending_before=end_ns)
        except _READ_ERRORS as exc:  # a damaged chunk in an indexed file: keep what came before
            self.loss = DataLoss(reason=f"damaged ({type(exc).__name__}: {exc})", bytes_intact=0, bytes_total=self.size)

    def _stream_records(self) -> Iterator[Schema | Channel | Message]:
        """Records in file order up to the end or the damage, salvaging a partial chunk."""
        self._fh.seek(0)
        good_end = 0
        footer = False
        try:
            for rec in StreamReader(self._fh, skip_magic=False, emit_chunks=True).records:
                yield from self._expand(rec)
                good_end = self._fh.tell()
                footer = footer or isinstance(rec, Footer)
        except _READ_ERRORS as exc:
            salvaged = list(self._salvage(good_end))
            yield from salvaged
            self._set_loss(exc, good_end, sum(isinstance(r, Message) for r in salvaged))
            return
        if not footer:
            self._set_loss(EOFError("no footer"), good_end, 0)

    def _expand(self, rec: Any) -> Iterator[Schema | Channel | Message]:
        for r in breakup_chunk(rec) if isinstance(rec, Chunk) else [rec]:
            if isinstance(r, Schema):
                self._schemas[r.id] = r
            elif isinstance(r, Channel):
                self._channels[r.id] = r
            if isinstance(r, (Schema, Channel, Message)):
                yield r

    def _set_loss(self, exc: BaseException, good_end: int, salvaged: int) -> None:
        why = "truncated" if isinstance(exc, (EOFError, McapError)) else "damaged"
        self.loss = DataLoss(
            reason=f"{why} after byte {good_end} ({type(exc).__name__})",
            bytes_intact=good_end,
            bytes_total=self.size,
            messages_salvaged=salvaged,
        )

    def _salvage(self, offset: int) -> Iterator[Schema | Channel | Message]:
        """Records of the incomplete chunk starting at ``offset``, as far as they decode."""
        self._fh.seek(offset)
        head = self._fh.read(9)
        if len(head) < 9 or head[0] != _CHUNK_OPCODE:
            return
        body = self._fh.read()
        try:
            comp_len = struct.unpack_from("<I", body, 28)[0]
            compression = body[32 : 32 + comp_len].decode()
            data = _decompress_partial(compression, body[32 + comp_len + 8 :])
        except (struct.error, UnicodeDecodeError, ValueError, RuntimeError):
            return
        yield from self._records_in(data)

    def _records_in(self, data: bytes) -> Iterator[Schema | Channel | Message]:
        pos = 0
        while pos + 9 <= len(data):
            opcode, length = data[pos], struct.unpack_from("<Q", data, pos + 1)[0]
            end = pos + 9 + length
            if end > len(data):
                return  # the record the damage cut through
            rec = _parse_chunk_record(opcode, data[pos + 9 : end])
            if rec is not None:
                yield from self._expand(rec)
            pos = end


def _parse_chunk_record(opcode: int, payload: bytes) -> Any:
    from mcap.data_stream import ReadDataStream

    stream = ReadDataStream(io.BytesIO(payload))
    if opcode == _MESSAGE_OPCODE:
        return Message.read(stream, len(payload))
    if opcode == _SCHEMA_OPCODE:
        return Schema.read(stream)
    if opcode == _CHANNEL_OPCODE:
        return Channel.read(stream)
    return None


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
