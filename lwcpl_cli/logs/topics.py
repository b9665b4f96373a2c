"""Which topic carries the joint states (and the wrench): chosen by the shape of messages.

A topic is a joint-state topic when its first message has ``name`` (strings) and
``position`` (numbers), whatever its type is called; a wrench topic when its first message
has ``force`` + ``torque`` (directly or inside ``wrench``).
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from typing import Any

from lwcpl_cli.logs.decoders import is_joint_state, type_of, wrench_part
from lwcpl_cli.logs.errors import AmbiguousTopic, EmptyLog, NoJointTopic, NoSuchTopic, WrongTopicType
from lwcpl_cli.logs.model import ChannelInfo
from lwcpl_cli.logs.reader import LogSource

JOINT = "joint_state"
WRENCH = "wrench"


@dataclass
class TopicShape:
    """A channel plus what its first message looks like."""

    channel: ChannelInfo
    shape: str = ""  # JOINT, WRENCH or ""
    first: Any = None
    error: str = ""


def topic_shapes(source: LogSource) -> list[TopicShape]:
    """Every topic with the shape of its first message (topics without messages: no shape)."""
    return [_shape_of(source, c) for c in source.channels()]


def _shape_of(source: LogSource, c: ChannelInfo) -> TopicShape:
    if c.count == 0:
        return TopicShape(c)
    try:
        with contextlib.closing(source.iter_messages([c.topic])) as it:
            first = next(it, None)
    except Exception as exc:  # an undecodable topic is reported, not fatal, unless it is chosen
        return TopicShape(c, error=f"{type(exc).__name__}: {exc}")
    if first is None:
        return TopicShape(c)
    shape = JOINT if is_joint_state(first.msg) else WRENCH if wrench_part(first.msg) is not None else ""
    return TopicShape(c, shape, first.msg)


def _listing(shapes: list[TopicShape]) -> str:
    return ", ".join(f"{s.channel.topic} ({s.channel.type or '?'}, {s.channel.count})" for s in shapes) or "none"


def choose_topic(source: LogSource, shapes: list[TopicShape], shape: str, wanted: str | None, param: str) -> str | None:
    """The topic of ``shape``: ``wanted`` after checking it, else the only candidate.

    ``param`` is the name of the caller's parameter that gives ``wanted`` (``joint_topic``,
    ``wrench_topic``), for the messages. Raises NoJointTopic (joint states only; wrenches are
    optional), NoSuchTopic, AmbiguousTopic, WrongTopicType, EmptyLog.
    """
    label = "JointState" if shape == JOINT else "WrenchStamped"
    cands = [s for s in shapes if s.shape == shape]
    if wanted is not None:
        return _check_wanted(source, shapes, cands, wanted, label, param)
    if len(cands) > 1:
        raise AmbiguousTopic(
            f"several {label}-shaped topics in {source.path}: {_listing(cands)}; choose one with {param}"
            + (" (repeat it to merge joints split over several topics)" if shape == JOINT else ""), path=str(source.path),
            params=(param,),
        )
    if cands:
        return cands[0].channel.topic
    if shape == JOINT:
        _no_joint_topic(source, shapes)
    return None


def _no_joint_topic(source: LogSource, shapes: list[TopicShape]) -> None:
    loss = source.loss
    lost = f"; {loss.describe(sum(s.channel.count for s in shapes))}" if loss else ""
    if not any(s.channel.count for s in shapes):
        raise EmptyLog(f"{source.path} holds no messages ({source.container}){lost}", path=str(source.path))
    raise NoJointTopic(
        f"no sensor_msgs/JointState-shaped topic (name + position) in {source.path}; topics are: {_listing(shapes)}{lost}",
        path=str(source.path),
    )


def _check_wanted(source: LogSource, shapes: list[TopicShape], cands: list[TopicShape], wanted: str, label: str, param: str) -> str:
    match = next((s for s in shapes if s.channel.topic == wanted), None)
    named = (param,)
    if match is None:
        raise NoSuchTopic(f"{param} {wanted}: no such topic in {source.path}; topics are: {_listing(shapes)}", topic=wanted, params=named)
    if match.channel.count == 0:
        raise EmptyLog(f"{param} {wanted}: the topic has no messages in {source.path}", path=str(source.path), params=named)
    if match.error:
        raise WrongTopicType(f"{param} {wanted}: messages cannot be decoded ({match.error})", topic=wanted, params=named)
    if match.shape != (JOINT if label == "JointState" else "wrench"):
        got = match.channel.type or type_of(match.first)
        raise WrongTopicType(
            f"{param} {wanted} carries {got}, expected {label}-shaped messages; {label} topics here: {_listing(cands)}",
            topic=wanted, params=named,
        )
    return wanted
