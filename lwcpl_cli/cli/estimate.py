"""`lwcpl estimate-constraints`: closed-form constraint of every demonstration."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table

from lwcpl_cli.artifacts.constraints import ConstraintSet, write_constraints
from lwcpl_cli.artifacts.dataset import read_dataset
from lwcpl_cli.artifacts.hdf5 import check_output, provenance
from lwcpl_cli.cli import common
from lwcpl_cli.errors import UsageError
from lwcpl_cli.learning import estimate_dataset


@common.command
def estimate_constraints(
    dataset: Annotated[Path, typer.Argument(help="dataset.h5 written by `lwcpl ingest` or `lwcpl synth`.")],
    output: Annotated[Path, typer.Option("--output", "-o", help="constraints.h5 to write.")],
    rank: Annotated[int | None, typer.Option("--rank", help="Number of constraints s (default: automatic, at the largest relative gap of the singular values).")] = None,
    phi_b: Annotated[str, typer.Option("--phi-b", help="Φ_b regressors: flat, or flat+quadratic (adds q_i q_j, for human demonstrations).")] = "flat",
    svd: Annotated[str, typer.Option("--svd", help="svd (economy SVD of Hᵀ, accurate) or gram (eigh of H Hᵀ, faster).")] = "svd",
    trim: Annotated[float, typer.Option("--trim", help="Largest fraction of samples dropped as task outliers (touch-down, lift-off); 0 keeps all.")] = 0.05,
    force: common.Force = False,
    json_out: common.Json = False,
    quiet: common.Quiet = False,
    verbose: common.Verbose = False,
) -> None:
    """Estimate each demonstration's constraint A(x)u = b(x) in closed form (SVD of H) and split every action into task and null-space parts.

    Example: lwcpl estimate-constraints dataset.h5 -o constraints.h5
    """
    common.set_verbosity(quiet, verbose)
    check_output(output, force)
    ds = read_dataset(dataset)
    if not 0.0 <= trim < 0.5:
        raise UsageError(f"--trim must be in [0, 0.5), got {trim}")
    cs = estimate_dataset(ds, rank=rank, phi_b=phi_b, method=svd, trim=trim, progress=lambda n: common.detail(f"estimating {n}"))
    write_constraints(output, cs, force=force, provenance=provenance([dataset]))
    rows = summary(cs)
    for r in rows:
        for w in r["warnings"]:
            common.warn(f"{r['demo']}: {w}")
        for n in r["notes"]:
            common.detail(f"{r['demo']}: {n}")
    if json_out:
        common.print_json({"output": str(output), "demos": rows})
    elif not common.state.quiet:
        common.stdout.print(_table(rows))
        common.info(f"wrote {output}")


def summary(cs: ConstraintSet) -> list[dict[str, Any]]:
    rows = []
    for d in cs.demos:
        e = d.estimate
        sv = e.singular_values
        w, s = len(sv), e.rank
        rows.append({
            "demo": d.name,
            "samples": int(d.q.shape[0]),
            "trimmed": e.trimmed,
            "w": w,
            "rank": s,
            "s_auto": e.diagnosis.s_auto,
            "gap_ratio": e.diagnosis.gap_ratio,
            "sigma_above_cut": float(sv[w - s - 1]),
            "sigma_below_cut": float(sv[w - s]),
            "sigma_min": float(sv[-1]),
            "singular_values": sv.tolist(),
            "stability": e.diagnosis.stability,
            "w_a_min": e.diagnosis.w_a_min,
            "warnings": list(e.warnings),
            "notes": list(e.diagnosis.notes),
        })
    return rows


def _table(rows: list[dict[str, Any]]) -> Table:
    t = Table(title="constraint estimates (closed form)")
    for col in ("demo", "samples", "trimmed", "w", "s", "auto s", "σ above cut", "σ below cut", "σ min", "gap",
                "halves ΔÑ", "warnings"):
        t.add_column(col, justify="left" if col in ("demo", "warnings") else "right")
    for r in rows:
        stab = "–" if r["stability"] is None else f"{r['stability']:.2g}"
        t.add_row(r["demo"], str(r["samples"]), str(r["trimmed"]), str(r["w"]), str(r["rank"]), str(r["s_auto"]),
                  f"{r['sigma_above_cut']:.3g}", f"{r['sigma_below_cut']:.3g}", f"{r['sigma_min']:.3g}",
                  f"{r['gap_ratio']:.3g}", stab, str(len(r["warnings"])) if r["warnings"] else "")
    t.caption = ("halves ΔÑ: largest |Ñ| difference between the estimates from two interleaved halves of the "
                 "samples; above 0.1 the demonstration does not determine its constraint")
    return t
