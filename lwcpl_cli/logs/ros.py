"""ROS message types lwcpl writes, and a vectorised serialiser for fixed-layout messages.

Serialisation itself is rosbags' (``serialize_cdr`` / ``serialize_ros1``). Every message of
one JointState stream has the same joint names, so every message has the same byte layout;
we serialise one template with sentinel values, find where the stamp and the numbers sit,
and fill a ``(K, L)`` byte matrix with numpy instead of serialising K messages in Python.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

JOINT_STATE = "sensor_msgs/msg/JointState"
WRENCH_STAMPED = "geometry_msgs/msg/WrenchStamped"
RosVersion = Literal[1, 2]

# sentinels: unlikely byte patterns, each unique inside one template
_SEC, _NSEC, _SEQ = 0x1A2B3C4D, 0x2B3C4D5E, 0x3C4D5E6F


@cache
def typestore(ros_version: RosVersion) -> Typestore:
    return get_typestore(Stores.ROS1_NOETIC if ros_version == 1 else Stores.ROS2_HUMBLE)


def msgdef(typename: str, ros_version: RosVersion) -> tuple[str, str]:
    """(concatenated message definition, md5sum) as written into bags and MCAP schemas."""
    return typestore(ros_version).generate_msgdef(typename, ros_version=ros_version)


def _header(ros_version: RosVersion, frame_id: str) -> Any:
    types = typestore(ros_version).types
    stamp = types["builtin_interfaces/msg/Time"](sec=_SEC, nanosec=_NSEC)
    if ros_version == 1:
        return types["std_msgs/msg/Header"](seq=_SEQ, stamp=stamp, frame_id=frame_id)
    return types["std_msgs/msg/Header"](stamp=stamp, frame_id=frame_id)


def _serialize(msg: Any, typename: str, ros_version: RosVersion) -> bytes:
    store = typestore(ros_version)
    data = store.serialize_ros1(msg, typename) if ros_version == 1 else store.serialize_cdr(msg, typename)
    return bytes(data)


@dataclass(frozen=True)
class Template:
    """Byte layout of one message: the template and where each variable field starts."""

    data: bytes
    sec: int
    nsec: int
    seq: int | None
    values: tuple[int, ...]  # byte offset of each float64 block, in the order given

    def fill(self, stamp_ns: NDArray[np.int64], blocks: list[NDArray[np.float64]]) -> NDArray[np.uint8]:
        """Messages as rows of a ``(K, L)`` byte matrix.

        stamp_ns : shape (K,), header stamps in ns
        blocks   : one array of shape (K, m_i) per float64 block, same order as ``values``
        """
        k = stamp_ns.shape[0]
        out = np.tile(np.frombuffer(self.data, dtype=np.uint8), (k, 1))
        if k == 0:
            return out
        sec, nsec = np.divmod(stamp_ns.astype(np.int64), 1_000_000_000)
        _put(out, self.sec, sec.astype("<i4"))
        _put(out, self.nsec, nsec.astype("<u4"))
        if self.seq is not None:
            _put(out, self.seq, np.arange(k, dtype="<u4"))
        for offset, block in zip(self.values, blocks, strict=True):
            _put(out, offset, np.ascontiguousarray(block, dtype="<f8"))
        return out


def _put(out: NDArray[np.uint8], offset: int, values: NDArray[Any]) -> None:
    raw = values.reshape(values.shape[0], -1).view(np.uint8)
    out[:, offset : offset + raw.shape[1]] = raw


def _find(data: bytes, pattern: bytes) -> int:
    at = data.find(pattern)
    if at < 0 or data.find(pattern, at + 1) >= 0:
        raise RuntimeError("template sentinel not unique")  # a bug in this module, never user input
    return at


def _sentinels(n: int, base: float) -> NDArray[np.float64]:
    return base + np.arange(n, dtype=np.float64) * 1e-9 + 0.123456789


def _template(msg: Any, typename: str, ros_version: RosVersion, blocks: list[NDArray[np.float64]]) -> Template:
    data = _serialize(msg, typename, ros_version)
    seq = _find(data, _SEQ.to_bytes(4, "little")) if ros_version == 1 else None
    values = tuple(_find(data, b.astype("<f8").tobytes()) for b in blocks if b.size)
    return Template(data, _find(data, _SEC.to_bytes(4, "little")), _find(data, _NSEC.to_bytes(4, "little")), seq, values)


def joint_state_template(names: tuple[str, ...], ros_version: RosVersion, with_velocity: bool) -> Template:
    """Template of a JointState with ``names`` (effort always empty)."""
    n = len(names)
    pos = _sentinels(n, 987654.0)
    vel = _sentinels(n, 876543.0) if with_velocity else np.zeros(0)
    msg = typestore(ros_version).types[JOINT_STATE](
        header=_header(ros_version, ""), name=list(names), position=pos, velocity=vel, effort=np.zeros(0)
    )
    return _template(msg, JOINT_STATE, ros_version, [pos, vel])


def wrench_template(frame_id: str, ros_version: RosVersion) -> Template:
    """Template of a WrenchStamped; its one float64 block is [fx fy fz tx ty tz]."""
    types = typestore(ros_version).types
    six = _sentinels(6, 765432.0)
    vec = types["geometry_msgs/msg/Vector3"]
    wrench = types["geometry_msgs/msg/Wrench"](force=vec(*six[:3]), torque=vec(*six[3:]))
    msg = types[WRENCH_STAMPED](header=_header(ros_version, frame_id), wrench=wrench)
    return _template(msg, WRENCH_STAMPED, ros_version, [six])
