"""The simulation artifact (``schemas/simulation.schema.json``): one recorded closed-loop run."""

from __future__ import annotations

from typing import Any

import h5py
import numpy as np

from lwcpl_cli.artifacts.hdf5 import PathLike, get_attr, open_artifact, robot_attrs, set_attr, write_artifact
from lwcpl_cli.artifacts.hdf5 import provenance as default_provenance
from lwcpl_cli.demos import SimulationRecord

__all__ = ["RUN_DATASETS", "SimulationRecord", "read_simulation", "write_simulation"]

KIND = "simulation"
RUN_DATASETS = ("t", "q", "u", "tool_position", "tool_orientation", "wrench", "contact", "contact_points", "alignment_deg")


_DTYPES = {"contact": np.uint8, "contact_points": np.int32}


def write_simulation(path: PathLike, rec: SimulationRecord, *, force: bool = False, provenance: dict[str, Any] | None = None) -> None:
    """Write ``rec`` atomically; refuses to overwrite without ``force``.

    ``provenance`` defaults to :func:`lwcpl_cli.artifacts.hdf5.provenance` of no inputs.
    """
    attrs = {**(provenance if provenance is not None else default_provenance()), **robot_attrs(rec.robot)}
    attrs.update(
        surface=rec.surface, controller=rec.controller, metrics=rec.metrics, first_contact=int(rec.first_contact),
        circle_radius=float(rec.circle_radius), dt=float(rec.dt), policy=rec.policy,
    )

    def fill(f: h5py.File) -> None:
        set_attr(f, "circle_centre", [float(v) for v in rec.circle_centre])
        g = f.create_group("run", track_order=True)
        for key in RUN_DATASETS:
            data = np.asarray(rec.run[key], dtype=_DTYPES.get(key, np.float64))
            g.create_dataset(key, data=data, compression="gzip", compression_opts=4, shuffle=True)

    write_artifact(path, KIND, fill, force=force, attrs=attrs)


def read_simulation(path: PathLike) -> SimulationRecord:
    """Read and validate a simulation artifact."""
    with open_artifact(path, KIND) as f:
        attrs = {k: get_attr(f, k) for k in f.attrs}
        run = {k: f["run"][k][()] for k in RUN_DATASETS}
    return SimulationRecord(
        run=run,
        robot=robot_attrs(attrs),
        surface=dict(attrs["surface"]),
        controller=dict(attrs["controller"]),
        metrics=dict(attrs["metrics"]),
        circle_centre=np.asarray(attrs["circle_centre"], dtype=float),
        circle_radius=float(attrs["circle_radius"]),
        first_contact=int(attrs["first_contact"]),
        dt=float(attrs["dt"]),
        policy=str(attrs.get("policy", "")),
        attrs=attrs,
    )
