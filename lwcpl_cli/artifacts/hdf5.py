"""Atomic, validated, provenance-stamped HDF5 files.

Every artifact has root attributes ``schema`` (e.g. ``lwcpl.dataset``), ``schema_version``
and provenance (``lwcpl_version``, ``command``, ``inputs`` as JSON of path + sha256,
``seed``). Its layout is described by ``schemas/<kind>.schema.json`` and checked on read.
Writes go through :func:`lwcpl_cli.outputs.atomic_path`, so a crash or a bad input never
leaves a half-written artifact.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import sys
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from fnmatch import fnmatch
from functools import cache
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from lwcpl_cli import __version__
from lwcpl_cli.errors import ArtifactError, ArtifactNotFound, LwcplError
from lwcpl_cli.outputs import PathLike, atomic_path, check_output, sha256_file
from lwcpl_cli.robots import ROBOT_KEYS


@cache
def schema_dir() -> Path:
    """The folder of schema files: packaged copy when installed, ``schemas/`` in a checkout."""
    here = Path(__file__).resolve().parent.parent
    for candidate in (here / "_schemas", here.parent / "schemas"):
        if candidate.is_dir():
            return candidate
    raise ArtifactError("schema files not found; reinstall lwcpl")


@cache
def load_schema(kind: str) -> dict[str, Any]:
    path = schema_dir() / f"{kind}.schema.json"
    return json.loads(path.read_text())


def check_finite(g: h5py.Group, keys: Sequence[str] | None = None, where: str | None = None) -> None:
    """ArtifactError (exit 4) if a floating-point dataset of ``g`` (or ``keys`` of it) holds NaN or inf."""
    where = where or g.file.filename
    for key in keys if keys is not None else list(g):
        if key not in g or not isinstance(g[key], h5py.Dataset) or g[key].dtype.kind not in "fc":
            continue
        data = g[key][()]
        bad = ~np.isfinite(data)
        if bad.any():
            raise ArtifactError(
                f"{where}: {g[key].name} holds {int(bad.sum())} non-finite values (NaN or inf) of {data.size}; "
                "the artifact is damaged: re-create it",
                path=where,
            )


def provenance(inputs: Sequence[PathLike] = (), seed: int | None = None, command: str | None = None,
               digests: Mapping[str, str] | None = None) -> dict[str, Any]:
    """Root attributes recording who made an artifact from what; ``digests`` holds sha256 values
    already known by path (an ingested log's ``Demo.source_sha256``), which are not recomputed."""
    known = digests or {}
    files = [{"path": str(p), "sha256": known.get(str(p)) or sha256_file(p)} for p in inputs if Path(p).is_file()]
    return {
        "lwcpl_version": __version__,
        "command": command if command is not None else " ".join(["lwcpl", *sys.argv[1:]]),
        "inputs": json.dumps(files),
        "seed": -1 if seed is None else int(seed),
    }


def robot_attrs(attrs: Mapping[str, Any]) -> dict[str, Any]:
    """The :data:`~lwcpl_cli.robots.ROBOT_KEYS` that ``attrs`` (``Robot.describe()``, or an
    artifact's attributes) has, in that order."""
    return {k: attrs[k] for k in ROBOT_KEYS if k in attrs}


def read_robot_attrs(f: h5py.Group) -> dict[str, Any]:
    """The robot description an artifact stores as root attributes."""
    return {k: get_attr(f, k) for k in ROBOT_KEYS if k in f.attrs}


def write_demos(
    path: PathLike,
    kind: str,
    demos: Iterable[tuple[str, Any]],
    write_demo: Callable[[h5py.Group, Any], None],
    *,
    force: bool = False,
    attrs: dict[str, Any] | None = None,
) -> Path:
    """Write artifact ``kind`` whose content is one group ``demos/NAME`` per (name, demonstration), in order."""

    def fill(f: h5py.File) -> None:
        group = f.create_group("demos", track_order=True)
        for name, d in demos:
            write_demo(group.create_group(name), d)

    return write_artifact(path, kind, fill, force=force, attrs=attrs)


def write_artifact(
    path: PathLike,
    kind: str,
    fill: Callable[[h5py.File], None],
    *,
    force: bool = False,
    attrs: dict[str, Any] | None = None,
) -> Path:
    """Write artifact ``kind`` atomically; ``fill`` writes the content into the open file.

    The output may not be one of the inputs its provenance records (exit 2, whatever ``force``).
    """
    attrs = attrs or {}
    out = check_output(path, force, inputs=_provenance_paths(attrs.get("inputs")))
    schema = load_schema(kind)
    with atomic_path(out, force) as tmp, open(tmp, "w+b") as fh:
        # HDF5 reports a failed write (a full disk) while flushing in a destructor, where h5py
        # prints and ignores it (and the process crashed): so HDF5 writes through a file object
        # that keeps the first OSError for us and reports success to HDF5 (the file is discarded)
        guard = _GuardedFile(fh)
        with h5py.File(guard, "w", track_order=True) as f:
            f.attrs["schema"] = schema["schema"]
            f.attrs["schema_version"] = schema["schema_version"]
            # provenance is part of every artifact, even when a caller passes none
            for key, value in {**provenance(), **attrs}.items():
                set_attr(f, key, value)
            fill(f)
            validate(f, kind, str(out))
        guard.sync()
    return out


class _GuardedFile:
    """A binary file for h5py's file-object driver that records write errors instead of raising them."""

    def __init__(self, fh: Any) -> None:
        self.fh = fh
        self.error: OSError | None = None

    def write(self, data: Any) -> int:
        n = memoryview(data).nbytes
        if self.error is None:
            try:
                self.fh.write(data)
            except OSError as exc:
                self.error = exc
        return n

    def read(self, size: int = -1) -> bytes:
        return self.fh.read(size)

    def readinto(self, buffer: Any) -> int:
        return self.fh.readinto(buffer)

    def seek(self, offset: int, whence: int = 0) -> int:
        return self.fh.seek(offset, whence)

    def tell(self) -> int:
        return self.fh.tell()

    def truncate(self, size: int | None = None) -> int:
        try:
            return self.fh.truncate(size)
        except OSError as exc:
            self.error = self.error or exc
            return size or 0

    def flush(self) -> None:
        try:
            self.fh.flush()
        except OSError as exc:
            self.error = self.error or exc

    def sync(self) -> None:
        """Flush and fsync; raise the first write error (OSError) if there was one."""
        self.flush()
        if self.error is None:
            try:
                os.fsync(self.fh.fileno())
            except OSError as exc:
                self.error = exc
        if self.error is not None:
            raise self.error


def _provenance_paths(inputs: Any) -> list[str]:
    """The input paths recorded in a provenance ``inputs`` attribute (JSON text or a list)."""
    if isinstance(inputs, str):
        try:
            inputs = json.loads(inputs)
        except json.JSONDecodeError:
            return []
    if not isinstance(inputs, list):
        return []
    return [str(i["path"]) for i in inputs if isinstance(i, dict) and "path" in i]


def set_attr(obj: h5py.Group | h5py.Dataset, key: str, value: Any) -> None:
    """Store an attribute; lists of strings and dicts go in as JSON text."""
    if isinstance(value, dict) or (isinstance(value, list | tuple) and value and isinstance(value[0], str | dict)):
        value = json.dumps(value)
    elif isinstance(value, list | tuple):
        value = np.asarray(value, dtype=float)
    obj.attrs[key] = value


def get_attr(obj: h5py.Group | h5py.Dataset, key: str, default: Any = None) -> Any:
    if key not in obj.attrs:
        return default
    value = obj.attrs[key]
    if isinstance(value, bytes):
        value = value.decode()
    if isinstance(value, str) and value[:1] in "[{":
        try:
            return json.loads(value)
        except json.JSONDecodeError:
            return value
    if isinstance(value, np.generic):
        return value.item()
    return value


@contextlib.contextmanager
def open_artifact(path: PathLike, kind: str) -> Iterator[h5py.File]:
    """Open artifact ``kind`` for reading after checking schema, version and layout."""
    p = Path(path)
    f = _open_hdf5(p)
    if f is None:
        raise ArtifactError(f"not an HDF5 file: {p}; expected a {kind} artifact written by lwcpl", path=str(p))
    with f:
        try:
            validate(f, kind, str(p))
            yield f
        except LwcplError:
            raise
        except (OSError, RuntimeError, KeyError, TypeError, ValueError) as exc:  # h5py on a damaged file, bad attributes
            raise ArtifactError(f"cannot read {p}: it is damaged ({_one_line(exc)}); re-create it", path=str(p)) from exc


def _open_hdf5(p: Path) -> h5py.File | None:
    """``p`` opened read-only, None when it is no HDF5 file; ArtifactNotFound, or ArtifactError when h5py cannot open it."""
    if not p.exists():
        raise ArtifactNotFound(f"file not found: {p}", path=str(p))
    if not h5py.is_hdf5(p):
        return None
    try:
        return h5py.File(p, "r")
    except (OSError, RuntimeError) as exc:
        raise ArtifactError(f"cannot open {p}: {_one_line(exc)}", path=str(p)) from exc


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())[:200] or type(exc).__name__


