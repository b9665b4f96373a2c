"""`lwcpl fit-policy` (alias `lwcpl fit`): learn one unconstrained policy from all constraints."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from lwcpl_cli.artifacts.constraints import read_constraints
from lwcpl_cli.artifacts.hdf5 import check_output, provenance
from lwcpl_cli.artifacts.policy import write_policy
from lwcpl_cli.cli import common
from lwcpl_cli.cli import options as opt
from lwcpl_cli.workflow.steps import fit_policy as fit_policy_step
from lwcpl_cli.robots import robot_from_description


@common.command
def fit_policy(
    constraints: Annotated[Path, typer.Argument(help="constraints.h5 from `lwcpl estimate-constraints`.")],
    output: Annotated[Path, typer.Option("--output", "-o", help="policy.h5 to write.")],
    method: opt.Method = "lwcpl",
    regressors: opt.Regressors = "wiping-tilt",
    min_weight: opt.MinWeight = 0.7,
    max_models: opt.MaxModels = 300,
    initial_models: opt.InitialModels = 25,
    width: opt.Width = 2.0,
    ridge: opt.Ridge = 1e-8,
    slope_ridge: opt.SlopeRidge = opt.SLOPE_RIDGE,
    ridge_target: opt.RidgeTarget = "global",
    prior_weight: opt.PriorWeight = 0.0,
    posture_prior: opt.PosturePrior = opt.POSTURE_PRIOR,
    context_radius: opt.ContextRadius = opt.CONTEXT_RADIUS,
    choose_slope_ridge: opt.ChooseSlopeRidge = False,
    exclude: Annotated[list[str] | None, typer.Option("--exclude", help="Hold this demonstration out (repeatable); evaluate uses it.")] = None,
    undetermined: opt.Undetermined = "skip",
    seed: common.Seed = 0,
    force: common.Force = False,
    json_out: common.Json = False,
    quiet: common.Quiet = False,
    verbose: common.Verbose = False,
) -> None:
    """Learn the unconstrained policy π̃(x) from the null-space parts of every demonstration.

    Example: lwcpl fit-policy constraints.h5 -o policy.h5 --exclude demo_07
    """
    common.set_verbosity(quiet, verbose)
    check_output(output, force, inputs=[constraints])
    params = opt.fit_params(method=method, regressors=regressors, min_weight=min_weight, max_models=max_models,
                            initial_models=initial_models, width=width, ridge=ridge,
                            slope_ridge=slope_ridge, ridge_target=ridge_target, prior_weight=prior_weight,
                            choose_slope_ridge=choose_slope_ridge, posture_prior=posture_prior,
                            context_radius=context_radius)
    cs = read_constraints(constraints)
    robot = robot_from_description(cs.robot, where=str(constraints))
    res = fit_policy_step(cs, exclude=exclude or [], robot=robot, undetermined=undetermined, seed=seed, **params)
    write_policy(output, res.policy, force=force, provenance=provenance([constraints], seed=seed))
    p = res.policy
    out = {"output": str(output), "method": method, "regressors": p.regressors, "slope_ridge": p.slope_ridge, "models": p.n_models_,
           "coverage": p.coverage_, "samples": p.n_samples_, "train": res.train, "held_out": res.held_out,
           "left_out": res.left_out}
    if json_out:
        common.print_json(out)
    else:
        common.info(
            f"{method} policy with {p.regressors} regressors: {p.n_models_} local models, coverage {p.coverage_:.3f} "
            f"(min weight {min_weight}), {p.n_samples_} samples from {len(res.train)} demonstrations"
            + (f"; held out: {', '.join(res.held_out)}" if res.held_out else "")
            + (f"; slope ridge {p.slope_ridge:g} (chosen by leave-one-demonstration-out)" if choose_slope_ridge else "")
        )
        common.info(f"wrote {output}")
