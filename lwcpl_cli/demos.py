"""The domain types every layer shares: a circle, a demonstration, a dataset of them, the
ground truth of synthetic demonstrations, and a recorded simulation run.

Pure data (numpy only): ingest, the estimators and the simulator build and read these; the
artifact layer (:mod:`lwcpl_cli.artifacts.dataset`) only writes and reads them as HDF5.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import make_interp_spline

from lwcpl_cli.errors import ArtifactError, UsageError

#: per-sample arrays of a :class:`DemoTruth`; the first three (and t) are what a truth file stores
TRUTH_PER_SAMPLE = ("q", "u", "pi", "ns", "ts", "N", "A", "b")
TRUTH_STORED = ("q", "pi", "b")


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


@dataclass
class StoredDemoTruth:
    """What a truth file holds of one demonstration: what cannot be recomputed.

    t : shape (K,), seconds from the log's first joint state
    q, pi : shape (K, n), the true state (rad) and unconstrained policy (rad/s)
    b : shape (K, 3), the task policy actually followed
    surface_normal, surface_point, circle_centre : shape (3,), world frame, m
    in_contact : shape (K,) bool, or None (protocol mode: always on the task)

    :func:`lwcpl_cli.synth.truth.derive_truth` computes the rest (a :class:`DemoTruth`).
    """

    t: NDArray[np.float64]
    q: NDArray[np.float64]
    pi: NDArray[np.float64]
    b: NDArray[np.float64]
    surface_normal: NDArray[np.float64]
    surface_point: NDArray[np.float64]
    circle_centre: NDArray[np.float64]
    circle_radius: float
    in_contact: NDArray[np.bool_] | None = None
    roll: float = 0.0
    pitch: float = 0.0
    log: str = ""

    @property
    def n_samples(self) -> int:
        return int(self.t.shape[0])


@dataclass(kw_only=True)
class DemoTruth(StoredDemoTruth):
    """Ground truth of one demonstration: the stored arrays and those derived from them.

    u, ns, ts : shape (K, n), rad/s; u = ts + ns, ns = N pi, ts = A⁺ b
    N : shape (K, n, n); A : shape (K, 3, n)
    """

    u: NDArray[np.float64]
    ns: NDArray[np.float64]
    ts: NDArray[np.float64]
    N: NDArray[np.float64]
    A: NDArray[np.float64]

    def at(self, t: NDArray[np.float64]) -> dict[str, NDArray[np.float64]]:
        """Per-sample arrays linearly interpolated at times ``t`` (shape (M,), seconds).

        ``N`` is interpolated element-wise and so is only close to a projector between
        samples; callers that need exact projectors should use sample times.
        """
        t = np.asarray(t, dtype=float)
        return {key: _interp(self.t, getattr(self, key), t) for key in TRUTH_PER_SAMPLE}


def _no_truth(demos: dict[str, Any], name: str) -> ArtifactError:
    return ArtifactError(f"no ground truth for demonstration {name!r}; the truth file has {', '.join(demos) or 'none'}")


@dataclass
class StoredTruth:
    """A truth file as read (:func:`lwcpl_cli.artifacts.truth.read_truth`), keyed by demo name;
    ``source`` is the file, for messages."""

    demos: dict[str, StoredDemoTruth]
    robot: dict[str, Any]
    mode: str = "protocol"
    policy: dict[str, Any] = field(default_factory=dict)
    attrs: dict[str, Any] = field(default_factory=dict)
    source: str = ""


@dataclass
class Truth:
    """Ground truth of every demonstration of one synthetic run, keyed by demo name."""

    demos: dict[str, DemoTruth]
    robot: dict[str, Any]
    mode: str = "protocol"
    policy: dict[str, Any] = field(default_factory=dict)
    attrs: dict[str, Any] = field(default_factory=dict)

    def demo(self, name: str) -> DemoTruth:
        try:
            return self.demos[name]
        except KeyError:
            raise _no_truth(self.demos, name) from None


def _interp(t0: NDArray[np.float64], values: NDArray[np.float64], t: NDArray[np.float64]) -> NDArray[np.float64]:
    """``values`` (K, ...) at times ``t`` (M,), linear between the times ``t0`` (K,), held beyond its ends."""
    return np.asarray(make_interp_spline(t0, values, k=1, axis=0)(np.clip(t, t0[0], t0[-1])))


@dataclass
class SimulationRecord:
    """A closed-loop run as recorded: ``run`` maps the names of
    :data:`lwcpl_cli.artifacts.simulation.RUN_DATASETS` to arrays (K rows).

    ``surface``, ``controller`` and ``metrics`` are plain dicts (JSON in the file); ``robot``
    holds the attributes of ``Robot.describe()``.
    """

    run: dict[str, NDArray[Any]]
    robot: dict[str, Any]
    surface: dict[str, Any]
    controller: dict[str, Any]
    metrics: dict[str, Any]
    circle_centre: NDArray[np.float64]
    circle_radius: float
    first_contact: int
    dt: float
    policy: str = ""
    attrs: dict[str, Any] = field(default_factory=dict)

    @property
    def n_steps(self) -> int:
        return int(self.run["t"].shape[0])
