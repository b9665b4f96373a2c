"""`lwcpl evaluate`: policy errors (Table II) on held-out demonstrations, with CI gates."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table

from lwcpl_cli.artifacts.constraints import ConstraintSet, read_constraints
from lwcpl_cli.artifacts.dataset import read_dataset
from lwcpl_cli.artifacts.hdf5 import artifact_kind
from lwcpl_cli.artifacts.policy import read_policy
from lwcpl_cli.cli import common
from lwcpl_cli.errors import ArtifactError, GateFailed, UsageError
from lwcpl_cli.learning import Evaluation, estimate_dataset, evaluate_policy

GATES = {"nUPE": "--max-nupe", "nCPE": "--max-ncpe", "nCCE": "--max-ncce", "obs_nCPE": "--max-obs-ncpe"}


@common.command
def evaluate(
    policy: Annotated[Path, typer.Argument(help="policy.h5 from `lwcpl fit-policy`.")],
    data: Annotated[Path, typer.Argument(help="constraints.h5 (or a dataset.h5, estimated on the fly).")],
    truth: Annotated[Path | None, typer.Option("--truth", help="Ground truth (truth.h5 from `lwcpl synth`) for nUPE/nCPE/nCCE.")] = None,
    demos: Annotated[str | None, typer.Option("--demos", help="held-out (default), all, or a comma-separated list.")] = None,
    max_nupe: Annotated[float | None, typer.Option("--max-nupe", help="Exit 1 if nUPE exceeds this (needs --truth).")] = None,
    max_ncpe: Annotated[float | None, typer.Option("--max-ncpe", help="Exit 1 if nCPE exceeds this (needs --truth).")] = None,
    max_ncce: Annotated[float | None, typer.Option("--max-ncce", help="Exit 1 if nCCE exceeds this (needs --truth).")] = None,
    max_obs_ncpe: Annotated[float | None, typer.Option("--max-obs-ncpe", help="Exit 1 if the observed nCPE (no truth needed) exceeds this.")] = None,
    json_out: common.Json = False,
    quiet: common.Quiet = False,
    verbose: common.Verbose = False,
) -> None:
    """Judge a policy: nUPE, nCPE, nCCE against ground truth, and observed errors without it.

    Example: lwcpl evaluate policy.h5 constraints.h5 --truth sample_logs/truth.h5 --max-nupe 0.05
    """
    common.set_verbosity(quiet, verbose)
    limits = {"nUPE": max_nupe, "nCPE": max_ncpe, "nCCE": max_ncce, "obs_nCPE": max_obs_ncpe}
    if truth is None and any(limits[k] is not None for k in ("nUPE", "nCPE", "nCCE")):
        raise UsageError("--max-nupe/--max-ncpe/--max-ncce need --truth; without ground truth use --max-obs-ncpe")
    pol = read_policy(policy)
    cs = _load_data(data)
    tr = _load_truth(truth) if truth is not None else None
    ev = evaluate_policy(pol, cs, truth=tr, which=demos)
    failed = {k: (ev.pooled[k], lim) for k, lim in limits.items() if lim is not None and ev.pooled[k] > lim}
    if json_out:
        common.print_json(_as_json(ev, limits, failed))
    elif not common.state.quiet:
        common.stdout.print(_table(ev))
    if failed:
        raise GateFailed("; ".join(f"{k} = {v:.4g} exceeds {GATES[k]} {lim:g}" for k, (v, lim) in failed.items()))


def _load_data(path: Path) -> ConstraintSet:
    kind = artifact_kind(path)
    if kind == "lwcpl.constraints":
        return read_constraints(path)
    if kind == "lwcpl.dataset":
        return estimate_dataset(read_dataset(path))
    raise ArtifactError(f"{path} is {'a ' + kind if kind else 'not an lwcpl'} artifact; expected constraints.h5 or dataset.h5")


def _load_truth(path: Path) -> Any:
    from lwcpl_cli.artifacts.truth import read_truth

    return read_truth(path)


def _as_json(ev: Evaluation, limits: dict[str, float | None], failed: dict[str, Any]) -> dict[str, Any]:
    return {
        "demos": ev.demos,
        "on_training_data": ev.on_training_data,
        "truth": ev.truth_used,
        "pooled": ev.pooled,
        "per_demo": ev.per_demo,
        "gates": {k: {"limit": v, "passed": k not in failed} for k, v in limits.items() if v is not None},
    }


def _table(ev: Evaluation) -> Table:
    keys = list(ev.pooled)
    t = Table(title="policy errors" + (" (on training data)" if ev.on_training_data else " (held out)"))
    t.add_column("demo")
    for k in keys:
        t.add_column(k, justify="right")
    for name, m in ev.per_demo.items():
        t.add_row(name, *(f"{m[k]:.4g}" for k in keys))
    t.add_row("[bold]all[/bold]", *(f"[bold]{ev.pooled[k]:.4g}[/bold]" for k in keys))
    return t
