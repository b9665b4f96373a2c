"""Write a :class:`JointLog` as a robot log, in every container and encoding lwcpl reads.

Formats (``write_log(..., format=...)``):

================ ======================================================================
mcap-ros2        MCAP, profile ros2, ``cdr`` messages, ``ros2msg`` schemas (default)
mcap-ros1        MCAP, profile ros1, ``ros1`` messages, ``ros1msg`` schemas
mcap-json        MCAP, ``json`` messages, ``jsonschema`` schemas named like the ROS types
mcap-protobuf    MCAP, ``protobuf`` messages (lwcpl.JointState / lwcpl.WrenchStamped)
bag              ROS 1 bag (compression none / bz2 / lz4; "zstd" falls back to lz4)
rosbag2-db3      ROS 2 bag directory, sqlite3 storage (uncompressed)
rosbag2-mcap     ROS 2 bag directory, MCAP storage (uncompressed)
================ ======================================================================

Topics: ``log.joint_topic`` (sensor_msgs/msg/JointState) and, when ``log.wrench`` is not
None, ``log.wrench_topic`` (geometry_msgs/msg/WrenchStamped, frame ``log.wrench_frame``,
at ``log.wrench_t_ns`` or, when that is None, at the joint times). Wrench convention: the
wrench the tool exerts on the surface, about the tool point, in tool axes; f_z > 0 pressing.
Log time is ``t_ns``; the header stamp is ``header_ns`` (or ``t_ns``). Messages of all
topics are written in log-time order. The output appears atomically (written beside the
target, then renamed) and an existing one is replaced only with ``force``.
:func:`write_logs` writes several JointLogs into one file, each on its own joint topic (a
robot whose joints are split over several publishers).

:func:`write_ros2_mcap` writes any ready ROS 2 streams (the simulation and demonstration
scenes of :mod:`lwcpl_cli.sim.scene`), whose per-sample messages :class:`Layout` fills with
numpy.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from lwcpl_cli.errors import OutputExists, UsageError
from lwcpl_cli.logs import protobuf as pb
from lwcpl_cli.logs import ros
from lwcpl_cli.logs.model import JointLog
from lwcpl_cli.outputs import atomic_path, check_output

PathLike = str | os.PathLike[str]
MCAP_COMPRESSION = ("zstd", "lz4", "none")
BAG_COMPRESSION = ("lz4", "bz2", "none")


@dataclass
class Stream:
    """One topic ready to write: payloads as rows of bytes, in the stream's own order."""

    topic: str
    typename: str  # ROS type name, or the protobuf full name
    log_ns: NDArray[np.int64]
    payloads: Sequence[bytes] | NDArray[np.uint8]


def write_log(path: PathLike, log: JointLog, *, format: str = "mcap-ros2", compression: str = "zstd", force: bool = False) -> Path:
    """Write ``log`` to ``path`` in ``format``; return the path written.

    Raises OutputExists when ``path`` exists and not ``force``; UsageError for an unknown
    format or compression. Nothing is left at ``path`` when writing fails.
    """
    return write_logs(path, [log], format=format, compression=compression, force=force)


def write_logs(path: PathLike, logs: Sequence[JointLog], *, format: str = "mcap-ros2", compression: str = "zstd", force: bool = False) -> Path:
    """Write several logs into one file, merged in log time: each log's joint states on its own
    ``joint_topic`` (and its wrench, when it has one, on its ``wrench_topic``). As :func:`write_log`."""
    if format not in FORMATS:
        raise UsageError(f"unknown log format {format!r}; expected one of {', '.join(FORMATS)}")
    for log in logs:
        _check_log(log)
    topics = [t for log in logs for t in (log.joint_topic, log.wrench_topic if log.wrench is not None else None) if t]
    if not logs or len(set(topics)) != len(topics):
        raise UsageError(f"write_logs needs one or more logs on distinct topics, got {topics}")
    out = Path(path)
    if (out.exists() or out.is_symlink()) and not force:
        raise OutputExists(f"output exists: {out}; pass --force to overwrite it", path=str(out))
    if not out.parent.is_dir():
        raise UsageError(f"output folder does not exist: {out.parent}")
    streams, container = FORMATS[format]
    with atomic_path(out, force) as tmp:
        container(tmp, [st for log in logs for st in streams(log)], compression)
    return out


