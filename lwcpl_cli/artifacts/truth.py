"""The ground-truth artifact (``schemas/truth.schema.json``) of synthetic demonstrations.

One group per demonstration, named like the log file stem (so ``ingest`` and ``evaluate
--truth`` match them by name). All arrays are at the true, noise-free state; ``t`` is
seconds from that log's first joint state, so a reader matches samples by interpolating
in ``t`` (:meth:`DemoTruth.at`).

The file stores what cannot be recomputed — t, the true q, the true π and the task policy
b actually followed — and :func:`read_truth` returns just that (a
:class:`~lwcpl_cli.demos.StoredTruth`); :func:`lwcpl_cli.synth.truth.derive_truth` derives
the rest exactly as the generator did. That keeps ``sample_logs/`` small (a third of storing
every array) and the derived arrays consistent to rounding.
"""

from __future__ import annotations

from typing import Any

import h5py
import numpy as np

from lwcpl_cli.artifacts.hdf5 import PathLike, get_attr, open_artifact, read_robot_attrs, robot_attrs, set_attr, write_demos
from lwcpl_cli.artifacts.hdf5 import provenance as make_provenance
from lwcpl_cli.demos import TRUTH_STORED, StoredDemoTruth, StoredTruth, Truth
from lwcpl_cli.errors import ArtifactError
from lwcpl_cli.robots import ROBOT_KEYS

KIND = "truth"
STORED = TRUTH_STORED


def write_truth(path: PathLike, truth: Truth | StoredTruth, *, force: bool = False, provenance: dict[str, Any] | None = None) -> None:
    """Write ``truth`` atomically to ``path`` (refuses to overwrite without ``force``)."""
    attrs = {**(provenance or make_provenance()), **robot_attrs(truth.robot)}
    attrs["mode"] = truth.mode
    attrs["policy"] = dict(truth.policy)
    write_demos(path, KIND, truth.demos.items(), _write_demo, force=force, attrs=attrs)


def _write_demo(g: h5py.Group, d: StoredDemoTruth) -> None:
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


def read_truth(path: PathLike) -> StoredTruth:
    """Read and validate a truth artifact; a wrong or old file raises :class:`ArtifactError`.

    Returns what the file stores; ``lwcpl_cli.synth.truth.derive_truth`` adds A, N, ts, ns, u.
    """
    with open_artifact(path, KIND) as f:
        robot = read_robot_attrs(f)
        skip = {*ROBOT_KEYS, "mode", "policy"}
        attrs = {k: get_attr(f, k) for k in f.attrs if k not in skip}
        demos = {name: _read_demo(g) for name, g in f["demos"].items()}
        return StoredTruth(
            demos=demos,
            robot=robot,
            mode=str(get_attr(f, "mode", "")),
            policy=dict(get_attr(f, "policy", {}) or {}),
            attrs=attrs,
            source=str(path),
        )


def _read_demo(g: h5py.Group) -> StoredDemoTruth:
    stored = {key: g[key][()] for key in ("t", *STORED)}
    for key in STORED:
        if stored[key].shape[0] != stored["t"].shape[0]:
            raise ArtifactError(f"{g.file.filename}: {g.name}/{key} has {stored[key].shape[0]} rows, t has {stored['t'].shape[0]}")
    return StoredDemoTruth(
        **stored,
        surface_normal=np.asarray(get_attr(g, "surface_normal"), dtype=float),
        surface_point=np.asarray(get_attr(g, "surface_point"), dtype=float),
        circle_centre=np.asarray(get_attr(g, "circle_centre"), dtype=float),
        circle_radius=float(get_attr(g, "circle_radius")),
        in_contact=g["in_contact"][()] if "in_contact" in g else None,
        roll=float(get_attr(g, "roll", 0.0)),
        pitch=float(get_attr(g, "pitch", 0.0)),
        log=str(get_attr(g, "log", "")),
    )
