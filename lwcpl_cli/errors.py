"""One exception tree for the whole tool; each class carries the exit code the CLI returns.

Exit codes (documented in README.md):

==== =====================================================================
code meaning
==== =====================================================================
0    success
1    a quality gate failed (``evaluate --max-*``, simulation thresholds)
2    usage error or bad input (missing file, not a log, no joint topic, an output that is an
     input or a folder, an output that cannot be written: no space left, ...)
3    completed with data loss (truncated log read as far as it goes)
4    invalid artifact (not HDF5, wrong schema, wrong or missing schema_version)
5    output exists (pass ``--force`` to overwrite)
6    data cannot support the estimate (too few samples, zero actions, NaNs)
7    simulation failed (surface never reached, contact lost, unstable)
70   internal error (a bug: rerun with ``--debug`` for the traceback)
130  interrupted by SIGINT (Ctrl-C); the temporary file of an unfinished write is removed
143  terminated by SIGTERM; likewise
==== =====================================================================
"""

from __future__ import annotations

import re
import signal
from collections.abc import Callable, Sequence
from typing import Self

EXIT_OK = 0
EXIT_GATE = 1
EXIT_USAGE = 2
EXIT_DATA_LOSS = 3
EXIT_ARTIFACT = 4
EXIT_OUTPUT_EXISTS = 5
EXIT_DATA = 6
EXIT_SIMULATION = 7
EXIT_INTERNAL = 70
EXIT_SIGINT = 130
EXIT_SIGTERM = 143


#: library parameters whose command-line flag is not ``--`` + the name with dashes
FLAGS = {"smooth_s": "--smooth", "rate_hz": "--rate"}


def default_flag(param: str) -> str:
    """The flag of library parameter ``param`` (``min_weight`` -> ``--min-weight``)."""
    return FLAGS.get(param) or "--" + param.replace("_", "-")


def flag_text(message: str, params: Sequence[str], flag_of: Callable[[str], str] = default_flag) -> str:
    """``message`` with each parameter it names (``params``, whole words) as its flag."""
    for name in params:
        message = re.sub(rf"(?<![\w-]){re.escape(name)}(?![\w-])", flag_of(name), message)
    return message


class LwcplError(Exception):
    """Base of every error lwcpl reports to a user.

    ``params`` names the library parameters the message talks about (``rank``, ``min_weight``),
    spelled in the message as they are; the CLI shows them as its flags (``--rank``).
    """

    exit_code: int = EXIT_USAGE

    def __init__(self, message: str, *, path: str | None = None, params: tuple[str, ...] = ()) -> None:
        super().__init__(message)
        self.message = message
        self.path = path
        self.params = params

    def __str__(self) -> str:
        return self.message

    def reworded(self, message: str) -> Self:
        """A copy with another message (same class, exit code, path, parameters), to raise
        ``from`` this one where a caller adds context; the original is left as it was."""
        new = type(self).__new__(type(self))  # no __init__: subclasses' signatures differ
        new.__dict__.update(self.__dict__)
        new.message, new.args = message, (message,)
        return new


class UsageError(LwcplError, ValueError):
    """An option or argument that cannot be used as given."""


class InputNotFound(LwcplError, FileNotFoundError):
    """A named input file does not exist."""


class LogError(LwcplError):
    """A log cannot be read or does not hold what is needed."""


class TopicError(LogError):
    """No suitable topic, or several candidates and none chosen."""

    def __init__(self, message: str, *, topic: str | None = None, path: str | None = None, params: tuple[str, ...] = ()) -> None:
        super().__init__(message, path=path, params=params)
        self.topic = topic


class ArtifactError(LwcplError):
    """An HDF5 artifact that is missing, malformed or of the wrong schema."""

    exit_code = EXIT_ARTIFACT


class ArtifactNotFound(InputNotFound, ArtifactError):
    exit_code = EXIT_USAGE


class OutputExists(LwcplError, FileExistsError):
    exit_code = EXIT_OUTPUT_EXISTS


class EstimationError(LwcplError):
    """The data cannot support the estimate asked for."""

    exit_code = EXIT_DATA


class NotFittedError(LwcplError, AttributeError):
    """An estimator used before ``fit``."""

    exit_code = EXIT_INTERNAL


class SimulationError(LwcplError):
    exit_code = EXIT_SIMULATION


class GateFailed(LwcplError):
    """A quality threshold was exceeded."""

    exit_code = EXIT_GATE


class OutputError(LwcplError):
    """An output that cannot be written: no space left, a read-only folder, a folder in its place."""


class DataLossError(LwcplError):
    """A command completed, but part of its input could not be read (exit 3).

    Not a failure of the command: the CLI prints ``lines`` (what was lost) as warnings, no
    error line, and exits 3.
    """

    exit_code = EXIT_DATA_LOSS

    def __init__(self, lines: list[str], *, path: str | None = None) -> None:
        super().__init__("; ".join(lines) or "completed with data loss", path=path)
        self.lines = list(lines)


class Interrupted(BaseException):
    """SIGINT or SIGTERM: unwind (removing temporary files), then exit 128 + the signal number.

    A BaseException, like KeyboardInterrupt, so that no ``except Exception`` swallows it.
    """

    def __init__(self, signum: int, message: str = "") -> None:
        self.signum = int(signum)
        self.exit_code = 128 + self.signum
        self.name = signal.Signals(self.signum).name
        self.message = message or f"interrupted by {self.name}"
        super().__init__(self.message)

    def __str__(self) -> str:
        return self.message