def _check_log(log: JointLog) -> None:
    k = len(log.t_ns)
    shape = np.shape(log.position)
    if shape != (k, len(log.joint_names)):
        raise UsageError(f"JointLog position has shape {shape}, expected ({k}, {len(log.joint_names)}) for {k} times and {len(log.joint_names)} names")
    for key in ("velocity", "header_ns"):
        value = getattr(log, key)
        if value is not None and np.shape(value)[0] != k:
            raise UsageError(f"JointLog {key} has {np.shape(value)[0]} rows, expected {k}")
    if log.wrench is not None and np.shape(log.wrench) != (len(_wrench_ns(log)), 6):
        raise UsageError(f"JointLog wrench has shape {np.shape(log.wrench)}, expected ({len(_wrench_ns(log))}, 6)")


def _wrench_ns(log: JointLog) -> NDArray[np.int64]:
    """Wrench times: ``wrench_t_ns``, or the joint times when None."""
    return np.asarray(log.wrench_t_ns if log.wrench_t_ns is not None else log.t_ns, dtype=np.int64)


# ---------------------------------------------------------------- payloads per encoding


def _header_ns(log: JointLog) -> NDArray[np.int64]:
    return np.asarray(log.header_ns if log.header_ns is not None else log.t_ns, dtype=np.int64)


def _ros_streams(log: JointLog, ros_version: ros.RosVersion) -> list[Stream]:
    vel = log.velocity is not None
    tpl = ros.joint_state_template(tuple(log.joint_names), ros_version, vel)
    blocks = [log.position] + ([log.velocity] if log.velocity is not None else [])
    streams = [Stream(log.joint_topic, ros.JOINT_STATE, np.asarray(log.t_ns), tpl.fill(_header_ns(log), blocks))]
    if log.wrench is not None:
        wt = _wrench_ns(log)
        wtpl = ros.wrench_template(log.wrench_frame, ros_version)
        streams.append(Stream(log.wrench_topic, ros.WRENCH_STAMPED, wt, wtpl.fill(wt, [log.wrench])))
    return streams


def _stamp_dict(ns: int) -> dict[str, int]:
    sec, nsec = divmod(int(ns), 1_000_000_000)
    return {"sec": sec, "nanosec": nsec}


def _json_streams(log: JointLog) -> list[Stream]:
    names = list(log.joint_names)
    vel = log.velocity
    rows = [
        json.dumps(
            {
                "header": {"stamp": _stamp_dict(h), "frame_id": ""},
                "name": names,
                "position": log.position[i].tolist(),
                "velocity": vel[i].tolist() if vel is not None else [],
                "effort": [],
            }
        ).encode()
        for i, h in enumerate(_header_ns(log))
    ]
    streams = [Stream(log.joint_topic, ros.JOINT_STATE, np.asarray(log.t_ns), rows)]
    if log.wrench is not None:
        streams.append(Stream(log.wrench_topic, ros.WRENCH_STAMPED, _wrench_ns(log), _json_wrenches(log)))
    return streams


def _json_wrenches(log: JointLog) -> list[bytes]:
    if log.wrench is None:  # checked by the caller
        raise RuntimeError("_json_wrenches needs a log with a wrench")
    out = []
    for t, w in zip(_wrench_ns(log).tolist(), np.asarray(log.wrench).tolist(), strict=True):
        msg = {
            "header": {"stamp": _stamp_dict(t), "frame_id": log.wrench_frame},
            "wrench": {"force": dict(zip("xyz", w[:3], strict=True)), "torque": dict(zip("xyz", w[3:], strict=True))},
        }
        out.append(json.dumps(msg).encode())
    return out


