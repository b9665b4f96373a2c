"""What lwcpl needs from a log, independent of its container and encoding."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

#: the tool frame lwcpl adds to a robot model, and the frame of the wrenches in its logs
TOOL_FRAME = "lwcpl_tool"


@dataclass
class JointLog:
    """Joint states (and optionally wrenches) of one recording.

    Times are int64 nanoseconds (log time; ``header_ns`` the message header stamps).

    joint_names : names in the order of the columns of ``position``
    t_ns        : shape (K,)
    position    : shape (K, n), rad
    velocity    : shape (K, n), rad/s, or None when the messages carry none
    header_ns   : shape (K,) or None (then equal to ``t_ns``)
    wrench_t_ns : shape (Kw,) or None
    wrench      : shape (Kw, 6), [fx fy fz tx ty tz] in ``wrench_frame`` axes (N, Nm), or None
    """

    joint_names: tuple[str, ...]
    t_ns: NDArray[np.int64]
    position: NDArray[np.float64]
    velocity: NDArray[np.float64] | None = None
    header_ns: NDArray[np.int64] | None = None
    wrench_t_ns: NDArray[np.int64] | None = None
    wrench: NDArray[np.float64] | None = None
    wrench_frame: str = TOOL_FRAME
    joint_topic: str = "/joint_states"
    wrench_topic: str = "/ft_sensor/wrench"


@dataclass
class ChannelInfo:
    """A topic as the container describes it (no decoding): type, encoding, message count."""

    topic: str
    type: str
    encoding: str
    count: int
    schema_encoding: str = ""


@dataclass(frozen=True)
class RawMessage:
    """One message: topic, log time (ns), and the decoded message (or raw bytes)."""

    topic: str
    log_ns: int
    msg: Any


@dataclass
class Damage:
    """A region of a log that was skipped: a chunk that failed its check, with what it held.

    offset, length : bytes of the region in the file
    why            : what failed ("CRC mismatch", "does not decompress (...)", ...)
    messages       : messages it held, when the index says (None: unknown)
    start_ns/end_ns: log-time span it covered, when known
    """

    offset: int
    length: int
    why: str
    messages: int | None = None
    start_ns: int | None = None
    end_ns: int | None = None


@dataclass
class DataLoss:
    """What part of a damaged log could not be read.

    bytes_intact      : the file was read up to here (end of the last complete record); all of
                        it unless the file is cut or its record framing is broken there
    cut_reason        : why reading stopped at ``bytes_intact`` ("truncated", or "damaged" with
                        what was found), empty when it did not stop early
    messages_salvaged : messages recovered from the incomplete chunk after ``bytes_intact``
    damaged           : regions skipped in the middle (chunks that failed their check)
    undecodable       : {topic: messages whose payload could not be decoded (skipped)}
    notes             : other findings that make the read incomplete or unverified
    origin_ns         : log time the spans of ``damaged`` are given from (the log's first)
    """

    bytes_total: int
    bytes_intact: int | None = None
    cut_reason: str = ""
    messages_salvaged: int = 0
    damaged: list[Damage] = field(default_factory=list)
    undecodable: dict[str, int] = field(default_factory=dict)
    undecodable_error: str = ""
    notes: list[str] = field(default_factory=list)
    origin_ns: int | None = None

    @property
    def bytes_damaged(self) -> int:
        """Bytes whose content is lost: the skipped regions plus everything after a cut."""
        tail = self.bytes_total - self.bytes_intact if self.bytes_intact is not None else 0
        return max(tail, 0) + sum(d.length for d in self.damaged)

    @property
    def messages_lost(self) -> int | None:
        """Messages known to be lost (skipped chunks by their index, undecodable ones); None: unknown."""
        known = [d.messages for d in self.damaged]
        if any(n is None for n in known) or (self.bytes_intact is not None and self.bytes_intact < self.bytes_total):
            return None
        return sum(n or 0 for n in known) + sum(self.undecodable.values())

    def describe(self, messages_read: int) -> str:
        salvaged = f", {self.messages_salvaged} of them recovered from the incomplete chunk" if self.messages_salvaged else ""
        parts = [self._describe_damaged()] if self.damaged else []
        parts.append(f"read {messages_read} messages{salvaged}")
        if self.undecodable:
            per_topic = ", ".join(f"{n} on {t}" for t, n in sorted(self.undecodable.items()))
            n = sum(self.undecodable.values())
            parts.append(f"skipped {n} message{'s' if n > 1 else ''} that do{'' if n > 1 else 'es'} not decode ({per_topic}; first: {self.undecodable_error})")
        parts.extend(self.notes)
        if self.bytes_intact is not None:
            tail = self.bytes_total - self.bytes_intact
            if tail > 0:
                parts.append(
                    f"the last {tail} of {self.bytes_total} bytes are incomplete or damaged and "
                    "whatever they held after that point is lost"
                )
            else:
                parts.append("the file ends there, at a record boundary, but was never finished (no data-end record or index): whatever was recorded after that is missing")
        head = f"log {self.cut_reason} after byte {self.bytes_intact}" if self.bytes_intact is not None else "log damaged"
        return f"{head}: " + "; ".join(parts)

    def _describe_damaged(self) -> str:
        def what(d: Damage, of: str = "") -> list[str]:
            out = [f"{d.length}{of} bytes"]
            if d.messages is not None:
                out.append(f"{d.messages} messages")
            if d.start_ns is not None and d.end_ns is not None and self.origin_ns is not None:
                out.append(f"log time {(d.start_ns - self.origin_ns) / 1e9:.3f}–{(d.end_ns - self.origin_ns) / 1e9:.3f} s")
            return out

        if len(self.damaged) == 1:
            d = self.damaged[0]
            return f"skipped the chunk at byte {d.offset} ({', '.join(what(d, f' of {self.bytes_total}'))}): {d.why}"
        n = len(self.damaged)
        msgs = [d.messages for d in self.damaged]
        total = [f"{sum(d.length for d in self.damaged)} of {self.bytes_total} bytes"]
        if all(m is not None for m in msgs):
            total.append(f"{sum(m or 0 for m in msgs)} messages")
        each = "; ".join(f"at byte {d.offset} ({', '.join(what(d))}): {d.why}" for d in self.damaged[:5])
        more = f"; and {n - 5} more" if n > 5 else ""
        return f"skipped {n} damaged chunks ({', '.join(total)}): {each}{more}"
