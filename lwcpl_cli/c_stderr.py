"""C libraries' own stderr (fd 2), kept out of a CLI whose stderr holds one-line diagnostics.

PyBullet prints "pybullet build time: ..." on every import, and urdfdom (inside pinocchio)
prints multi-line "Error: ... at line N in joint.cpp" blocks before pinocchio raises. Python's
``sys.stderr`` redirection cannot catch either: they write to the file descriptor.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
import tempfile
from collections.abc import Iterator


@contextlib.contextmanager
def captured_c_stderr() -> Iterator[list[str]]:
    """Send fd 2 to a temporary file for the block; the list it yields receives that output's
    non-empty lines once the block ends (for a caller that puts the gist in its own message)."""
    lines: list[str] = []
    sys.stderr.flush()
    saved = os.dup(2)
    try:
        with tempfile.TemporaryFile(mode="w+b") as sink:
            os.dup2(sink.fileno(), 2)
            try:
                yield lines
            finally:
                with contextlib.suppress(Exception):
                    ctypes.CDLL(None).fflush(None)  # flush C stdio while fd 2 is still the sink
                os.dup2(saved, 2)
                sink.seek(0)
                text = sink.read().decode("utf-8", "replace")
                lines.extend(line.strip() for line in text.splitlines() if line.strip())
    finally:
        os.close(saved)


@contextlib.contextmanager
def quiet_c_stderr() -> Iterator[None]:
    """Discard what C code writes to fd 2 during the block."""
    with captured_c_stderr():
        yield