def _pb_streams(log: JointLog) -> list[Stream]:
    cls = pb.message_classes()
    names, vel = list(log.joint_names), log.velocity
    rows = []
    for i, h in enumerate(_header_ns(log)):
        m = cls[pb.JOINT_STATE](name=names, position=log.position[i].tolist(), velocity=vel[i].tolist() if vel is not None else [])
        m.timestamp.FromNanoseconds(int(h))
        rows.append(m.SerializeToString())
    streams = [Stream(log.joint_topic, pb.JOINT_STATE, np.asarray(log.t_ns), rows)]
    if log.wrench is not None:
        vec = cls[f"{pb.PACKAGE}.Vector3"]
        wrows = []
        for t, w in zip(_wrench_ns(log).tolist(), np.asarray(log.wrench).tolist(), strict=True):
            m = cls[pb.WRENCH_STAMPED](frame_id=log.wrench_frame, force=vec(x=w[0], y=w[1], z=w[2]), torque=vec(x=w[3], y=w[4], z=w[5]))
            m.timestamp.FromNanoseconds(int(t))
            wrows.append(m.SerializeToString())
        streams.append(Stream(log.wrench_topic, pb.WRENCH_STAMPED, _wrench_ns(log), wrows))
    return streams


# ---------------------------------------------------------------- schemas

_JSON_SCHEMAS: dict[str, dict[str, Any]] = {
    ros.JOINT_STATE: {
        "type": "object",
        "properties": {
            "header": {"type": "object"},
            "name": {"type": "array", "items": {"type": "string"}},
            "position": {"type": "array", "items": {"type": "number"}},
            "velocity": {"type": "array", "items": {"type": "number"}},
            "effort": {"type": "array", "items": {"type": "number"}},
        },
    },
    ros.WRENCH_STAMPED: {"type": "object", "properties": {"header": {"type": "object"}, "wrench": {"type": "object"}}},
}


def _schema_data(encoding: str, typename: str) -> tuple[str, bytes]:
    """(schema encoding, schema bytes) for an MCAP schema record."""
    if encoding == "cdr":
        return "ros2msg", ros.msgdef(typename, 2)[0].encode()
    if encoding == "ros1":
        return "ros1msg", ros.msgdef(typename, 1)[0].encode()
    if encoding == "json":
        return "jsonschema", json.dumps(_JSON_SCHEMAS[typename]).encode()
    from mcap_protobuf.schema import build_file_descriptor_set

    return "protobuf", build_file_descriptor_set(pb.message_classes()[typename]).SerializeToString()


# ---------------------------------------------------------------- containers


def _merged(streams: list[Stream]) -> Iterator[tuple[int, int, int]]:
    """(stream index, row, log time) over all streams in log-time order (stable)."""
    which = np.concatenate([np.full(len(s.log_ns), i) for i, s in enumerate(streams)])
    rows = np.concatenate([np.arange(len(s.log_ns)) for s in streams])
    times = np.concatenate([np.asarray(s.log_ns, dtype=np.int64) for s in streams])
    order = np.argsort(times, kind="stable")
    return zip(which[order].tolist(), rows[order].tolist(), times[order].tolist(), strict=True)


def _payload(s: Stream, row: int) -> bytes:
    p = s.payloads[row]
    return p.tobytes() if isinstance(p, np.ndarray) else p


