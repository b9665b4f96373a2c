"""Errors of the log layer; each one a single line that says what to do next.

==================== ==== ==============================================================
class                code when
==================== ==== ==============================================================
LogNotFound          2    the log path does not exist
NotALog              2    the file is not MCAP, ROS 1 bag or ROS 2 bag
UnsupportedEncoding  2    a channel's message encoding has no decoder
UndecodableMessages  2    a topic's first messages all fail to decode (single failures are counted)
EmptyLog             2    the log (or the chosen topic / time window) holds no messages
NoJointTopic         2    no JointState-shaped topic (the message lists the topics)
AmbiguousTopic       2    several candidate topics and none chosen
WrongTopicType       2    ``--joint-topic`` / ``--wrench-topic`` names a topic of another type
JointMismatch        2    joint names of the log do not cover the robot model's joints
BadSamples           6    too few usable samples after cleaning (NaNs, infs)
TimeWentBackwards    6    time jumps backwards by more than the reorder window (clock reset)
NoSuchTopic          2    ``--joint-topic`` / ``--wrench-topic`` names a topic the log does not have
DataLossError        3    raised by callers after a complete run that lost part of the input (lwcpl_cli.errors)
==================== ==== ==============================================================
"""

from __future__ import annotations

from lwcpl_cli.errors import EXIT_DATA, DataLossError, InputNotFound, LogError, TopicError

__all__ = [
    "AmbiguousTopic", "BadSamples", "DataLossError", "EmptyLog", "JointMismatch", "LogNotFound", "NoJointTopic",
    "NoSuchTopic", "NotALog", "TimeWentBackwards", "UndecodableMessages", "UnsupportedEncoding", "WrongTopicType",
]


class LogNotFound(InputNotFound, LogError):
    """The log path does not exist."""


class NotALog(LogError):
    """The file is not a log lwcpl can read."""


class UnsupportedEncoding(LogError):
    """A channel uses a message encoding with no decoder."""


class UndecodableMessages(LogError):
    """Every one of a topic's first messages fails to decode: the topic, not a message, is broken."""


class EmptyLog(LogError):
    """No messages where some were needed."""


class NoJointTopic(TopicError):
    """No topic carries joint states."""


class NoSuchTopic(TopicError):
    """A topic named by the user (``joint_topic``, ``wrench_topic``) is not in the log."""


class AmbiguousTopic(TopicError):
    """Several topics could be the joint (or wrench) topic."""


class WrongTopicType(TopicError):
    """A topic named by the user carries messages of another type."""


class JointMismatch(LogError):
    """The log's joint names do not match the robot model."""


class BadSamples(LogError):
    """Too few usable samples remain after cleaning."""

    exit_code = EXIT_DATA


class TimeWentBackwards(BadSamples):
    """Time jumps backwards by more than the reorder window (two recordings, a clock reset)."""
