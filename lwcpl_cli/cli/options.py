"""Options that several commands take, declared once: ingest's, the robot's, the estimate's and the fit's.

`lwcpl ingest` and `lwcpl pipeline` take the same ingest and robot options,
`estimate-constraints` and `pipeline` the same estimate options, and `fit-policy` and
`pipeline` the same fit options, from these declarations, so a flag means the same
everywhere and its help is written once.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from typing import Annotated, Any

import typer

from lwcpl_cli.distributed import Counts, Runner
from lwcpl_cli.ingest.log_ingest import IngestOptions
from lwcpl_cli.context_radius import CONTEXT_RADIUS
from lwcpl_cli.locally_weighted import POSTURE_PRIOR, SLOPE_RIDGE, LocallyWeightedPolicy
from lwcpl_cli.robots import Robot, load_robot

JointTopic = Annotated[list[str] | None, typer.Option("--joint-topic", metavar="TOPIC", help="JointState topic (default: the only one). Repeat it for joints split over several topics: merged by joint name on a common time grid; a joint on two topics is taken from the first only when both agree to 1e-3 rad, else refused (exit 2).", show_default=False)]
WrenchTopic = Annotated[str | None, typer.Option("--wrench-topic", help="WrenchStamped topic (default: the only one, if any).")]
Start = Annotated[float | None, typer.Option("--start", help="Window start: seconds from the first message, or absolute ns.")]
End = Annotated[float | None, typer.Option("--end", help="Window end: seconds from the first message, or absolute ns.")]
TimeSource = Annotated[str, typer.Option("--time-source", help="Time of a sample: log (recorder) or header (stamp).")]
ToolOffset = Annotated[float | None, typer.Option("--tool-offset", help="Tool point along the tip frame's z axis, metres (default: 0.10 for a named robot, 0 with --urdf).", show_default=False)]
JointMap = Annotated[str | None, typer.Option("--joint-map", help="Rename log joints: old=new,... (a key may be a prefix: fr3_=panda_).", show_default=False)]
Rate = Annotated[float | None, typer.Option("--rate", help="Uniform resampling rate, Hz (default: the log's own median rate, at most 100 Hz; above the log's rate it upsamples, with a warning; at least 10 Hz).", show_default=False)]
Smooth = Annotated[float, typer.Option("--smooth", help="Savitzky–Golay window, seconds (0: none).")]
ContactForce = Annotated[float | None, typer.Option("--contact-force", help="Contact when f_z exceeds this, N (default: automatic).")]
Crop = Annotated[bool, typer.Option("--crop/--no-crop", help="Crop to the in-contact moving part.")]
Circle = Annotated[bool, typer.Option("--circle/--no-circle", help="Fit (and require) a circular tool path.")]
Split = Annotated[bool, typer.Option("--split", help="One demonstration per constant-constraint segment (windowed SVD) instead of per log.")]
MinLaps = Annotated[float, typer.Option("--min-laps", help="Refuse a circle fit on fewer laps than this.")]
Segments = Annotated[str, typer.Option("--segments", help="Contact segments kept per log (the log is cut at recording gaps): all, or the longest.")]
Velocity = Annotated[str, typer.Option("--velocity", help="u from: auto (the log's velocities when they agree with the derivative of the positions), positions, or log.")]
WrenchLog = Annotated[str | None, typer.Option("--wrench-log", help="The F/T (WrenchStamped) recording in a log of its own, paired with the joint states by log time.", show_default=False)]
KeepGoing = Annotated[bool, typer.Option("--keep-going", help="Skip logs that fail (listed in a summary and --json), write the rest, exit 3.")]
KeepGoingDemos = Annotated[bool, typer.Option("--keep-going", help="Skip demonstrations whose estimate fails (listed in a summary and --json), write the rest, exit 3.")]
KeepGoingRun = Annotated[bool, typer.Option("--keep-going", help="Skip logs that fail to ingest and demonstrations whose estimate fails (listed in the warnings and report.json), run the rest, exit 3.")]

Dask = Annotated[str | None, typer.Option(
    "--dask", metavar="ADDRESS|local[:N]", show_default=False,
    help="Run the tasks (one per log, demonstration or trial) on Dask: local[:N] starts a LocalCluster of N worker "
         "processes (default: one per core), or the address of a running scheduler (tcp://host:8786); the workers "
         "must see the inputs at the same paths. Results are identical to a run without it. Needs the dask extra: pip install 'lwcpl\\[dask]'.")]

Undetermined = Annotated[str, typer.Option("--undetermined", help="Training demonstrations whose constraint the checks cannot determine: skip (unless that leaves none) or learn from them.")]
PhiB = Annotated[str, typer.Option("--phi-b", help="Φ_b regressors: flat, or flat+quadratic (adds q_i q_j, for human demonstrations).")]
Svd = Annotated[str, typer.Option("--svd", help="svd (economy SVD of Hᵀ, accurate) or gram (eigh of H Hᵀ, faster).")]
Trim = Annotated[float, typer.Option("--trim", help="Largest fraction of samples dropped as task outliers (touch-down, lift-off); 0 keeps all.")]

Method = Annotated[str, typer.Option("--method", help="lwcpl (default), lwccl or dpl.")]
Regressors = Annotated[str, typer.Option("--regressors", help="wiping-tilt (default: eq. 34 wiping at constant tool tilt, as people wipe), wiping (eqs. 34-37 literally), linear ([xᵀ c_ρᵀ 1] ⊗ I; [xᵀ 1] ⊗ I for data ingested with --no-circle), or wiping-tilt-radius / wiping-radius (the circle's radius learnt, r_eff = r₀ + α r, instead of taken from the context).")]
MinWeight = Annotated[float, typer.Option("--min-weight", help="Add models until every sample has a weight ≥ this.")]
MaxModels = Annotated[int, typer.Option("--max-models", help="Upper bound on the number of local models.")]
InitialModels = Annotated[int, typer.Option("--initial-models", help="Models to start from before growing.")]
Width = Annotated[float, typer.Option("--width", help="Receptive-field width σ in units of the data's std per joint.")]
Ridge = Annotated[float, typer.Option("--ridge", help="Relative ridge of each local model: directions no demonstration observes go to the --ridge-target.")]
SlopeRidge = Annotated[float, typer.Option("--slope-ridge", help="Ridge on each local model's posture gains (the parameters that multiply q), rad² per unit of weight: gains along joint directions the demonstrations hardly move go to the --ridge-target instead of to noise (0: none).")]
RidgeTarget = Annotated[str, typer.Option("--ridge-target", help="What both ridges pull each local model towards: global (a model fitted on all samples, its posture gains pulled to zero) or zero.")]
ChooseSlopeRidge = Annotated[bool, typer.Option("--choose-slope-ridge", help="Choose --slope-ridge among 0, 1e-6, 1e-5 … 0.1 by leave-one-demonstration-out on the training demonstrations (each one an orientation: the value whose models, solved without a demonstration, best predict its null-space motion), instead of taking the given one.")]
PosturePrior = Annotated[str, typer.Option("--posture-prior", help="What the posture gains fall back on where the data do not show them: pull-hidden (the default: the global model's gains pulled towards −g·I, g the rate of one pull towards a rest posture fitted on the same data, and each local model keeping those gains in the output directions its own data hide), pull (the global model's pull only; needs --ridge-target global or --prior-weight > 0) or zero (the gains pulled towards zero, the default until issue 12's eighth session).")]
ContextRadius = Annotated[str, typer.Option("--context-radius", help="How the training circles' radii enter the fit: latent (the default: each circle's radius, the one its demonstrator was asked for, estimated from the demonstrations, since the radius a demonstrator draws under its constraint is the asked one plus an offset; wiping and wiping-tilt regressors) or measured (the ingest circles' radii as they are, the default until issue 12's ninth session). The radius asked at simulate and evaluate is the context either way.")]
PriorWeight = Annotated[float, typer.Option("--prior-weight", help="Weight of the global model in the mix of local models (LWPR's default model): far from every field the policy becomes it (0: not in the mix).")]


def fit_params(*, method: str = "lwcpl", regressors: str = "wiping-tilt", min_weight: float = 0.7, max_models: int = 300,
               initial_models: int = 25, width: float = 2.0, ridge: float = 1e-8, slope_ridge: float = SLOPE_RIDGE,
               ridge_target: str = "global", prior_weight: float = 0.0, choose_slope_ridge: bool = False,
               posture_prior: str = POSTURE_PRIOR, context_radius: str = CONTEXT_RADIUS) -> dict[str, Any]:
    """The policy parameters of the fit flags above, checked before any work (their defaults are LocallyWeightedPolicy's)."""
    params: dict[str, Any] = {"method": method, "regressors": regressors, "min_weight": min_weight, "max_models": max_models,
                              "initial_models": initial_models, "width": width, "ridge": ridge, "slope_ridge": slope_ridge,
                              "ridge_target": ridge_target, "prior_weight": prior_weight, "posture_prior": posture_prior,
                              "context_radius": context_radius}
    LocallyWeightedPolicy(None, **params).check_params()  # type: ignore[arg-type]  # the robot is not needed to check
    return {**params, "choose_slope_ridge": choose_slope_ridge}  # the last is fit_policy's, not the policy's


def ingest_options(
    *, joint_topic: str | list[str] | None = None, wrench_topic: str | None = None, start: float | None = None, end: float | None = None,
    time_source: str = "log", rate: float | None = None, smooth: float = 0.15, contact_force: float | None = None,
    crop: bool = True, circle: bool = True, split: bool = False, min_laps: float = 0.5, segments: str = "all",
    velocity: str = "auto", keep_going: bool = False, joint_map: str | None = None, wrench_log: str | None = None,
) -> IngestOptions:
    """The checked IngestOptions of the flags above (their defaults are IngestOptions')."""
    return IngestOptions(
        joint_topic=joint_topic or None, wrench_topic=wrench_topic, start=start, end=end, time_source=time_source,
        rate_hz=rate, smooth_s=smooth, contact_force=contact_force, crop=crop, circle=circle, split=split, min_laps=min_laps,
        segments=segments, velocity=velocity, keep_going=keep_going, joint_map=joint_map, wrench_log=wrench_log,
    ).check()


def robot_model(robot: str, urdf: str | None, tip_frame: str | None, tool_offset: float | None) -> Robot:
    """The robot of --robot, or of --urdf with --tip-frame, with the tool offset along the tip's z axis."""
    return load_robot(None if urdf else robot, urdf=urdf, tip_frame=tip_frame,
                      tool_offset=None if tool_offset is None else (0.0, 0.0, tool_offset))


@contextlib.contextmanager
def task_runner(dask: str | None, bar: Any = None) -> Iterator[Runner | None]:
    """The runner of --dask (None without it), its progress drawn as one line per kind of task
    (done, failed, running) on ``bar`` (a rich Progress; default: one of its own)."""
    if dask is None:
        yield None
        return
    from rich.progress import Progress

    from lwcpl_cli.cli import common
    from lwcpl_cli.distributed import dask_runner

    with contextlib.ExitStack() as stack:
        if bar is None:
            bar = stack.enter_context(Progress(console=common.stderr, transient=True,
                                               disable=common.state.quiet or not common.stderr.is_terminal))
        tasks: dict[str, Any] = {}

        def show(label: str, c: Counts) -> None:
            text = f"{label}: {c.done} done, {c.failed} failed, {c.running} running"
            if label not in tasks:
                tasks[label] = bar.add_task(text, total=c.total)
            bar.update(tasks[label], completed=c.done + c.failed, description=text)

        yield stack.enter_context(dask_runner(dask, progress=show))
