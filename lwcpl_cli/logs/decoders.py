"""Message decoders chosen by a channel's *message encoding*, and shape-based field access.

MCAP decoding goes through decoder-factory plug-ins (``mcap-ros2-support`` for ``cdr``,
``mcap-ros1-support`` for ``ros1``, ``mcap-protobuf-support`` for ``protobuf``, ours for
``json``). The encoding decides, never the schema's name: a schema called
``sensor_msgs/msg/JointState`` whose messages are JSON is decoded as JSON.

Decoded messages differ by library (attribute objects, rosbags dataclasses, dicts,
protobuf messages). The accessors below read them all by *field shape*: a joint state is
anything with ``name`` + ``position``; a wrench anything with ``force`` + ``torque``
(optionally inside ``wrench``); a stamp is ``header.stamp`` or ``timestamp`` with
(sec, nanosec), (secs, nsecs) or (seconds, nanos).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from mcap.decoder import DecoderFactory
from mcap.records import Schema

from lwcpl_cli.logs.errors import UndecodableMessages, UnsupportedEncoding

Decoder = Callable[[bytes], Any]
SUPPORTED_ENCODINGS = ("cdr", "ros1", "json", "protobuf")


class JsonDecoderFactory(DecoderFactory):
    """``json`` messages (any schema encoding: jsonschema, or none)."""

    def decoder_for(self, message_encoding: str, schema: Schema | None) -> Decoder | None:
        return json.loads if message_encoding == "json" else None


def _factories() -> dict[str, DecoderFactory]:
    from mcap_protobuf.decoder import DecoderFactory as ProtobufFactory
    from mcap_ros1.decoder import DecoderFactory as Ros1Factory
    from mcap_ros2.decoder import DecoderFactory as Ros2Factory

    return {"cdr": Ros2Factory(), "ros1": Ros1Factory(), "protobuf": ProtobufFactory(), "json": JsonDecoderFactory()}


class DecoderTable:
    """One decoder per (encoding, schema id), built on first use."""

    def __init__(self) -> None:
        self._factories: dict[str, DecoderFactory] | None = None
        self._cache: dict[tuple[str, int], Decoder] = {}

    def get(self, message_encoding: str, schema: Schema | None) -> Decoder:
        key = (message_encoding, schema.id if schema is not None else 0)
        dec = self._cache.get(key)
        if dec is None:
            dec = self._cache[key] = self._build(message_encoding, schema)
        return dec

    def _build(self, message_encoding: str, schema: Schema | None) -> Decoder:
        if self._factories is None:
            self._factories = _factories()
        factory = self._factories.get(message_encoding)
        if factory is None:
            raise UnsupportedEncoding(
                f"message encoding {message_encoding!r} is not supported; lwcpl decodes {', '.join(SUPPORTED_ENCODINGS)}"
            )
        try:
            dec = factory.decoder_for(message_encoding, schema)
        except Exception as exc:  # schema text the plug-in cannot parse
            name = schema.name if schema else "?"
            raise UnsupportedEncoding(f"cannot build a {message_encoding} decoder for schema {name!r}: {exc}") from exc
        if dec is None:
            raise UnsupportedEncoding(f"no {message_encoding} decoder for schema {schema.name if schema else '(none)'!r}")
        return adapted(dec, schema.name) if schema is not None else dec


@dataclass(frozen=True)
class JointStateView:
    """A message of another type seen as a sensor_msgs/JointState (what ingest reads)."""

    header: Any
    name: Sequence[str]
    position: Sequence[float]
    velocity: Sequence[float]
    effort: Sequence[float]
    __msgtype__: str = "sensor_msgs/msg/JointState"


JOINT_SOURCE_TYPES = ("JointTrajectoryControllerState",)  # read as joint states (besides JointState itself)


def _controller_state(msg: Any) -> JointStateView:
    """control_msgs/JointTrajectoryControllerState: joint_names + the measured point.

    The measured point is ``feedback`` (ROS 2 control_msgs ≥ 3) or ``actual`` (ROS 1, and
    ROS 2 before 3; kept beside ``feedback`` in later versions), whichever has positions.
    """
    names = _or_empty(field(msg, "joint_names"))
    point = None
    for key in ("feedback", "actual"):
        cand = field(msg, key)
        if cand is not None and len(_or_empty(field(cand, "positions"))) > 0:
            point = cand
            break
    if point is None:
        return JointStateView(field(msg, "header"), names, (), (), ())
    return JointStateView(
        field(msg, "header"), names, field(point, "positions"), _or_empty(field(point, "velocities")), _or_empty(field(point, "effort"))
    )


def _or_empty(x: Any) -> Any:
    return () if x is None else x


def joint_source_adapter(typename: str) -> Callable[[Any], Any] | None:
    """A function that turns a decoded message of ``typename`` into a JointState view, or None.

    ``typename`` in any spelling: ``control_msgs/msg/X``, ``control_msgs/X`` or a JSON
    schema's title.
    """
    if typename.rsplit("/", 1)[-1] == "JointTrajectoryControllerState":
        return _controller_state
    return None


def adapted(decoder: Decoder, typename: str) -> Decoder:
    adapt = joint_source_adapter(typename)
    if adapt is None:
        return decoder
    return lambda data: adapt(decoder(data))


class DecodeTally:
    """Per-message decoding failures of one log: counted and skipped, not fatal.

    A topic none of whose first :attr:`LIMIT` messages decodes is broken as a whole (a wrong
    schema, another encoding): that raises :class:`UndecodableMessages` and is not counted as
    data loss. Failures are keyed by the message's place in the file, so reading the log
    several times (topic discovery, then the data) counts each message once.
    """

    LIMIT = 16

    def __init__(self) -> None:
        self.failed: dict[str, set[Any]] = {}
        self.first_error: dict[str, str] = {}
        self.decoded: set[str] = set()

    def failure(self, topic: str, key: Any, exc: BaseException) -> None:
        """Record that the message at ``key`` on ``topic`` did not decode; raise if the topic is broken."""
        keys = self.failed.setdefault(topic, set())
        keys.add(key)
        self.first_error.setdefault(topic, f"{type(exc).__name__}: {exc}"[:200])
        if topic not in self.decoded and len(keys) >= self.LIMIT:
            raise UndecodableMessages(f"the first {len(keys)} messages on {topic} do not decode ({self.first_error[topic]})")

    def check_broken(self, topics: set[str]) -> None:
        """After a complete pass: a topic of ``topics`` none of whose messages decoded is broken."""
        for t in sorted(topics):
            if t not in self.decoded and self.failed.get(t):
                raise UndecodableMessages(f"none of the {len(self.failed[t])} messages on {t} decodes ({self.first_error[t]})")

    def lost(self) -> dict[str, int]:
        """{topic: undecodable messages} for topics that otherwise decode."""
        return {t: len(k) for t, k in self.failed.items() if t in self.decoded and k}

    def error(self) -> str:
        lost = self.lost()
        return next((f"{t}: {self.first_error[t]}" for t in sorted(lost)), "")


# ---------------------------------------------------------------- shape-based access


def field(msg: Any, name: str) -> Any:
    """``msg[name]`` for dicts, ``msg.name`` otherwise; None when absent."""
    if isinstance(msg, dict):
        return msg.get(name)
    return getattr(msg, name, None)


def stamp_ns(msg: Any) -> int | None:
    """Header stamp in ns, or None when the message has none."""
    header = field(msg, "header")
    stamp = field(header, "stamp") if header is not None else field(msg, "timestamp")
    if stamp is None:
        return None
    for sec_key, nsec_key in (("sec", "nanosec"), ("secs", "nsecs"), ("seconds", "nanos"), ("sec", "nsec")):
        sec = field(stamp, sec_key)
        if sec is not None:
            return int(sec) * 1_000_000_000 + int(field(stamp, nsec_key) or 0)
    return None


def is_joint_state(msg: Any) -> bool:
    names, pos = field(msg, "name"), field(msg, "position")
    return _is_seq(names) and _is_seq(pos) and all(isinstance(n, str) for n in names)


def _is_seq(x: Any) -> bool:
    return x is not None and not isinstance(x, (str, bytes, dict)) and hasattr(x, "__len__")


def wrench_part(msg: Any) -> Any:
    """The object holding ``force`` and ``torque`` (the message or its ``wrench``), or None."""
    inner = field(msg, "wrench")
    for cand in (inner, msg):
        if cand is not None and field(cand, "force") is not None and field(cand, "torque") is not None:
            return cand
    return None


def wrench_values(part: Any) -> list[float]:
    """[fx fy fz tx ty tz] of a ``wrench_part``."""
    f, t = field(part, "force"), field(part, "torque")
    return [float(field(v, k) or 0.0) for v in (f, t) for k in "xyz"]


def type_of(msg: Any) -> str:
    """Best-effort type name of a decoded message, for messages."""
    if isinstance(msg, dict):
        return "json object"
    return str(getattr(msg, "__msgtype__", None) or type(msg).__name__)
