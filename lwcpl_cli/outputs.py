"""Writing outputs: atomically, refusing to overwrite unless forced, and hashing inputs.

Every lwcpl output (artifacts, logs, recordings, plots, videos, reports) is written through
:func:`atomic_path`: into a private temporary folder beside the target, then renamed onto it,
so that a crash, a signal or a full disk never leaves a half-written file, and an existing
output is replaced only with ``force``. :func:`check_output` is the early check a command
makes before its long work.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import os
import re
import secrets
import shutil
import signal
import threading
import warnings
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from lwcpl_cli.errors import Interrupted, OutputError, OutputExists

PathLike = str | os.PathLike[str]


def sha256_file(path: PathLike) -> str:
    """The hex sha256 of the file at ``path``, or of a folder's files (a ROS 2 bag) read one
    after another in name order."""
    p = Path(path)
    if not p.is_dir():
        with open(p, "rb") as fh:
            return hashlib.file_digest(fh, "sha256").hexdigest()
    h = hashlib.sha256()
    for f in sorted(x for x in p.iterdir() if x.is_file()):
        with open(f, "rb") as fh:
            while block := fh.read(1 << 20):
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


TEMP_SUFFIX = ".tmp"


def _temp_name(out: Path) -> Path:
    return out.parent / f".{out.name}.{os.getpid()}-{secrets.token_hex(4)}{TEMP_SUFFIX}"


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` runs (whoever owns it): a temporary file of a live writer is left alone."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # EPERM: it exists, owned by someone else
        return True
    return True


def remove_stale_temps(out: Path) -> list[Path]:
    """Remove the temporary folders (or files, of older versions) of ``out`` left by a killed run.

    They are ``.NAME.PID-XXXXXXXX.tmp`` beside the output; one whose writer still runs is left
    alone (a concurrent writer). Returns what was removed (each also a warning).
    """
    removed = []
    pattern = re.compile(rf"^\.{re.escape(out.name)}\.(\d+)-[0-9a-f]{{8}}{re.escape(TEMP_SUFFIX)}$")
    with contextlib.suppress(OSError):
        for entry in os.scandir(out.parent):
            m = pattern.match(entry.name)
            if m and int(m.group(1)) != os.getpid() and not pid_alive(int(m.group(1))):
                with contextlib.suppress(FileNotFoundError):
                    _remove(Path(entry.path))
                    removed.append(Path(entry.path))
                    warnings.warn(f"removed {entry.path}, the temporary file of an earlier run that was killed "
                                  f"(pid {m.group(1)}) while writing {out}", stacklevel=3)
    return removed


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    else:
        path.unlink()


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


def write_error(out: Path, exc: BaseException) -> OutputError | None:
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
    """A path named like ``out`` in a private temporary folder beside it; it becomes ``out``
    when the block ends without error.

    The block may write a file or a folder there (a ROS 2 bag directory, whose storage file is
    named after it): the name, and so the suffix that matplotlib or imageio choose a format by,
    is the final one. A file is linked onto ``out`` when ``force`` is not given (so two writers
    cannot both win: the second gets exit 5) and renamed over it otherwise. SIGINT / SIGTERM
    during the block remove it and raise :class:`Interrupted`; so does any error. Stale
    temporary folders of ``out`` left by a killed run are removed first.
    """
    remove_stale_temps(out)
    while True:
        folder = _temp_name(out)
        try:
            os.mkdir(folder, 0o700)
        except FileExistsError:
            continue
        except OSError as exc:
            raise write_error(out, exc) or OutputError(f"cannot write {out}: {exc.strerror}", path=str(out)) from exc
        break
    tmp = folder / out.name
    try:
        with _DeferSignals() as held:

            def interrupted() -> Interrupted:
                signum = held.received or signal.SIGINT
                return Interrupted(signum, f"interrupted by {signal.Signals(signum).name} "
                                   f"while writing {out}; its temporary file was removed and {out} was not written")

            try:
                yield tmp
            except Interrupted:
                raise
            except BaseException as exc:
                if held.received is not None:  # asked to stop: that is what happened, whatever failed after
                    raise interrupted() from exc
                err = write_error(out, exc) if isinstance(exc, OSError | RuntimeError) else None
                if err is None:
                    raise
                raise err from exc
            if held.received is not None:
                raise interrupted()
            _publish(tmp, out, force)
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def _publish(tmp: Path, out: Path, force: bool) -> None:
    if tmp.is_dir():
        _publish_folder(tmp, out, force)
    elif force:
        if out.is_dir() and not out.is_symlink():
            raise OutputError(f"output {out} is a folder; name a file to write", path=str(out))
        os.replace(tmp, out)
    else:
        try:
            os.link(tmp, out)  # atomic and exclusive: fails if another writer got there first
        except FileExistsError:
            raise OutputExists(f"output exists: {out} (written by another run meanwhile); pass --force to overwrite it",
                               path=str(out)) from None
        except OSError:  # a file system without hard links: the narrow check-then-rename
            _refuse_existing(out)
            os.replace(tmp, out)


def _publish_folder(tmp: Path, out: Path, force: bool) -> None:
    if not force:
        _refuse_existing(out)
    elif out.exists() or out.is_symlink():
        os.replace(out, tmp.parent / ".replaced")  # a folder cannot be renamed onto a non-empty one (or a file)
    os.replace(tmp, out)


def _refuse_existing(out: Path) -> None:
    if out.exists() or out.is_symlink():
        raise OutputExists(f"output exists: {out}; pass --force to overwrite it", path=str(out))


def write_text(path: PathLike, text: str, *, force: bool = False) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically; an existing file only with ``force``."""
    out = check_output(path, force)
    with atomic_path(out, force) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return out


def save_figure(fig: Any, path: PathLike, *, force: bool = False, **savefig: Any) -> Path:
    """``fig.savefig`` to ``path`` atomically (the format from its suffix); an existing file only with ``force``."""
    out = check_output(path, force)
    with atomic_path(out, force) as tmp:
        fig.savefig(tmp, **savefig)
    return out
