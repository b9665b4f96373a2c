"""What lwcpl needs from a log, independent of its container and encoding."""

from __future__ import annotations

from dataclasses import dataclass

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
