"""Atomic, validated, provenance-stamped HDF5 files.

Every artifact has root attributes ``schema`` (e.g. ``lwcpl.dataset``), ``schema_version``
and provenance (``lwcpl_version``, ``command``, ``inputs`` as JSON of path + sha256,
``seed``). Its layout is described by ``schemas/<kind>.schema.json`` and checked on read.
Writes go to a temporary file beside the target and are renamed, so a crash or a bad
input never leaves a half-written artifact.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import sys
import tempfile
from collections.abc import Callable, Iterator, Sequence
from fnmatch import fnmatch
from functools import cache
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from lwcpl_cli import __version__
from lwcpl_cli.errors import ArtifactError, ArtifactNotFound, OutputExists

PathLike = str | os.PathLike[str]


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
    return json.loads(path.read_text())  # type: ignore[no-any-return]


def sha256_file(path: PathLike, chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(chunk):
            h.update(block)
    return h.hexdigest()


def check_output(path: PathLike, force: bool) -> Path:
    """Refuse to overwrite ``path`` unless ``force``; call before any long work."""
    out = Path(path)
    if out.exists() and not force:
        raise OutputExists(f"output exists: {out}; pass --force to overwrite it", path=str(out))
    if not out.parent.exists():
        raise ArtifactError(f"output folder does not exist: {out.parent}", path=str(out))
    return out


def provenance(inputs: Sequence[PathLike] = (), seed: int | None = None, command: str | None = None) -> dict[str, Any]:
    """Root attributes recording who made an artifact from what."""
    files = [{"path": str(p), "sha256": sha256_file(p)} for p in inputs if Path(p).is_file()]
    return {
        "lwcpl_version": __version__,
        "command": command if command is not None else " ".join(["lwcpl", *sys.argv[1:]]),
        "inputs": json.dumps(files),
        "seed": -1 if seed is None else int(seed),
    }


@contextlib.contextmanager
def _atomic_path(out: Path) -> Iterator[Path]:
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.replace(tmp, out)
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)


def write_artifact(
    path: PathLike,
    kind: str,
    fill: Callable[[h5py.File], None],
    *,
    force: bool = False,
    attrs: dict[str, Any] | None = None,
) -> Path:
    """Write artifact ``kind`` atomically; ``fill`` writes the content into the open file."""
    out = check_output(path, force)
    schema = load_schema(kind)
    with _atomic_path(out) as tmp:
        with h5py.File(tmp, "w", track_order=True) as f:
            f.attrs["schema"] = schema["schema"]
            f.attrs["schema_version"] = schema["schema_version"]
            # provenance is part of every artifact, even when a caller passes none
            for key, value in {**provenance(), **(attrs or {})}.items():
                set_attr(f, key, value)
            fill(f)
            validate(f, kind, str(out))
    return out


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
    if not p.exists():
        raise ArtifactNotFound(f"file not found: {p}", path=str(p))
    if not h5py.is_hdf5(p):
        raise ArtifactError(f"not an HDF5 file: {p}; expected a {kind} artifact written by lwcpl", path=str(p))
    try:
        f = h5py.File(p, "r")
    except OSError as exc:
        raise ArtifactError(f"cannot open {p}: {exc}", path=str(p)) from exc
    with f:
        validate(f, kind, str(p))
        yield f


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
    if int(version) != int(schema["schema_version"]):
        raise ArtifactError(
            f"{where} has schema_version {version}, this lwcpl reads {schema['schema_version']}; "
            "re-create it with this lwcpl",
            path=where,
        )
    _check_attrs(f, schema.get("attrs", {}), where, "/")
    for pattern, spec in schema.get("groups", {}).items():
        _check_groups(f, pattern, spec, where)


def _check_attrs(obj: h5py.Group, spec: dict[str, Any], where: str, name: str) -> None:
    for key, meta in spec.items():
        if meta.get("required", True) and key not in obj.attrs:
            raise ArtifactError(f"{where}: {name} lacks attribute {key!r}", path=where)


def _check_groups(f: h5py.File, pattern: str, spec: dict[str, Any], where: str) -> None:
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
        _check_datasets(group, spec.get("datasets", {}), where)


def _check_datasets(group: h5py.Group, spec: dict[str, Any], where: str) -> None:
    dims: dict[str, int] = {}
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
                raise ArtifactError(f"{where}: {group.name}/{key} has shape {shape}, expected {want}", path=where)


def artifact_kind(path: PathLike) -> str | None:
    """The ``schema`` attribute of an lwcpl artifact (e.g. ``lwcpl.dataset``), or None."""
    p = Path(path)
    if not p.exists():
        raise ArtifactNotFound(f"file not found: {p}", path=str(p))
    if not h5py.is_hdf5(p):
        return None
    with h5py.File(p, "r") as f:
        value = get_attr(f, "schema")
    return str(value) if value is not None else None
