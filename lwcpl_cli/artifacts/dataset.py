"""The dataset artifact (``schemas/dataset.schema.json``): reading and writing
:class:`lwcpl_cli.demos.Dataset` as HDF5 (the types live in :mod:`lwcpl_cli.demos`)."""

from __future__ import annotations

import json
from typing import Any

import h5py
import numpy as np

from lwcpl_cli.artifacts.hdf5 import PathLike, get_attr, open_artifact, read_robot_attrs, robot_attrs, set_attr, write_demos
from lwcpl_cli.demos import Circle, Dataset, Demo
from lwcpl_cli.robots import ROBOT_KEYS

KIND = "dataset"


def write_dataset(path: PathLike, ds: Dataset, *, force: bool = False, provenance: dict[str, Any] | None = None) -> None:
    attrs = {**(provenance or {}), **robot_attrs(ds.robot)}
    write_demos(path, KIND, [(d.name, d) for d in ds.demos], _write_demo, force=force, attrs=attrs)


def _write_demo(g: h5py.Group, d: Demo) -> None:
    for key in ("t", "q", "u"):
        g.create_dataset(key, data=np.asarray(getattr(d, key), dtype=np.float64))
    if d.wrench is not None:
        g.create_dataset("wrench", data=np.asarray(d.wrench, dtype=np.float64))
    for key in ("source", "source_sha256", "rate_hz", "crop_start", "crop_end"):
        g.attrs[key] = getattr(d, key)
    if d.segment is not None:
        g.create_dataset("segment", data=np.asarray(d.segment, dtype=np.int32))
    g.attrs["gaps"] = json.dumps([list(map(float, gap)) for gap in d.gaps])
    if d.velocity_source:
        g.attrs["velocity_source"] = d.velocity_source
        g.attrs["velocity_agreement"] = float("nan") if d.velocity_agreement is None else float(d.velocity_agreement)
    if d.data_loss is not None:
        set_attr(g, "data_loss", d.data_loss)
    if d.circle is not None:
        write_circle(g, d.circle)


def write_circle(g: h5py.Group, c: Circle) -> None:
    """The circle as ``circle_*`` attributes of a demonstration's group."""
    set_attr(g, "circle_centre", list(map(float, c.centre)))
    g.attrs["circle_radius"] = float(c.radius)
    set_attr(g, "circle_normal", list(map(float, c.normal)))
    g.attrs["circle_rms"] = float(c.rms)
    g.attrs["circle_laps"] = float(c.laps)


def read_circle(g: h5py.Group) -> Circle | None:
    if "circle_radius" not in g.attrs:
        return None
    return Circle(
        centre=np.asarray(get_attr(g, "circle_centre"), dtype=float),
        radius=float(get_attr(g, "circle_radius")),
        normal=np.asarray(get_attr(g, "circle_normal"), dtype=float),
        rms=float(get_attr(g, "circle_rms", 0.0)),
        laps=float(get_attr(g, "circle_laps", 0.0)),
    )


def read_dataset(path: PathLike) -> Dataset:
    with open_artifact(path, KIND) as f:
        robot = read_robot_attrs(f)
        attrs = {k: get_attr(f, k) for k in f.attrs if k not in ROBOT_KEYS}
        demos = [_read_demo(name, g) for name, g in f["demos"].items()]
    return Dataset(demos=demos, robot=robot, attrs=attrs)


def _read_demo(name: str, g: h5py.Group) -> Demo:
    circle = read_circle(g)
    return Demo(
        name=name,
        t=g["t"][()],
        q=g["q"][()],
        u=g["u"][()],
        wrench=g["wrench"][()] if "wrench" in g else None,
        circle=circle,
        source=str(get_attr(g, "source", "")),
        source_sha256=str(get_attr(g, "source_sha256", "")),
        rate_hz=float(get_attr(g, "rate_hz", 0.0)),
        crop_start=float(get_attr(g, "crop_start", 0.0)),
        crop_end=float(get_attr(g, "crop_end", 0.0)),
        segment=g["segment"][()] if "segment" in g else None,
        gaps=[(float(a), float(b)) for a, b in get_attr(g, "gaps", [])],
        velocity_source=str(get_attr(g, "velocity_source", "")),
        velocity_agreement=_optional_float(get_attr(g, "velocity_agreement", None)),
        data_loss=get_attr(g, "data_loss", None),
    )


def _optional_float(v: Any) -> float | None:
    return None if v is None or not np.isfinite(float(v)) else float(v)
