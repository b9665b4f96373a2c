"""`lwcpl pipeline LOGS... --out DIR`: the whole method, one command, one report."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn
from rich.table import Table

from lwcpl_cli.cli import common
from lwcpl_cli.cli import options as opt
from lwcpl_cli.constraint_models import check_model
from lwcpl_cli.constraints import check_trim
from lwcpl_cli.errors import DataLossError
from lwcpl_cli.workflow.steps import check_undetermined

if TYPE_CHECKING:  # the one-shot run loads the simulator and ingest: only when the command runs
    from lwcpl_cli.workflow.one_shot import PipelineResult


@common.command
def pipeline(
    logs: Annotated[list[Path], typer.Argument(help="Logs, or folders of logs (e.g. sample_logs/).", show_default=False)],
    out: Annotated[Path, typer.Option("--out", help="Folder for every artifact and the report.", show_default=False)],
    holdout: Annotated[list[str] | None, typer.Option("--holdout", help="Demonstration kept out of fitting (repeatable; default: the last).")] = None,
    truth: Annotated[Path | None, typer.Option("--truth", help="Ground truth for nUPE/nCPE/nCCE (default: truth.h5 beside the logs).")] = None,
    joint_topic: opt.JointTopic = None,
    wrench_topic: opt.WrenchTopic = None,
    wrench_log: opt.WrenchLog = None,
    start: opt.Start = None,
    end: opt.End = None,
    time_source: opt.TimeSource = "log",
    robot: common.Robot = "iiwa",
    urdf: common.Urdf = None,
    tip_frame: common.TipFrame = None,
    tool_offset: opt.ToolOffset = None,
    joint_map: opt.JointMap = None,
    rate: opt.Rate = None,
    smooth: opt.Smooth = 0.15,
    contact_force: opt.ContactForce = None,
    crop: opt.Crop = True,
    circle: opt.Circle = True,
    split: opt.Split = False,
    min_laps: opt.MinLaps = 0.5,
    segments: opt.Segments = "all",
    velocity: opt.Velocity = "auto",
    keep_going: opt.KeepGoingRun = False,
    phi_b: opt.PhiB = "flat",
    rank: Annotated[int | None, typer.Option("--rank", help="Constraints per demonstration (default: automatic; 0: none).")] = None,
    model: common.ConstraintModel = "auto",
    svd: opt.Svd = "svd",
    trim: opt.Trim = 0.05,
    undetermined: opt.Undetermined = "skip",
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
    simulate: Annotated[bool, typer.Option("--simulate/--no-simulate", help="Replay the policy in PyBullet (flat unseen orientation and a cylinder).")] = True,
    sim_duration: Annotated[float, typer.Option("--sim-duration", help="Simulated seconds per surface.")] = 8.0,
    gif: Annotated[bool, typer.Option("--gif/--no-gif", help="Render the held-out replay as sim_flat.gif for the report (≈1 s).")] = True,
    dask: opt.Dask = None,
    seed: common.Seed = 0,
    force: common.Force = False,
    json_out: common.Json = False,
    quiet: common.Quiet = False,
    verbose: common.Verbose = False,
) -> None:
    """Run ingest → estimate-constraints → fit-policy → evaluate → simulate and write DIR/report.md.

    Example: lwcpl pipeline sample_logs/ --out runs/demo
    """
    common.set_verbosity(quiet, verbose)
    # the whole method's back end (the simulator, the report) is loaded by this command only,
    # like every command's, so that `lwcpl --help` stays fast
    from lwcpl_cli.workflow.one_shot import STEPS, PipelineOptions, run_pipeline

    check_model(model)  # before any work or folder
    check_trim(trim)
    ingest = opt.ingest_options(
        joint_topic=joint_topic, wrench_topic=wrench_topic, start=start, end=end, time_source=time_source, rate=rate,
        smooth=smooth, contact_force=contact_force, crop=crop, circle=circle, split=split, min_laps=min_laps, segments=segments,
        velocity=velocity, keep_going=keep_going, joint_map=joint_map, wrench_log=wrench_log,
    )
    model_robot = opt.robot_model(robot, urdf, tip_frame, tool_offset)
    check_undetermined(undetermined)
    fit = opt.fit_params(method=method, regressors=regressors, min_weight=min_weight, max_models=max_models,
                         initial_models=initial_models, width=width, ridge=ridge,
                         slope_ridge=slope_ridge, ridge_target=ridge_target, prior_weight=prior_weight,
                         choose_slope_ridge=choose_slope_ridge, posture_prior=posture_prior,
                         context_radius=context_radius)
    opts = PipelineOptions(holdout=holdout, truth=truth, phi_b=phi_b, rank=rank, model=model, svd=svd, trim=trim,
                           undetermined=undetermined, keep_going=keep_going,
                           ingest=ingest, robot=model_robot, method=method, regressors=regressors, fit=fit, seed=seed,
                           simulate=simulate, sim_duration=sim_duration, gif=gif, force=force)
    columns = (SpinnerColumn(), TextColumn("{task.description}"), TimeElapsedColumn())
    with Progress(*columns, console=common.stderr, disable=common.state.quiet or not common.stderr.is_terminal) as bar:
        tasks = {s: bar.add_task(f"[dim]{s}", total=1, start=False) for s in STEPS}

        def hook(step: str, status: str) -> None:
            t = tasks[step]
            if status == "start":
                bar.start_task(t)
                bar.update(t, description=step)
            else:
                bar.update(t, completed=1, description=f"[green]{step}" if status == "done" else f"[dim]{step} (skipped)")
                bar.stop_task(t)

        with opt.task_runner(dask, bar) as runner:
            opts.runner = runner
            res = run_pipeline(logs, out, opts, hook)
    if json_out:
        common.print_json({"out": str(out), "files": {k: str(v) for k, v in res.files.items()}, "figures": res.figures})
    elif not common.state.quiet:
        _summary(res)
    if res.data_loss:
        raise DataLossError(list(res.data_loss))


def _summary(res: PipelineResult) -> None:
    figs = res.figures
    t = Table(title=f"lwcpl pipeline → {res.out}/report.md")
    t.add_column("figure")
    t.add_column("value", justify="right")
    for k, v in figs["evaluation"]["pooled"].items():
        t.add_row(f"held out {k}", f"{v:.4g}")
    for kind, m in figs.get("simulation", {}).items():
        t.add_row(f"{kind}: contact / alignment", f"{100 * m['contact_fraction']:.1f} % / {m['alignment_mean_deg']:.2f}°")
        t.add_row(f"{kind}: force / radius", f"{m['force_mean']:.2f} N / {100 * m['circle_radius']:.2f} cm")
    common.stdout.print(t)
