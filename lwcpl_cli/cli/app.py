"""The ``lwcpl`` application: one module per command, joined here."""

from __future__ import annotations

from typing import Annotated

import typer

from lwcpl_cli import __version__
from lwcpl_cli.cli import common

app = typer.Typer(
    name="lwcpl",
    help=(
        "Learn surface-task policies (wiping, polishing, writing) from robot demonstrations "
        "and replay them on unseen surfaces (LWCPL).\n\n"
        "Pipeline: ingest → estimate-constraints → fit-policy → evaluate → simulate; "
        "or all at once with `lwcpl pipeline sample_logs/ --out runs/demo`."
    ),
    no_args_is_help=True,
    add_completion=True,
    pretty_exceptions_enable=False,
    rich_markup_mode="rich",
    cls=common.Group,
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"lwcpl {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    quiet: common.Quiet = False,
    verbose: common.Verbose = False,
    debug: Annotated[bool, typer.Option("--debug", help="Show tracebacks for errors.")] = False,
    version: Annotated[bool, typer.Option("--version", callback=_version, is_eager=True, help="Print the version.")] = False,
) -> None:
    # a fresh state per invocation (tests and the pipeline run many in one process)
    common.state.quiet, common.state.verbose = quiet, verbose
    common.state.debug = debug or bool(common.os.environ.get("LWCPL_DEBUG"))


def _register() -> None:
    # imported here so that `lwcpl --help` stays fast and each module owns its command
    from lwcpl_cli.cli import benchmark, estimate, evaluate, fit, info, ingest, pipeline, simulate, synth, view

    app.command("info")(info.info)
    app.command("ingest")(ingest.ingest)
    app.command("estimate-constraints")(estimate.estimate_constraints)
    app.command("fit-policy")(fit.fit_policy)
    app.command("fit", help="Alias of fit-policy.")(fit.fit_policy)
    app.command("evaluate")(evaluate.evaluate)
    app.command("simulate")(simulate.simulate)
    app.command("synth")(synth.synth)
    app.command("benchmark")(benchmark.benchmark)
    app.command("pipeline")(pipeline.pipeline)
    app.command("view")(view.view)


_register()


def main() -> None:
    app()
