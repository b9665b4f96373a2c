"""`lwcpl view ARTIFACT -o demo.mcap`: one demonstration as a Foxglove scene."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from lwcpl_cli.cli import common


@common.command
def view(
    artifact: Annotated[Path, typer.Argument(help="dataset.h5 (from `lwcpl ingest`) or constraints.h5 (from `lwcpl estimate-constraints`).")],
    output: Annotated[Path, typer.Option("--output", "-o", help="MCAP to write (open it in Foxglove with docs/foxglove-layout.json).", show_default=False)],
    demo: Annotated[str | None, typer.Option("--demo", help="Demonstration to show (default: the first).")] = None,
    force: common.Force = False,
    json_out: common.Json = False,
    quiet: common.Quiet = False,
    verbose: common.Verbose = False,
) -> None:
    """Write one demonstration as a Foxglove scene: robot, TF tree, tool path, fitted circle and plane.

    Example: lwcpl view dataset.h5 -o demo.mcap --demo wipe_03

    From a constraints artifact the estimated constraint's normal is drawn too when the artifact records one (a demo's `normal`, or the surface model's `surface_normal`).

    Exit codes: 2 no such demonstration, 4 not a dataset or constraints artifact, 5 the output exists.
    """
    from lwcpl_cli.view import write_demo_mcap

    common.set_verbosity(quiet, verbose)
    out, v = write_demo_mcap(artifact, output, demo=demo, force=force)
    if json_out:
        common.print_json({"output": str(out), "demo": v.name, "kind": v.kind, "samples": int(v.t.shape[0]),
                           "constraint_normal": v.normal, "constraint_normal_from": v.normal_source or None,
                           "constraint_offset": v.offset, "model": v.model or None, "demos": v.names})
        return
    drawn = "fitted circle and plane" if v.circle is not None else "no fitted circle"
    if v.normal is not None:
        drawn += f", estimated constraint normal ({v.normal_source}" + (f", model {v.model})" if v.model else ")")
    common.info(f"wrote {out}: {v.name} ({v.t.shape[0]} samples, {v.t[-1] - v.t[0]:.1f} s; {drawn})")
