"""`lwcpl evaluate`: policy errors (Table II) on held-out demonstrations, with CI gates."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer
from rich.table import Table

from lwcpl_cli.artifacts.policy import read_policy
from lwcpl_cli.artifacts.truth import read_truth
from lwcpl_cli.cli import common
from lwcpl_cli.errors import ArtifactError, GateFailed, UsageError
from lwcpl_cli.metrics import GATES, TRUTH_GATES, failed_gates
from lwcpl_cli.synth.truth import derive_truth
from lwcpl_cli.workflow.steps import Evaluation, evaluate_policy, load_constraints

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
    gates = {"max_nupe": max_nupe, "max_ncpe": max_ncpe, "max_ncce": max_ncce, "max_obs_ncpe": max_obs_ncpe}
    if truth is None and any(gates[k] is not None for k in TRUTH_GATES):
        raise UsageError("--max-nupe/--max-ncpe/--max-ncce need --truth; without ground truth use --max-obs-ncpe")
    pol = read_policy(policy)
    cs = load_constraints(data, lambda robot: check_same_robot(pol.robot.describe(), robot, str(policy), str(data)))
    tr = derive_truth(read_truth(truth)) if truth is not None else None
    ev = evaluate_policy(pol, cs, truth=tr, which=demos)
    failed = failed_gates(ev.pooled, gates)
    if json_out:
        common.print_json(_as_json(ev, gates, failed))
    elif not common.state.quiet:
        common.stdout.print(_table(ev))
    if failed:
        raise GateFailed("; ".join(failed.values()), params=tuple(failed))


ROBOT_KEYS = ("robot", "urdf_sha256", "tip_frame", "joint_names")


def check_same_robot(policy_robot: dict[str, Any], data_robot: dict[str, Any], policy: str, data: str) -> None:
    """ArtifactError (exit 4) unless the policy was learned for the robot of the demonstrations."""
    for key in ROBOT_KEYS:
        a, b = policy_robot.get(key), data_robot.get(key)
        a, b = (list(a) if isinstance(a, list | tuple) else a), (list(b) if isinstance(b, list | tuple) else b)
        if a != b:
            what = {"urdf_sha256": "URDF sha256", "tip_frame": "tip frame", "joint_names": "joints"}.get(key, key)
            raise ArtifactError(f"{policy} was learned for {what} {a!r}, but {data} holds demonstrations of "
                                f"{what} {b!r}; evaluate a policy on demonstrations of its own robot")
    offsets = [np.asarray(r.get("tool_offset", (0.0, 0.0, 0.0)), float).reshape(-1) for r in (policy_robot, data_robot)]
    if offsets[0].shape != offsets[1].shape or not np.allclose(offsets[0], offsets[1], atol=1e-9):
        raise ArtifactError(f"{policy} was learned with tool offset {offsets[0].tolist()} m, but {data} has "
                            f"{offsets[1].tolist()} m; evaluate a policy on demonstrations of its own tool")


def _as_json(ev: Evaluation, gates: dict[str, float | None], failed: dict[str, str]) -> dict[str, Any]:
    return {
        "demos": ev.demos,
        "on_training_data": ev.on_training_data,
        "truth": ev.truth_used,
        "pooled": ev.pooled,
        "per_demo": ev.per_demo,
        "gates": {GATES[k]: {"limit": v, "passed": k not in failed} for k, v in gates.items() if v is not None},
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
