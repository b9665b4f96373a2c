"""Atomic, validated, provenance-stamped HDF5 files.

Every artifact has root attributes ``schema`` (e.g. ``lwcpl.dataset``), ``schema_version``
and provenance (``lwcpl_version``, ``command``, ``inputs`` as JSON of path + sha256,
``seed``). Its layout is described by ``schemas/<kind>.schema.json`` and checked on read.
Writes go to a temporary file beside the target and are renamed, so a crash or a bad
input never leaves a half-written artifact.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import math
import os
import re
import secrets
import signal
import sys
import threading
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from fnmatch import fnmatch
from functools import cache
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from lwcpl_cli import __version__
from lwcpl_cli.errors import ArtifactError, ArtifactNotFound, Interrupted, LwcplError, OutputError, OutputExists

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


def check_output(path: PathLike, force: bool, inputs: Sequence[PathLike] = ()) -> Path:
    """Refuse an output that cannot or must not be written; call before any long work.

    A folder in its place, a missing folder, or an output that is the same file as one of
    ``inputs`` is a usage error (exit 2, whatever ``force`` says); an existing output is
    exit 5 unless ``force``.
    """
    out = Path(path)
    if out.is_dir():
        raise OutputError(f"output {out} is a folder; name a file to write", path=str(out))
    same = same_file(out, inputs)
    if same is not None:
        raise OutputError(f"output {out} is the input {same}; name another output file", path=str(out))
    if not out.parent.is_dir():
        what = "is not a folder" if out.parent.exists() else "does not exist"
        raise OutputError(f"output folder {what}: {out.parent}", path=str(out))
    if out.exists() and not force:
        raise OutputExists(f"output exists: {out}; pass --force to overwrite it", path=str(out))
    return out


def same_file(out: PathLike, inputs: Sequence[PathLike]) -> str | None:
    """The first of ``inputs`` that is the file ``out`` (same inode: links and symlinks count)."""
    out = Path(out)
    if not out.exists():
        return None
    for p in inputs:
        with contextlib.suppress(OSError):
            if Path(p).exists() and os.path.samefile(out, p):
                return str(p)
    return None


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


TEMP_SUFFIX = ".tmp"


def _temp_name(out: Path) -> Path:
    return out.parent / f".{out.name}.{os.getpid()}-{secrets.token_hex(4)}{TEMP_SUFFIX}"


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # EPERM: it exists, owned by someone else
        return True
    return True


def remove_stale_temps(out: Path) -> list[Path]:
    """Remove the temporary files of ``out`` left by a killed run (its writer's pid is gone).

    Temporary files are ``.NAME.PID-XXXXXXXX.tmp`` beside the output; one whose writer still
    runs is left alone (a concurrent writer). Returns what was removed (each also a warning).
    """
    removed = []
    pattern = re.compile(rf"^\.{re.escape(out.name)}\.(\d+)-[0-9a-f]{{8}}{re.escape(TEMP_SUFFIX)}$")
    with contextlib.suppress(OSError):
        for entry in os.scandir(out.parent):
            m = pattern.match(entry.name)
            if m and int(m.group(1)) != os.getpid() and not _pid_alive(int(m.group(1))):
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(entry.path)
                    removed.append(Path(entry.path))
                    warnings.warn(f"removed {entry.path}, the temporary file of an earlier run that was killed "
                                  f"(pid {m.group(1)}) while writing {out}", stacklevel=3)
    return removed


class _DeferSignals:
    """Hold SIGINT and SIGTERM while a file is written; a second signal is not held.

    h5py swallows a KeyboardInterrupt raised inside its calls (it printed a traceback and went
    on), so the signal is only recorded and acted on once the file is closed.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.received: int | None = None
        self.previous: dict[int, Any] = {}

    def __enter__(self) -> _DeferSignals:
        if threading.current_thread() is threading.main_thread():
            for sig in self.SIGNALS:
                if signal.getsignal(sig) is not signal.SIG_IGN:  # an ignored signal stays ignored (`cmd &`, nohup)
                    self.previous[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum: int, frame: Any) -> None:
        if self.received is not None:  # asked twice: stop now
            self.restore()
            raise Interrupted(signum)
        self.received = signum

    def restore(self) -> None:
        for sig, handler in self.previous.items():
            signal.signal(sig, handler)
        self.previous = {}

    def __exit__(self, *exc: object) -> None:
        self.restore()


def _write_error(out: Path, exc: BaseException) -> OutputError | None:
    """A clear OutputError for an I/O failure of the write (no space left, read-only, ...), else None."""
    text = str(exc)
    code = getattr(exc, "errno", None)
    reasons = {errno.ENOSPC: "no space left on the device", errno.EDQUOT: "disk quota exceeded",
               errno.EFBIG: "file too large (a file-size limit)", errno.EROFS: "the file system is read-only",
               errno.EACCES: "permission denied", errno.EIO: "I/O error"}
    if code in reasons:
        reason = reasons[code]
    elif "No space left" in text or "errno = 28" in text:
        reason = reasons[errno.ENOSPC]
    elif "File too large" in text or "errno = 27" in text:
        reason = reasons[errno.EFBIG]
    elif "Disk quota" in text:
        reason = reasons[errno.EDQUOT]
    elif isinstance(exc, OSError | RuntimeError) and ("write failed" in text or "unable to flush" in text
                                                       or "file write failed" in text):
        reason = "the write failed"
    else:
        return None
    return OutputError(f"cannot write {out}: {reason}; nothing was written", path=str(out))


@contextlib.contextmanager
def atomic_path(out: Path, force: bool = False) -> Iterator[Path]:
    """A temporary file beside ``out`` that becomes ``out`` when the block ends without error.

    The temporary file gets the umask's mode (as ``open`` would create ``out``); it is linked
    onto ``out`` when ``force`` is not given (so two writers cannot both win: the second gets
    exit 5) and renamed over it otherwise. SIGINT / SIGTERM during the block remove it and
    raise :class:`Interrupted`; so does any error. Stale temporary files of ``out`` left by a
    killed run are removed first.
    """
    remove_stale_temps(out)
    while True:
        tmp = _temp_name(out)
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        except FileExistsError:
            continue
        except OSError as exc:
            raise _write_error(out, exc) or OutputError(f"cannot write {out}: {exc.strerror}", path=str(out)) from exc
        os.close(fd)
        break
    try:
        with _DeferSignals() as held:

            def interrupted() -> Interrupted:
                return Interrupted(held.received or signal.SIGINT, f"interrupted by {signal.Signals(held.received).name} "
                                   f"while writing {out}; its temporary file was removed and {out} was not written")

            try:
                yield tmp
            except Interrupted:
                raise
            except BaseException as exc:
                if held.received is not None:  # asked to stop: that is what happened, whatever failed after
                    raise interrupted() from exc
                err = _write_error(out, exc) if isinstance(exc, OSError | RuntimeError) else None
                if err is None:
                    raise
                raise err from exc
            if held.received is not None:
                raise interrupted()
            _publish(tmp, out, force)
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)


