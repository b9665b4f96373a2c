"""The ground-truth artifact (``schemas/truth.schema.json``) of synthetic demonstrations.

One group per demonstration, named like the log file stem (so ``ingest`` and ``evaluate
--truth`` match them by name). All arrays are at the true, noise-free state; ``t`` is
seconds from that log's first joint state, so a reader matches samples by interpolating
in ``t`` (:meth:`DemoTruth.at`).

The file stores what cannot be recomputed — t, the true q, the true π and the task policy
b actually followed — and :func:`read_truth` derives the rest exactly as the generator
did: A = ∂e/∂q from the robot's kinematics and the surface normal (eq. 25), N = I − A⁺A,
ts = A⁺b, ns = Nπ, u = ts + ns. That keeps ``sample_logs/`` small (a third of storing
every array) and the derived arrays consistent to rounding.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import h5py
import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import make_interp_spline

from lwcpl_cli.artifacts.hdf5 import PathLike, get_attr, open_artifact, read_robot_attrs, robot_attrs, set_attr, write_demos
from lwcpl_cli.artifacts.hdf5 import provenance as make_provenance
from lwcpl_cli.errors import ArtifactError
from lwcpl_cli.robots import ROBOT_KEYS, Robot

KIND = "truth"
PER_SAMPLE = ("q", "u", "pi", "ns", "ts", "N", "A", "b")
STORED = ("q", "pi", "b")


@dataclass
class DemoTruth:
    """Ground truth of one demonstration.

    t : shape (K,), seconds from the log's first joint state
    q, u, pi, ns, ts : shape (K, n), rad and rad/s; u = ts + ns, ns = N pi, ts = A⁺ b
    N : shape (K, n, n); A : shape (K, 3, n); b : shape (K, 3)
    surface_normal, surface_point, circle_centre : shape (3,), world frame, m
    in_contact : shape (K,) bool, or None (protocol mode: always on the task)
    """

    t: NDArray[np.float64]
    q: NDArray[np.float64]
    u: NDArray[np.float64]
    pi: NDArray[np.float64]
    ns: NDArray[np.float64]
    ts: NDArray[np.float64]
    N: NDArray[np.float64]
    A: NDArray[np.float64]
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

    def at(self, t: NDArray[np.float64]) -> dict[str, NDArray[np.float64]]:
        """Per-sample arrays linearly interpolated at times ``t`` (shape (M,), seconds).

        ``N`` is interpolated element-wise and so is only close to a projector between
        samples; callers that need exact projectors should use sample times.
        """
        t = np.asarray(t, dtype=float)
        return {key: _interp(self.t, getattr(self, key), t) for key in PER_SAMPLE}

    def subset(self, index: NDArray[np.int64] | slice) -> DemoTruth:
        """The same demonstration restricted to samples ``index``."""
        arrays = {key: getattr(self, key)[index] for key in ("t", *PER_SAMPLE)}
        contact = None if self.in_contact is None else self.in_contact[index]
        return replace(self, **arrays, in_contact=contact)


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
            raise ArtifactError(
                f"no ground truth for demonstration {name!r}; the truth file has {', '.join(self.demos) or 'none'}"
            ) from None


def _interp(t0: NDArray[np.float64], values: NDArray[np.float64], t: NDArray[np.float64]) -> NDArray[np.float64]:
    """``values`` (K, ...) at times ``t`` (M,), linear between the times ``t0`` (K,), held beyond its ends."""
    return np.asarray(make_interp_spline(t0, values, k=1, axis=0)(np.clip(t, t0[0], t0[-1])))


def write_truth(path: PathLike, truth: Truth, *, force: bool = False, provenance: dict[str, Any] | None = None) -> None:
    """Write ``truth`` atomically to ``path`` (refuses to overwrite without ``force``)."""
    attrs = {**(provenance or make_provenance()), **robot_attrs(truth.robot)}
    attrs["mode"] = truth.mode
    attrs["policy"] = dict(truth.policy)
    write_demos(path, KIND, truth.demos.items(), _write_demo, force=force, attrs=attrs)


def _write_demo(g: h5py.Group, d: DemoTruth) -> None:
    g.create_dataset("t", data=np.asarray(d.t, dtype=np.float64), compression="gzip", compression_opts=9, shuffle=True)
    for key in STORED:
        data = np.asarray(getattr(d, key), dtype=np.float64)
        g.create_dataset(key, data=data, compression="gzip", compression_opts=9, shuffle=True)
    if d.in_contact is not None:
        g.create_dataset("in_contact", data=np.asarray(d.in_contact, dtype=bool))
    for key in ("surface_normal", "surface_point", "circle_centre"):
        set_attr(g, key, [float(v) for v in getattr(d, key)])
    g.attrs["circle_radius"] = float(d.circle_radius)
    g.attrs["roll"] = float(d.roll)
    g.attrs["pitch"] = float(d.pitch)
    g.attrs["log"] = d.log


def read_truth(path: PathLike) -> Truth:
    """Read and validate a truth artifact; a wrong or old file raises :class:`ArtifactError`.

    Loads the robot the truth was made for (to derive A from q); a file of another URDF
    than the installed one is refused.
    """
    from lwcpl_cli.robots import robot_from_description

    with open_artifact(path, KIND) as f:
        robot = read_robot_attrs(f)
        skip = {*ROBOT_KEYS, "mode", "policy"}
        attrs = {k: get_attr(f, k) for k in f.attrs if k not in skip}
        model = robot_from_description(robot, where=str(path))
        demos = {name: _read_demo(g, model) for name, g in f["demos"].items()}
        return Truth(
            demos=demos,
            robot=robot,
            mode=str(get_attr(f, "mode", "")),
            policy=dict(get_attr(f, "policy", {}) or {}),
            attrs=attrs,
        )


def derived_arrays(robot: Robot, q: NDArray[np.float64], pi: NDArray[np.float64], b: NDArray[np.float64],
                   normal: NDArray[np.float64]) -> dict[str, NDArray[np.float64]]:
    """A, N, ts, ns, u at true states q (K, n), as the generator computes them."""
    from lwcpl_cli.kinematics import tool_states
    from lwcpl_cli.synth.surface import split, task_jacobian

    a = task_jacobian(tool_states(robot, q), normal)
    ts, ns, nproj = split(a, b, pi)
    return {"A": a, "N": nproj, "ts": ts, "ns": ns, "u": ts + ns}


def _read_demo(g: h5py.Group, robot: Robot) -> DemoTruth:
    stored = {key: g[key][()] for key in ("t", *STORED)}
    for key in ("q", "pi", "b"):
        if stored[key].shape[0] != stored["t"].shape[0]:
            raise ArtifactError(f"{g.file.filename}: {g.name}/{key} has {stored[key].shape[0]} rows, t has {stored['t'].shape[0]}")
    normal = np.asarray(get_attr(g, "surface_normal"), dtype=float)
    arrays = {**stored, **derived_arrays(robot, stored["q"], stored["pi"], stored["b"], normal)}
    return DemoTruth(
        **arrays,
        surface_normal=normal,
        surface_point=np.asarray(get_attr(g, "surface_point"), dtype=float),
        circle_centre=np.asarray(get_attr(g, "circle_centre"), dtype=float),
        circle_radius=float(get_attr(g, "circle_radius")),
        in_contact=g["in_contact"][()] if "in_contact" in g else None,
        roll=float(get_attr(g, "roll", 0.0)),
        pitch=float(get_attr(g, "pitch", 0.0)),
        log=str(get_attr(g, "log", "")),
    )
