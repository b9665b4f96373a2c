"""Does the robot move? A robot at rest gives encoder noise, not a demonstration.

The test is the largest joint range over the 0.5–99.5th percentiles (robust to a few
glitches): below ``REST_RANGE_RAD`` (1e-3 rad) the robot does not move. Encoder noise of
≈1e-5 rad spans ≈5e-5 rad; a 5 cm wiping circle moves the joints by ≈0.1 rad.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from lwcpl_cli.ingest.errors import RobotAtRest

F64 = NDArray[np.float64]
REST_RANGE_RAD = 1e-3  # joints spanning less than this (worst joint) do not move


def motion_figures(q: F64, u: F64) -> tuple[float, float]:
    """(largest joint range over the 0.5–99.5th percentiles, rad; RMS ‖u‖, rad/s) of q, u (K, n)."""
    lo, hi = np.percentile(q, [0.5, 99.5], axis=0)
    return float(np.max(hi - lo)), float(np.sqrt(np.mean(np.sum(u * u, axis=1))))


def moves(q: F64, u: F64) -> bool:
    return motion_figures(q, u)[0] >= REST_RANGE_RAD


def check_moves(joint_range: float, rms_u: float, where: str = "") -> None:
    """Raise RobotAtRest when no joint moves beyond ``REST_RANGE_RAD``."""
    if joint_range >= REST_RANGE_RAD:
        return
    raise RobotAtRest(
        f"the robot does not move{where}: the joints span at most {joint_range:.2g} rad (worst joint, 0.5–99.5th percentile; "
        f"at least {REST_RANGE_RAD:g} rad needed) and RMS |u| is {rms_u:.2g} rad/s: encoder noise, not a demonstration; "
        "record the robot while it wipes, or choose the moving part with --start/--end"
    )