def _write_mcap(
    path: Path, streams: list[Stream], encoding: str, profile: str, compression: str,
    metadata: dict[str, dict[str, str]] | None = None,
) -> None:
    from mcap.writer import CompressionType, Writer

    if compression not in MCAP_COMPRESSION:
        raise UsageError(f"unknown MCAP compression {compression!r}; expected one of {', '.join(MCAP_COMPRESSION)}")
    with open(path, "wb") as fh:
        w = Writer(fh, compression=CompressionType[compression.upper()])
        w.start(profile=profile, library="lwcpl")
        channels, schemas = [], {}
        for s in streams:
            if s.typename not in schemas:  # one schema record per type, shared by its topics
                sch_enc, sch_data = _schema_data(encoding, s.typename)
                name = s.typename.replace("/msg/", "/") if encoding == "ros1" else s.typename  # ROS 1 names
                schemas[s.typename] = w.register_schema(name=name, encoding=sch_enc, data=sch_data)
            channels.append(w.register_channel(topic=s.topic, message_encoding=encoding, schema_id=schemas[s.typename]))
        seq = [0] * len(streams)
        for i, row, t in _merged(streams):
            w.add_message(channel_id=channels[i], log_time=t, publish_time=t, sequence=seq[i], data=_payload(streams[i], row))
            seq[i] += 1
        for name, record in (metadata or {}).items():
            w.add_metadata(name, record)
        w.finish()


def write_ros2_mcap(
    path: PathLike,
    streams: list[Stream],
    *,
    force: bool = False,
    compression: str = "zstd",
    metadata: dict[str, dict[str, str]] | None = None,
) -> Path:
    """Write ready ROS 2 CDR ``streams`` (see :class:`Layout`) as one MCAP, merged in log time.

    Messages of equal log time keep the order of ``streams``. ``metadata`` maps record
    names to string dictionaries (MCAP metadata records). The file appears atomically; an
    existing one is replaced only with ``force`` (OutputExists otherwise).
    """
    out = check_output(path, force)
    with atomic_path(out, force) as tmp:
        _write_mcap(tmp, streams, "cdr", "ros2", compression, metadata)
    return out


# ---------------------------------------------------------------- fixed-layout ROS 2 messages

STAMP_SEC, STAMP_NSEC = 0x5A6B7C0D, 0x6B7C0D1E  # the sentinel stamp of every header in a layout


def sentinels(n: int, block: int) -> NDArray[np.float64]:
    """``n`` float64 values unique to ``block`` (< 1000), to mark where a block sits in a layout."""
    return 500_000.0 + 1000.0 * block + np.arange(n, dtype=np.float64) + 0.123456789


def ros2_stamp() -> Any:
    """The sentinel ``builtin_interfaces/msg/Time`` to put into every header of a layout message."""
    return ros.typestore(2).types["builtin_interfaces/msg/Time"](sec=STAMP_SEC, nanosec=STAMP_NSEC)


def serialize_ros2(msg: Any, typename: str) -> bytes:
    """One rosbags message object as ROS 2 CDR bytes."""
    return bytes(ros.typestore(2).serialize_cdr(msg, typename))


@dataclass(frozen=True)
class Layout:
    """The byte layout of a ROS 2 message whose size is the same in every message of a stream.

    Build it from one message holding :func:`ros2_stamp` in every header and the
    :func:`sentinels` of each float64 block (:func:`ros2_layout`); :meth:`fill` then writes K
    messages as a (K, L) byte matrix with numpy, as :mod:`lwcpl_cli.logs.ros` does for
    JointState, but with any number of headers (a TFMessage has one per transform).
    """

    data: bytes
    stamps: tuple[int, ...]  # byte offset of each header stamp (int32 sec, uint32 nanosec)
    blocks: tuple[int, ...]  # byte offset of each float64 block

    def fill(self, stamp_ns: NDArray[np.int64], blocks: Sequence[NDArray[np.float64]]) -> NDArray[np.uint8]:
        """stamp_ns (K,) ns for every header; blocks: one (K, m_i) array per float64 block."""
        k = int(np.shape(stamp_ns)[0])
        out = np.tile(np.frombuffer(self.data, dtype=np.uint8), (k, 1))
        sec, nsec = np.divmod(np.asarray(stamp_ns, dtype=np.int64), 1_000_000_000)
        stamp = np.empty((k, 2), dtype="<u4")
        stamp[:, 0], stamp[:, 1] = sec, nsec
        raw = stamp.view(np.uint8).reshape(k, 8)
        for offset in self.stamps:
            out[:, offset : offset + 8] = raw
        for offset, block in zip(self.blocks, blocks, strict=True):
            b = np.ascontiguousarray(np.asarray(block, dtype="<f8").reshape(k, -1)).view(np.uint8)
            out[:, offset : offset + b.shape[1]] = b
        return out


