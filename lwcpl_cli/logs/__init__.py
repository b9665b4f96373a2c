"""Reading and writing robot logs (MCAP, ROS 1 bags, ROS 2 bags).

:func:`open_log` opens any of them as a :class:`LogSource`; :func:`read_joint_log` reads the
joint states (and wrenches) into a :class:`JointLog`; :func:`write_log` writes one back.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from lwcpl_cli._lazy import lazy_exports

_EXPORTS = {
    "open_log": ".reader", "LogSource": ".reader",
    "summarize": ".summary", "LogSummary": ".summary", "TopicSummary": ".summary",
    "read_joint_log": ".joint_log",
    "JointLog": ".model",
    "write_log": ".writers",
    "LogNotFound": ".errors", "NotALog": ".errors", "UnsupportedEncoding": ".errors", "UndecodableMessages": ".errors", "EmptyLog": ".errors", "NoJointTopic": ".errors", "AmbiguousTopic": ".errors", "WrongTopicType": ".errors", "JointMismatch": ".errors", "BadSamples": ".errors", "TimeWentBackwards": ".errors", "DataLossError": ".errors",
}

__all__ = list(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

if TYPE_CHECKING:
    from lwcpl_cli.logs.errors import AmbiguousTopic, BadSamples, DataLossError, EmptyLog, JointMismatch, LogNotFound, NoJointTopic, NotALog, TimeWentBackwards, UndecodableMessages, UnsupportedEncoding, WrongTopicType
    from lwcpl_cli.logs.joint_log import read_joint_log
    from lwcpl_cli.logs.model import JointLog
    from lwcpl_cli.logs.reader import LogSource, open_log
    from lwcpl_cli.logs.summary import LogSummary, TopicSummary, summarize
    from lwcpl_cli.logs.writers import write_log
