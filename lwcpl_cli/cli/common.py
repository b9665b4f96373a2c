"""Options declared once, output helpers, and the one place errors become exit codes."""

from __future__ import annotations

import contextlib
import functools
import math
import os
import signal
import sys
import threading
import traceback
import warnings
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Annotated, Any, TypeVar, cast

import typer
from rich.console import Console
from typer import _click as click
from typer._click.globals import get_current_context
from typer.core import TyperGroup

from lwcpl_cli.artifacts.hdf5 import json_text
from lwcpl_cli.errors import (
    EXIT_INTERNAL,
    EXIT_SIGINT,
    EXIT_USAGE,
    DataLossError,
    Interrupted,
    LwcplError,
    UsageError,
    default_flag,
    flag_text,
)
from lwcpl_cli.outputs import same_file

F = TypeVar("F", bound=Callable[..., Any])

def _console(stderr: bool = False) -> Console:
    """A rich console; when the stream is not a terminal (a pipe, a CI log) and COLUMNS is not
    set, tables get the width they need instead of being cut to 80 columns."""
    console = Console(stderr=stderr, soft_wrap=True)
    if not console.is_terminal and "COLUMNS" not in os.environ:
        console = Console(stderr=stderr, soft_wrap=True, width=_PIPE_WIDTH)
    return console


_PIPE_WIDTH = 4096
stdout = _console()
stderr = _console(stderr=True)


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
Robot = Annotated[str, typer.Option("--robot", help="Robot model: iiwa, panda, kinova, tiago, ur5, ur10, xarm7 or z1 (`lwcpl info --robots`), or use --urdf.")]
Urdf = Annotated[str | None, typer.Option("--urdf", help="URDF of another robot (needs --tip-frame).")]
TipFrame = Annotated[str | None, typer.Option("--tip-frame", help="Frame that carries the tool (with --urdf).")]
ToolOffset = Annotated[float, typer.Option("--tool-offset", help="Tool point along the tip frame's z axis, metres.")]
ConstraintModel = Annotated[str, typer.Option("--model", help="Constraint model: auto (both, keep the better; default), closed-form (the paper's SVD of H) or surface (eq. 25 fitted directly: the normal and a b family).")]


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


def print_json(obj: Any) -> None:
    sys.stdout.write(json_text(obj) + "\n")


# names of the parameters that are outputs; every other path parameter is an input
OUTPUT_PARAMS = ("output", "out", "mcap", "plot")


def _param_flags() -> dict[str, str]:
    ctx = get_current_context(silent=True)
    if ctx is None:
        return {}
    return {p.name: (p.opts[0] if p.opts else p.name) for p in ctx.command.params if p.name}


def flag_of(param: str) -> str:
    """The flag a user gives for the library parameter ``param`` (``rank`` -> ``--rank``): the
    running command's own option of that name, else the errors.FLAGS table / ``--name``."""
    return _param_flags().get(param) or default_flag(param)


def cli_message(message: str, params: tuple[str, ...] | list[str] = ()) -> str:
    """A library message as the CLI says it: each parameter it names as its flag."""
    return flag_text(message, params, flag_of)


def error_text(exc: LwcplError) -> str:
    return cli_message(str(exc), exc.params)


def check_options(kwargs: dict[str, Any]) -> None:
    """Checks every command gets: finite numbers, and no output that is an input or another output."""
    flags = _param_flags()
    for name, value in kwargs.items():
        values = value if isinstance(value, list | tuple) else [value]
        for v in values:
            if isinstance(v, float) and not math.isfinite(v):
                raise UsageError(f"{flags.get(name, '--' + name.replace('_', '-'))} must be a finite number, got {v}")
    outputs = {n: Path(v) for n, v in kwargs.items() if n in OUTPUT_PARAMS and isinstance(v, Path)}
    folder = outputs.get("out")  # --out is a folder in every command (pipeline, synth, benchmark)
    if folder is not None and folder.exists() and not folder.is_dir():
        raise UsageError(f"{flags.get('out', '--out')} {folder} is a file; name a folder for the outputs")
    inputs: list[Path] = []
    for n, v in kwargs.items():
        if n in OUTPUT_PARAMS:
            continue
        inputs.extend(p for p in (v if isinstance(v, list | tuple) else [v]) if isinstance(p, Path))
    seen: list[tuple[str, Path]] = []
    for n, out in outputs.items():
        same = same_file(out, inputs)
        if same is not None and not out.is_dir():
            raise UsageError(f"output {out} ({flags.get(n, n)}) is the input {same}; name another output file")
        for m, other in seen:
            if out.resolve() == other.resolve():
                raise UsageError(f"{flags.get(n, n)} and {flags.get(m, m)} name the same file {out}")
        seen.append((n, out))


