"""What lwcpl needs from a log, independent of its container and encoding."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray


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
    wrench_frame: str = "lwcpl_tool"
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
class DataLoss:
    """What part of a damaged log could not be read.

    bytes_intact : bytes up to the end of the last complete record
    messages_salvaged : messages recovered from the incomplete chunk after that
    """

    reason: str
    bytes_intact: int
    bytes_total: int
    messages_salvaged: int = 0

    @property
    def bytes_damaged(self) -> int:
        return max(self.bytes_total - self.bytes_intact, 0)

    def describe(self, messages_read: int) -> str:
        salvaged = f", {self.messages_salvaged} of them recovered from the incomplete chunk" if self.messages_salvaged else ""
        return (
            f"log {self.reason}: read {messages_read} messages{salvaged}; "
            f"the last {self.bytes_damaged} of {self.bytes_total} bytes are incomplete or damaged and "
            "whatever they held after that point is lost"
        )
