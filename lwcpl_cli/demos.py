"""The domain types every layer shares: a circle, a demonstration, a dataset of them.

Pure data (numpy only): ingest, the estimators and the simulator build and read these; the
artifact layer (:mod:`lwcpl_cli.artifacts.dataset`) only writes and reads them as HDF5.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from lwcpl_cli.errors import UsageError


class UnknownDemo(UsageError, KeyError):
    """A demonstration name that the dataset does not hold (a KeyError for dict-like callers)."""


@dataclass
class Circle:
    """A circle fitted to a path: centre (3,) m, radius m, unit plane normal (3,), RMS
    residual m, laps. Ingest fits one per demonstration, the simulator one per run (its centre,
    radius and normal are NaN where the path made none)."""

    centre: NDArray[np.float64]
    radius: float
    normal: NDArray[np.float64]
    rms: float = 0.0
    laps: float = 0.0


@dataclass
class Demo:
    """One demonstration: t (K,), q (K, n), u (K, n), optional wrench (K, 6)."""

    name: str
    t: NDArray[np.float64]
    q: NDArray[np.float64]
    u: NDArray[np.float64]
    wrench: NDArray[np.float64] | None = None
    circle: Circle | None = None
    source: str = ""
    source_sha256: str = ""
    rate_hz: float = 0.0
    crop_start: float = 0.0
    crop_end: float = 0.0
    segment: NDArray[np.int32] | None = None  # (K,) contact segment of each sample (gaps lie between)
    gaps: list[tuple[float, float]] = field(default_factory=list)  # recording gaps of the log, s
    velocity_source: str = ""  # "log" or "positions" (ingest), "" when not recorded
    velocity_agreement: float | None = None  # ‖u_log − q̇‖ / ‖q̇‖ when the log had velocities
    data_loss: dict[str, Any] | None = None  # what the source log lost (ingest's loss record)

    @property
    def n_samples(self) -> int:
        return int(self.q.shape[0])


@dataclass
class Dataset:
    """Demonstrations of one robot; ``robot`` holds the attributes of ``Robot.describe()``."""

    demos: list[Demo]
    robot: dict[str, Any]
    attrs: dict[str, Any] = field(default_factory=dict)

    @property
    def joint_names(self) -> list[str]:
        return list(self.robot["joint_names"])

    def demo(self, name: str) -> Demo:
        for d in self.demos:
            if d.name == name:
                return d
        raise UnknownDemo(f"no demonstration {name!r}; the dataset has {', '.join(d.name for d in self.demos) or 'none'}")


def describe_loss(d: Demo) -> str:
    """'demo X comes from a damaged log (...)' or '' for an intact one: for errors about it."""
    if not d.data_loss:
        return ""
    return f"demo {d.name!r} comes from a damaged log ({d.data_loss.get('message', 'data lost')})"