def validate(f: h5py.File, kind: str, where: str) -> None:
    """Check ``f`` against ``schemas/<kind>.schema.json``; raise ArtifactError on mismatch."""
    schema = load_schema(kind)
    got = get_attr(f, "schema")
    if got is None:
        raise ArtifactError(f"{where} has no 'schema' attribute; expected a {schema['schema']} artifact", path=where)
    if got != schema["schema"]:
        raise ArtifactError(f"{where} is a {got} artifact; expected {schema['schema']}", path=where)
    version = get_attr(f, "schema_version")
    if version is None:
        raise ArtifactError(f"{where} has no schema_version; re-create it with this lwcpl", path=where)
    if not _is_int(version):
        raise ArtifactError(f"{where} has schema_version {version!r}, not an integer; re-create it with this lwcpl",
                            path=where)
    if int(version) != int(schema["schema_version"]):
        raise ArtifactError(
            f"{where} has schema_version {version}, this lwcpl reads {schema['schema_version']}; "
            "re-create it with this lwcpl",
            path=where,
        )
    _check_attrs(f, schema.get("attrs", {}), where, "/")
    dims = _joint_dims(f, where)
    for pattern, spec in schema.get("groups", {}).items():
        _check_groups(f, pattern, spec, where, dims)


def _is_int(value: Any) -> bool:
    if isinstance(value, bool):
        return False
    if isinstance(value, int | np.integer):
        return True
    return isinstance(value, float | np.floating) and float(value).is_integer()


