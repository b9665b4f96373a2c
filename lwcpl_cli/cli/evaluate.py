"""`lwcpl evaluate`: policy errors (Table II) on held-out demonstrations, with CI gates."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer
from rich.table import Table

from lwcpl_cli.artifacts.constraints import ConstraintSet, read_constraints
from lwcpl_cli.artifacts.dataset import read_dataset
from lwcpl_cli.artifacts.hdf5 import artifact_kind
from lwcpl_cli.artifacts.policy import read_policy
from lwcpl_cli.cli import common
from lwcpl_cli.errors import ArtifactError, GateFailed, UsageError
from lwcpl_cli.workflow.steps import Evaluation, estimate_dataset, evaluate_policy
from lwcpl_cli.robots import robot_from_description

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
    cs = _load_data(data, lambda robot: check_same_robot(pol.robot.describe(), robot, str(policy), str(data)))
    tr = _load_truth(truth) if truth is not None else None
    ev = evaluate_policy(pol, cs, truth=tr, which=demos)
    # any metric that is not a finite number fails every gate (NaN > limit is false)
    bad = [k for k, v in ev.pooled.items() if not math.isfinite(v)]
    failed = {k: (ev.pooled[k], lim) for k, lim in limits.items() if lim is not None and (bad or ev.pooled[k] > lim)}
    if json_out:
        common.print_json(_as_json(ev, limits, failed))
    elif not common.state.quiet:
        common.stdout.print(_table(ev))
    if failed:
        raise GateFailed("; ".join(_gate_text(k, v, lim, bad) for k, (v, lim) in failed.items()))


def _gate_text(key: str, value: float, limit: float, bad: list[str]) -> str:
    if not math.isfinite(value):
        return f"{key} is {value} (not a finite number), which fails {GATES[key]} {limit:g}"
    if value <= limit:
        return f"{key} = {value:.4g} is within {GATES[key]} {limit:g}, but {', '.join(bad)} is not a finite number"
    return f"{key} = {value:.4g} exceeds {GATES[key]} {limit:g}"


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
    if offsets[0].shape != offsets[1].shape or not np.allclose(*offsets, atol=1e-9):
        raise ArtifactError(f"{policy} was learned with tool offset {offsets[0].tolist()} m, but {data} has "
                            f"{offsets[1].tolist()} m; evaluate a policy on demonstrations of its own tool")


def _load_data(path: Path, check_robot: Callable[[dict[str, Any]], None]) -> ConstraintSet:
    kind = artifact_kind(path)
    if kind == "lwcpl.constraints":
        cs = read_constraints(path)
        check_robot(cs.robot)
        return cs
    if kind == "lwcpl.dataset":
        ds = read_dataset(path)
        check_robot(ds.robot)  # before the estimate, which would take the robot as given
        return estimate_dataset(ds, robot=robot_from_description(ds.robot, where=str(path)))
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
