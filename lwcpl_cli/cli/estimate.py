"""`lwcpl estimate-constraints`: closed-form constraint of every demonstration."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table

from lwcpl_cli.artifacts.constraints import write_constraints
from lwcpl_cli.artifacts.dataset import read_dataset
from lwcpl_cli.artifacts.hdf5 import check_output, provenance
from lwcpl_cli.cli import common
from lwcpl_cli.cli import options as opt
from lwcpl_cli.constraint_models import check_model
from lwcpl_cli.constraints import check_trim
from lwcpl_cli.errors import DataLossError
from lwcpl_cli.ingest.report import Failure
from lwcpl_cli.workflow.steps import estimate_dataset, summarise_constraints
from lwcpl_cli.robots import robot_from_description


@common.command
def estimate_constraints(
    dataset: Annotated[Path, typer.Argument(help="dataset.h5 written by `lwcpl ingest` or `lwcpl synth`.")],
    output: Annotated[Path, typer.Option("--output", "-o", help="constraints.h5 to write.")],
    rank: Annotated[int | None, typer.Option("--rank", help="Number of constraints s (default: automatic, at the largest relative gap of the singular values; 0: no constraint).")] = None,
    model: common.ConstraintModel = "auto",
    phi_b: opt.PhiB = "flat",
    svd: opt.Svd = "svd",
    trim: opt.Trim = 0.05,
    keep_going: opt.KeepGoingDemos = False,
    dask: opt.Dask = None,
    force: common.Force = False,
    json_out: common.Json = False,
    quiet: common.Quiet = False,
    verbose: common.Verbose = False,
) -> None:
    """Estimate each demonstration's constraint A(x)u = b(x) — by the closed form (SVD of H), by eq. 25's surface model, or the better of the two — and split every action into task and null-space parts.

    Example: lwcpl estimate-constraints dataset.h5 -o constraints.h5 --model auto
    """
    common.set_verbosity(quiet, verbose)
    check_output(output, force)
    check_trim(trim)  # before reading the dataset
    check_model(model)
    ds = read_dataset(dataset)
    robot = robot_from_description(ds.robot, where=str(dataset))
    failures: list[Failure] | None = [] if keep_going else None
    with opt.task_runner(dask) as runner:
        cs = estimate_dataset(ds, rank=rank, phi_b=phi_b, method=svd, trim=trim, model=model, robot=robot,
                              progress=lambda n: common.detail(f"estimating {n}"), failures=failures, runner=runner,
                              keep_states=False)  # only the artifact is written: the tool states need not travel
    write_constraints(output, cs, force=force, provenance=provenance([dataset]))
    rows = summarise_constraints(cs)
    for r in rows:
        for w in r["warnings"]:
            common.warn(f"{r['demo']}: {w}")
        for n in r["notes"]:
            common.detail(f"{r['demo']}: {n}")
    if json_out:
        common.print_json({"output": str(output), "demos": rows, "failed": [f.as_dict() | {"error": common.cli_message(f.error, f.params)} for f in failures or []]})
    elif not common.state.quiet:
        common.stdout.print(_table(rows))
        common.info(f"wrote {output}")
    if failures:
        for f in failures:
            common.warn(f"skipped demonstration {f.source} (exit {f.exit_code}): {common.cli_message(f.error, f.params)}")
        common.warn(f"--keep-going: {len(failures)} of {len(ds.demos)} demonstrations failed and were skipped")
        raise DataLossError([])


def _table(rows: list[dict[str, Any]]) -> Table:
    t = Table(title="constraint estimates")
    for col in ("demo", "samples", "trimmed", "model", "b family", "s", "gap", "halves ΔÑ", "normal", "∠ circle",
                "warnings"):
        t.add_column(col, justify="left" if col in ("demo", "model", "b family", "normal", "warnings") else "right")
    for r in rows:
        stab = "–" if r["stability"] is None else f"{r['stability']:.2g}"
        normal = "–" if r["normal"] is None else "[" + ", ".join(f"{x:+.3f}" for x in r["normal"]) + "]"
        angle = "–" if r["normal_vs_circle_deg"] is None else f"{r['normal_vs_circle_deg']:.2f}°"
        t.add_row(r["demo"], str(r["samples"]), str(r["trimmed"]), r["model"], r["surface_family"] or "–", str(r["rank"]),
                  f"{r['gap_ratio']:.3g}", stab, normal, angle, str(len(r["warnings"])) if r["warnings"] else "")
    t.caption = ("model: the one kept (auto keeps the closed form only when the surface model (eq. 25) predicts held-out "
                 "samples clearly worse; none: no constraint). halves ΔÑ: largest |Ñ| difference between the estimates "
                 "from two interleaved halves of the samples (above 0.1 the demonstration does not determine its "
                 "constraint). ∠ circle: the estimated normal against the ingest circle's plane normal")
    return t