def ros2_layout(msg: Any, typename: str, blocks: Sequence[NDArray[np.float64]]) -> Layout:
    """The layout of ``msg`` (built with :func:`ros2_stamp` and the sentinel ``blocks``)."""
    data = serialize_ros2(msg, typename)
    pattern = STAMP_SEC.to_bytes(4, "little") + STAMP_NSEC.to_bytes(4, "little")
    stamps, at = [], data.find(pattern)
    while at >= 0:
        stamps.append(at)
        at = data.find(pattern, at + 8)
    offsets = []
    for b in blocks:
        key = np.asarray(b, dtype="<f8").tobytes()
        at = data.find(key)
        if at < 0 or data.find(key, at + 1) >= 0:
            raise RuntimeError(f"{typename} layout: a float block is not contiguous or not unique")  # a bug, not input
        offsets.append(at)
    return Layout(data, tuple(stamps), tuple(offsets))


def _write_bag(path: Path, streams: list[Stream], compression: str) -> None:
    from rosbags.rosbag1 import Writer

    comp = "lz4" if compression == "zstd" else compression
    if comp not in BAG_COMPRESSION:
        raise UsageError(f"unknown ROS 1 bag compression {compression!r}; expected one of {', '.join(BAG_COMPRESSION)}")
    w = Writer(path)
    if comp != "none":
        w.set_compression(Writer.CompressionFormat[comp.upper()])
    _fill_rosbags(w, streams, ros_version=1)


def _write_rosbag2(path: Path, streams: list[Stream], storage: str) -> None:
    from rosbags.rosbag2 import StoragePlugin, Writer

    w = Writer(path, version=9, storage_plugin=StoragePlugin[storage])
    _fill_rosbags(w, streams, ros_version=2)


def _fill_rosbags(w: Any, streams: list[Stream], ros_version: int) -> None:
    """Write every stream's messages, merged in time, through a rosbags writer (ROS 1 or 2)."""
    w.open()
    try:
        conns = [w.add_connection(s.topic, s.typename, typestore=ros.typestore(ros_version)) for s in streams]
        for i, row, t in _merged(streams):
            w.write(conns[i], t, _payload(streams[i], row))
    finally:
        w.close()


# format -> (the streams of one JointLog, the container writer of a list of streams)
FORMATS: dict[str, tuple[Callable[[JointLog], list[Stream]], Callable[[Path, list[Stream], str], None]]] = {
    "mcap-ros2": (lambda log: _ros_streams(log, 2), lambda p, st, c: _write_mcap(p, st, "cdr", "ros2", c)),
    "mcap-ros1": (lambda log: _ros_streams(log, 1), lambda p, st, c: _write_mcap(p, st, "ros1", "ros1", c)),
    "mcap-json": (_json_streams, lambda p, st, c: _write_mcap(p, st, "json", "", c)),
    "mcap-protobuf": (_pb_streams, lambda p, st, c: _write_mcap(p, st, "protobuf", "", c)),
    "bag": (lambda log: _ros_streams(log, 1), _write_bag),
    "rosbag2-db3": (lambda log: _ros_streams(log, 2), lambda p, st, c: _write_rosbag2(p, st, "SQLITE3")),
    "rosbag2-mcap": (lambda log: _ros_streams(log, 2), lambda p, st, c: _write_rosbag2(p, st, "MCAP")),
}