def command(fn: F) -> F:
    """Turn lwcpl errors into one stderr line and their exit code; bugs into exit 70.

    SIGTERM unwinds like Ctrl-C (temporary files are removed by the writers' ``finally``) and
    exits 143; SIGINT exits 130.
    """

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        with warnings.catch_warnings(), _sigterm_raises():
            warnings.showwarning = _show_warning
            try:
                check_options(kwargs)
                return fn(*args, **kwargs)
            except (typer.Exit, typer.Abort):
                raise
            except DataLossError as exc:  # completed: what was lost is a warning, not an error
                for line in exc.lines:
                    warn(line)
                raise typer.Exit(exc.exit_code) from None
            except LwcplError as exc:
                if state.debug:
                    traceback.print_exc()
                raise fail(error_text(exc), exc.exit_code) from None
            except Interrupted as exc:
                raise fail(str(exc), exc.exit_code) from None
            except KeyboardInterrupt:
                raise fail("interrupted by SIGINT", EXIT_SIGINT) from None
            except Exception as exc:  # a bug: say so, keep the traceback behind --debug
                if state.debug:
                    traceback.print_exc()
                raise fail(f"internal error: {type(exc).__name__}: {_one_line(str(exc))} (rerun with --debug for details)", EXIT_INTERNAL) from None

    return cast(F, wrapper)  # functools.wraps keeps fn's signature, which typer reads


def _one_line(text: str) -> str:
    return " ".join(text.split())


@contextlib.contextmanager
def _sigterm_raises() -> Iterator[None]:
    """While a command runs, SIGTERM raises Interrupted (so ``finally`` blocks clean up)."""
    if threading.current_thread() is not threading.main_thread() or signal.getsignal(signal.SIGTERM) is signal.SIG_IGN:
        yield
        return

    def handler(signum: int, frame: Any) -> None:
        raise Interrupted(signum)

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


class Group(TyperGroup):
    """The root command: click's usage errors (bad option value, unknown option, missing
    argument, a Path check) become one ``lwcpl: error: ...`` line and exit 2, like every
    other error; this is the one place besides :func:`command` where errors become codes."""

    def main(self, args: Sequence[str] | None = None, prog_name: str | None = None, complete_var: str | None = None,
             standalone_mode: bool = True, windows_expand_args: bool = True, **extra: Any) -> Any:
        try:
            with _sigterm_raises():
                rv = super().main(args=args, prog_name=prog_name, complete_var=complete_var, standalone_mode=False,
                                 windows_expand_args=windows_expand_args, **extra)
        except Interrupted as exc:  # outside a command's body (parsing, exiting)
            typer.echo(f"lwcpl: error: {exc}", err=True)
            code = exc.exit_code
        except click.exceptions.NoArgsIsHelpError as exc:  # `lwcpl` alone: the help (already printed)
            if exc.format_message().strip():
                typer.echo(exc.format_message(), err=True)
            code = EXIT_USAGE
        except click.exceptions.UsageError as exc:
            code = _usage_line(exc)
        except click.exceptions.ClickException as exc:  # FileError and friends
            typer.echo(f"lwcpl: error: {_one_line(exc.format_message())}", err=True)
            code = EXIT_USAGE
        except typer.Abort:
            typer.echo("lwcpl: error: interrupted by SIGINT", err=True)
            code = EXIT_SIGINT
        else:
            code = rv if isinstance(rv, int) else 0
        if not standalone_mode:
            return code
        sys.exit(code)


def _usage_line(exc: click.exceptions.UsageError) -> int:
    message = _one_line(exc.format_message()).rstrip(".")
    message = message[:1].lower() + message[1:]
    ctx = exc.ctx
    hint = f" (see {ctx.command_path} --help)" if ctx is not None else ""
    typer.echo(f"lwcpl: error: {message}{hint}", err=True)
    return EXIT_USAGE


def _show_warning(message: Warning | str, category: type[Warning], *_: Any, **__: Any) -> None:
    warn(str(message))
