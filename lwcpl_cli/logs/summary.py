"""What ``lwcpl info`` shows: topics, types, encodings, counts, times, rates, joint names.

Counts and times come from one pass over the messages (not from the container's
statistics, which can disagree with the storage); shapes and joint names from decoding
the first messages of each topic.
"""

from __future__ import annotations

import contextlib
import itertools
import os
from dataclasses import asdict, dataclass, field
from typing import Any

from lwcpl_cli.logs.decoders import field as get
from lwcpl_cli.logs.reader import LogSource, open_log
from lwcpl_cli.logs.topics import JOINT, topic_shapes

NAME_SCAN = 200  # messages per joint topic scanned for joint names (publishers may differ)


@dataclass
class TopicSummary:
    topic: str
    type: str
    encoding: str
    count: int
    first_ns: int | None = None
    last_ns: int | None = None
    rate_hz: float | None = None
    shape: str = ""
    joint_names: list[str] = field(default_factory=list)
    error: str = ""


@dataclass
class LogSummary:
    path: str
    container: str
    messages: int
    start_ns: int | None
    end_ns: int | None
    topics: list[TopicSummary]
    data_loss: str | None = None
    warnings: list[str] = field(default_factory=list)

    @property
    def duration_s(self) -> float:
        if self.start_ns is None or self.end_ns is None:
            return 0.0
        return (self.end_ns - self.start_ns) / 1e9

    def as_dict(self) -> dict[str, Any]:
        return {**asdict(self), "duration_s": self.duration_s}


def summarize(path: str | os.PathLike[str]) -> LogSummary:
    """Summarise a log of any supported container."""
    with open_log(path) as source:
        return _summarize(source)


def _summarize(source: LogSource) -> LogSummary:
    times = _scan_times(source)
    topics = []
    for s in topic_shapes(source):
        c = s.channel
        n, lo, hi = times.get(c.topic, (0, None, None))
        rate = (n - 1) / ((hi - lo) / 1e9) if n > 1 and hi is not None and lo is not None and hi > lo else None
        names = _joint_names(source, c.topic) if s.shape == JOINT else []
        topics.append(TopicSummary(c.topic, c.type, c.encoding, n, lo, hi, rate, s.shape, names, s.error))
    at_zero = _at_log_time_zero(topics)
    firsts = [t.first_ns for t in topics if t.first_ns is not None and t not in at_zero]
    lasts = [t.last_ns for t in topics if t.last_ns is not None]
    summary = LogSummary(
        str(source.path), source.container, sum(t.count for t in topics),
        min(firsts) if firsts else None, max(lasts) if lasts else None, topics,
    )
    for t in at_zero:
        summary.warnings.append(
            f"{t.topic}: its first message has log time 0 (1970-01-01; a recorder that logs latched messages at time "
            "0?) while the log runs at wall-clock times; start and duration leave it out"
        )
    loss = source.loss
    summary.data_loss = loss.describe(summary.messages) if loss else None
    summary.warnings.extend(source_warnings(source))
    if mismatch := source.mismatch():
        summary.warnings.append("metadata.yaml counts differ from the storage (storage counts shown): " + "; ".join(mismatch))
    return summary


#: a log time below this (the first day after the epoch) beside ones above WALL_CLOCK_NS is a
#: message stamped 0 by its recorder, not a recording that started in 1970
ZERO_TIME_NS = 86_400 * 10**9
WALL_CLOCK_NS = 365 * 86_400 * 10**9


def _at_log_time_zero(topics: list[TopicSummary]) -> list[TopicSummary]:
    lasts = [t.last_ns for t in topics if t.last_ns is not None]
    if not lasts or max(lasts) < WALL_CLOCK_NS:
        return []
    zero = [t for t in topics if t.first_ns is not None and t.first_ns < ZERO_TIME_NS]
    return zero if len(zero) < len(topics) else []


def source_warnings(source: LogSource) -> list[str]:
    """Findings of the reader that lose no data (a damaged MCAP summary), for every storage part."""
    parts = getattr(source, "parts", [source])
    return [f"{getattr(p, 'path', source.path)}: {w}" for p in parts for w in getattr(p, "warnings", [])]


def _scan_times(source: LogSource) -> dict[str, tuple[int, int, int]]:
    """{topic: (count, first log time, last log time)} in one pass without decoding."""
    out: dict[str, list[int]] = {}
    for m in source.iter_messages(decode=False):
        rec = out.get(m.topic)
        if rec is None:
            out[m.topic] = [1, m.log_ns, m.log_ns]
        else:
            rec[0] += 1
            rec[1] = min(rec[1], m.log_ns)
            rec[2] = max(rec[2], m.log_ns)
    return {k: (v[0], v[1], v[2]) for k, v in out.items()}


def _joint_names(source: LogSource, topic: str) -> list[str]:
    names: dict[str, None] = {}
    with contextlib.closing(source.iter_messages([topic])) as it:
        for m in itertools.islice(it, NAME_SCAN):
            names.update(dict.fromkeys(get(m.msg, "name") or ()))
    return list(names)