def _joint_dims(f: h5py.File, where: str) -> dict[str, int]:
    """The joint count ``n`` of every array, from the root ``joint_names`` (when there are any)."""
    if "joint_names" not in f.attrs:
        return {}
    names = get_attr(f, "joint_names")
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        raise ArtifactError(f"{where}: attribute 'joint_names' is not a list of names: {names!r}", path=where)
    return {"n": len(names)}


def _check_attrs(obj: h5py.Group, spec: dict[str, Any], where: str, name: str) -> None:
    for key, meta in spec.items():
        if meta.get("required", True) and key not in obj.attrs:
            raise ArtifactError(f"{where}: {name} lacks attribute {key!r}", path=where)


def _check_groups(f: h5py.File, pattern: str, spec: dict[str, Any], where: str, dims: dict[str, int]) -> None:
    parent, _, leaf = pattern.rpartition("/")
    base = f[parent] if parent and parent in f else (f if not parent else None)
    if base is None:
        if spec.get("required", True):
            raise ArtifactError(f"{where}: missing group /{parent}", path=where)
        return
    names = [n for n in base if fnmatch(n, leaf) and isinstance(base[n], h5py.Group)]
    if not names and spec.get("min_count", 1 if spec.get("required", True) else 0) > 0:
        raise ArtifactError(f"{where}: no group matches /{pattern}", path=where)
    for n in names:
        group = base[n]
        _check_attrs(group, spec.get("attrs", {}), where, group.name)
        _check_datasets(group, spec.get("datasets", {}), where, dict(dims))


def _check_datasets(group: h5py.Group, spec: dict[str, Any], where: str, dims: dict[str, int]) -> None:
    for key, meta in spec.items():
        if key not in group:
            if meta.get("required", True):
                raise ArtifactError(f"{where}: {group.name} lacks dataset {key!r}", path=where)
            continue
        shape = group[key].shape
        want = meta.get("shape", [])
        if len(shape) != len(want):
            raise ArtifactError(
                f"{where}: {group.name}/{key} has shape {shape}, expected {len(want)} dimensions ({want})", path=where
            )
        for size, sym in zip(shape, want, strict=True):
            if isinstance(sym, int):
                ok = size == sym
            else:
                ok = dims.setdefault(sym, size) == size
            if not ok:
                joints = f" (n = {dims['n']} joints)" if "n" in want else ""
                raise ArtifactError(f"{where}: {group.name}/{key} has shape {shape}, expected {want}{joints}", path=where)


def artifact_kind(path: PathLike) -> str | None:
    """The ``schema`` attribute of an lwcpl artifact (e.g. ``lwcpl.dataset``), or None."""
    p = Path(path)
    f = _open_hdf5(p)
    if f is None:
        return None
    try:
        with f:
            value = get_attr(f, "schema")
    except (OSError, RuntimeError) as exc:
        raise ArtifactError(f"cannot open {p}: {_one_line(exc)}", path=str(p)) from exc
    return str(value) if value is not None else None


def json_safe(obj: Any) -> Any:
    """``obj`` with every NaN or infinite number as ``null``: JSON has no NaN (RFC 8259)."""
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_safe(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    raise TypeError(f"not JSON serialisable: {type(obj)}")


def json_text(obj: Any, indent: int | None = 2) -> str:
    """Strict JSON (non-finite numbers as null), never the ``NaN`` token; numpy values and paths as JSON."""
    return json.dumps(json_safe(obj), indent=indent, default=_jsonable, allow_nan=False)
