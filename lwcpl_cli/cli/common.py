"""Options declared once, output helpers, and the one place errors become exit codes."""

from __future__ import annotations

import functools
import json
import os
import sys
import traceback
import warnings
from collections.abc import Callable
from typing import Annotated, Any, TypeVar

import numpy as np
import typer
from rich.console import Console

from lwcpl_cli.errors import EXIT_INTERNAL, LwcplError

F = TypeVar("F", bound=Callable[..., Any])

stdout = Console(soft_wrap=True)
stderr = Console(stderr=True, soft_wrap=True)


class State:
    quiet: bool = False
    verbose: bool = False
    debug: bool = bool(os.environ.get("LWCPL_DEBUG"))


state = State()

Force = Annotated[bool, typer.Option("--force", "-f", help="Overwrite an existing output file.")]
Json = Annotated[bool, typer.Option("--json", help="Print results as JSON on stdout (diagnostics stay on stderr).")]
Quiet = Annotated[bool, typer.Option("--quiet", "-q", help="Print only errors.")]
Verbose = Annotated[bool, typer.Option("--verbose", "-v", help="Print more detail.")]
Seed = Annotated[int, typer.Option("--seed", help="Random seed; same inputs and seed give the same artifacts.")]
Robot = Annotated[str, typer.Option("--robot", help="Robot model: iiwa or panda (or use --urdf).")]
Urdf = Annotated[str | None, typer.Option("--urdf", help="URDF of another robot (needs --tip-frame).")]
TipFrame = Annotated[str | None, typer.Option("--tip-frame", help="Frame that carries the tool (with --urdf).")]
ToolOffset = Annotated[float, typer.Option("--tool-offset", help="Tool point along the tip frame's z axis, metres.")]


def set_verbosity(quiet: bool = False, verbose: bool = False) -> None:
    state.quiet = quiet or state.quiet
    state.verbose = verbose or state.verbose


def info(message: str) -> None:
    """A diagnostic line on stderr (hidden by --quiet)."""
    if not state.quiet:
        stderr.print(message, highlight=False)


def detail(message: str) -> None:
    if state.verbose and not state.quiet:
        stderr.print(message, highlight=False)


def warn(message: str) -> None:
    if not state.quiet:
        stderr.print(f"[yellow]warning:[/yellow] {message}", highlight=False)


def fail(message: str, code: int) -> typer.Exit:
    # plain echo, never wrapped: the error must stay one line for scripts that grep it
    typer.echo(f"lwcpl: error: {message}", err=True)
    return typer.Exit(code)


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"not JSON serialisable: {type(obj)}")


def print_json(obj: Any) -> None:
    sys.stdout.write(json.dumps(obj, indent=2, default=_jsonable) + "\n")


def command(fn: F) -> F:
    """Turn lwcpl errors into one stderr line and their exit code; bugs into exit 70."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        with warnings.catch_warnings():
            warnings.showwarning = _show_warning
            try:
                return fn(*args, **kwargs)
            except (typer.Exit, typer.Abort):
                raise
            except LwcplError as exc:
                if state.debug:
                    traceback.print_exc()
                raise fail(str(exc), exc.exit_code) from None
            except KeyboardInterrupt:
                raise fail("interrupted", 130) from None
            except Exception as exc:  # a bug: say so, keep the traceback behind --debug
                if state.debug:
                    traceback.print_exc()
                raise fail(f"internal error: {type(exc).__name__}: {exc} (rerun with --debug for details)", EXIT_INTERNAL) from None

    return wrapper  # type: ignore[return-value]


def _show_warning(message: Warning | str, category: type[Warning], *_: Any, **__: Any) -> None:
    warn(str(message))