def _publish(tmp: Path, out: Path, force: bool) -> None:
    if force:
        if out.is_dir():
            raise OutputError(f"output {out} is a folder; name a file to write", path=str(out))
        os.replace(tmp, out)
        return
    try:
        os.link(tmp, out)  # atomic and exclusive: fails if another writer got there first
    except FileExistsError:
        raise OutputExists(f"output exists: {out} (written by another run meanwhile); pass --force to overwrite it",
                           path=str(out)) from None
    except OSError:  # a file system without hard links: the narrow check-then-rename
        if out.exists():
            raise OutputExists(f"output exists: {out}; pass --force to overwrite it", path=str(out)) from None
        os.replace(tmp, out)
    else:
        os.unlink(tmp)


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
    with atomic_path(out, force) as tmp, open(tmp, "r+b") as fh:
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
        return self.fh.read(size)  # type: ignore[no-any-return]

    def readinto(self, buffer: Any) -> int:
        return self.fh.readinto(buffer)  # type: ignore[no-any-return]

    def seek(self, offset: int, whence: int = 0) -> int:
        return self.fh.seek(offset, whence)  # type: ignore[no-any-return]

    def tell(self) -> int:
        return self.fh.tell()  # type: ignore[no-any-return]

    def truncate(self, size: int | None = None) -> int:
        try:
            return self.fh.truncate(size)  # type: ignore[no-any-return]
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
    if not p.exists():
        raise ArtifactNotFound(f"file not found: {p}", path=str(p))
    if not h5py.is_hdf5(p):
        raise ArtifactError(f"not an HDF5 file: {p}; expected a {kind} artifact written by lwcpl", path=str(p))
    try:
        f = h5py.File(p, "r")
    except OSError as exc:
        raise ArtifactError(f"cannot open {p}: {exc}", path=str(p)) from exc
    with f:
        try:
            validate(f, kind, str(p))
            yield f
        except LwcplError:
            raise
        except (OSError, RuntimeError, KeyError, TypeError, ValueError) as exc:  # h5py on a damaged file, bad attributes
            raise ArtifactError(f"cannot read {p}: it is damaged ({_one_line(exc)}); re-create it", path=str(p)) from exc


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
    if not p.exists():
        raise ArtifactNotFound(f"file not found: {p}", path=str(p))
    if not h5py.is_hdf5(p):
        return None
    try:
        with h5py.File(p, "r") as f:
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
