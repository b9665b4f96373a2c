"""The whole method in one call: ingest → estimate-constraints → fit-policy → evaluate → simulate.

Every step writes its artifact, exactly as the separate commands would, into a temporary
folder inside the output folder; a completed run moves them into the output folder, and a
failing step stops the run with that step's error (and exit code) and leaves the output
folder as it was.
"""

from __future__ import annotations

import contextlib
import functools
import json
import os
import shutil
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from lwcpl_cli.artifacts.constraints import ConstraintSet, write_constraints
from lwcpl_cli.artifacts.dataset import write_dataset
from lwcpl_cli.artifacts.hdf5 import json_text, provenance
from lwcpl_cli.artifacts.policy import write_policy
from lwcpl_cli.artifacts.truth import read_truth
from lwcpl_cli.demos import Dataset
from lwcpl_cli.errors import Interrupted, LwcplError, OutputError, OutputExists, UsageError, flag_text
from lwcpl_cli.ingest.log_ingest import IngestOptions, ingest_logs
from lwcpl_cli.locally_weighted import LocallyWeightedPolicy
from lwcpl_cli.outputs import pid_alive, same_file, write_error, write_text
from lwcpl_cli.robots import Robot, load_robot
from lwcpl_cli.sim.replay import SIM_ROBOT, ReplayOptions, replay, sim_robot, write_outputs
from lwcpl_cli.sim.video import VideoOptions, video_available
from lwcpl_cli.synth.truth import derive_truth
from lwcpl_cli.workflow.report import write_report
from lwcpl_cli.workflow.steps import (
    Reproduction,
    collect_estimates,
    estimate_dataset,
    evaluate_policy,
    fit_policy,
    read_and_estimate,
    reproductions,
    summarise_constraints,
    truth_at,
)

if TYPE_CHECKING:  # types only
    from lwcpl_cli.artifacts.truth import Truth
    from lwcpl_cli.ingest.report import Failure
    from lwcpl_cli.sim.run import SimulationResult

LOG_SUFFIXES = (".mcap", ".bag", ".db3")
STEPS = ("ingest", "estimate-constraints", "fit-policy", "evaluate", "simulate flat", "simulate cylinder", "report")
StepHook = Callable[[str, str], None]
GIF: dict[str, Any] = {"fps": 8.0, "width": 240, "height": 180}  # the report's GIF of the held-out replay


@dataclass
class PipelineOptions:
    """Choices of the one-shot run; None means the default of the step."""

    holdout: Sequence[str] | None = None  # default: the last demonstration
    truth: Path | None = None  # default: truth.h5 beside the logs, if there is one
    phi_b: str = "flat"
    rank: int | None = None
    model: str = "auto"  # constraint model: auto, closed-form or surface
    svd: str = "svd"
    trim: float = 0.05
    undetermined: str = "skip"  # fit: skip or learn from demonstrations the checks cannot determine
    keep_going: bool = False  # skip logs that fail to ingest and demonstrations whose estimate fails (listed, exit 3)
    ingest: IngestOptions | None = None  # None: its defaults
    robot: Robot | None = None  # None: the iiwa
    method: str = "lwcpl"
    regressors: str = "wiping-tilt"
    fit: dict[str, Any] = field(default_factory=dict)  # the other fit-policy parameters (min_weight, width, ridge, ...)
    seed: int = 0
    simulate: bool = True
    sim_duration: float = 8.0
    cylinder_radius: float = 0.4
    gif: bool = True  # a GIF of the held-out (flat) replay in the report (Pillow; ≈1 s)
    force: bool = False
    runner: Any = None  # lwcpl_cli.distributed.Runner of ingest and estimate (None: here, in order)


@dataclass
class PipelineResult:
    """Everything the run computed; the report and the CLI summary only render it."""

    out: Path
    files: dict[str, Path] = field(default_factory=dict)
    figures: dict[str, Any] = field(default_factory=dict)  # what report.json holds
    data_loss: list[str] = field(default_factory=list)
    reproductions: dict[str, Reproduction] = field(default_factory=dict)  # the report's paths.png


def expand_logs(inputs: Sequence[Path]) -> list[Path]:
    """Log files and ROS 2 bag folders named by ``inputs`` (folders of logs are listed, sorted)."""
    logs: list[Path] = []
    for p in inputs:
        if p.is_dir() and not (p / "metadata.yaml").exists():
            found = sorted(c for c in p.iterdir() if c.suffix in LOG_SUFFIXES or (c / "metadata.yaml").exists())
            if not found:
                raise UsageError(f"no logs (*.mcap, *.bag, *.db3, ROS 2 bag folders) in {p}")
            logs.extend(found)
        else:
            logs.append(p)
    return logs


def default_truth(inputs: Sequence[Path]) -> Path | None:
    for p in inputs:
        folder = p if p.is_dir() else p.parent
        if (folder / "truth.h5").is_file():
            return folder / "truth.h5"
    return None


def truth_gap(truth: Truth, cs: ConstraintSet) -> str | None:
    """Why ``truth`` does not cover every demonstration of ``cs`` (None when it does)."""
    for d in cs.demos:
        try:
            truth_at(truth, d)
        except LwcplError as exc:
            return str(exc)
    return None


STAGE_PREFIX = ".lwcpl-pipeline."
RUN_FILES = ("dataset.h5", "constraints.h5", "policy.h5", "report.md")


def _stage_dir(out: Path) -> Path:
    """A fresh folder inside ``out`` where this run writes; stale ones of killed runs are removed."""
    for old in out.glob(f"{STAGE_PREFIX}*.tmp"):
        pid = old.name[len(STAGE_PREFIX):-4]
        if pid.isdigit() and int(pid) != os.getpid() and not pid_alive(int(pid)):
            shutil.rmtree(old, ignore_errors=True)
            warnings.warn(f"removed {old}, the unfinished output of an earlier pipeline run that was killed", stacklevel=3)
    stage = out / f"{STAGE_PREFIX}{os.getpid()}.tmp"
    shutil.rmtree(stage, ignore_errors=True)
    stage.mkdir()
    return stage


def _check_out(out: Path, inputs: Sequence[Path], truth: Path | None, force: bool) -> bool:
    """Refuse an --out that is a file, or that holds a run (without --force); True if it was created."""
    if out.exists() and not out.is_dir():
        raise OutputError(f"--out {out} is a file; name a folder for the run's artifacts", path=str(out))
    existing = [name for name in RUN_FILES if (out / name).exists()]
    for name in ("dataset.h5", "constraints.h5", "policy.h5", "report.md", "report.json"):
        same = same_file(out / name, [*inputs, *([truth] if truth is not None else [])])
        if same is not None:
            raise OutputError(f"the run would overwrite its input {same} ({out / name}); choose another --out")
    if existing and not force:
        raise OutputExists(f"{out} already holds a run ({', '.join(existing)}); pass --force to overwrite it", path=str(out))
    created = not out.exists()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create --out {out}: {exc.strerror}", path=str(out)) from exc
    return created


def run_pipeline(inputs: Sequence[Path], out: Path, opts: PipelineOptions, hook: StepHook | None = None) -> PipelineResult:
    """Run every step into folder ``out``; ``hook(step, "start"|"done"|"skip")`` reports progress.

    The steps write into a temporary folder inside ``out``; only a run that completes moves its
    files into ``out`` (replacing those of an earlier run with ``force``), so a failed or
    interrupted run leaves ``out`` as it was.
    """
    if opts.ingest is not None and not opts.ingest.circle:  # the report draws each path in its circle's plane
        raise UsageError("the pipeline's report needs the fitted circles: drop --no-circle, or run ingest, "
                         "estimate-constraints, fit-policy and evaluate one by one")
    created = _check_out(out, inputs, opts.truth, opts.force)
    stage = _stage_dir(out)
    try:
        res = _run(inputs, out, stage, opts, hook or (lambda step, status: None))
        written = sorted(stage.iterdir())
        for f in written:
            os.replace(f, out / f.name)
        _remove_stale_outputs(out, {f.name for f in written})
        res.files = {k: out / v.name for k, v in res.files.items()}
        return res
    except OSError as exc:  # the report, its plots or report.json on a full disk
        err = write_error(out, exc)
        if err is None:
            raise
        err.message = f"{err.message.replace('; nothing was written', '')}; nothing was written to {out}"
        raise err from exc
    except BaseException as exc:
        left = "" if not created else " (and removed the folder it created)"
        if isinstance(exc, LwcplError):
            raise exc.reworded(f"{exc.message}; nothing was written to {out}{left}") from exc
        if isinstance(exc, Interrupted):
            exc.message = f"{exc.message}; nothing was written to {out}{left}"
        raise
    finally:
        shutil.rmtree(stage, ignore_errors=True)
        if created:
            with contextlib.suppress(OSError):
                out.rmdir()  # only when empty: the run failed before moving anything in


RUN_OUTPUTS = ("dataset.h5", "constraints.h5", "policy.h5", "report.md", "report.json", "spectra.png", "paths.png",
               "sim_flat.*", "sim_cylinder.*")


def _remove_stale_outputs(out: Path, written: set[str]) -> None:
    """After a --force run: the earlier run's outputs this one did not write (e.g. its sim_* files
    when this run had --no-simulate) are removed, so that --out holds one run."""
    for pattern in RUN_OUTPUTS:
        for old in out.glob(pattern):
            if old.is_file() and old.name not in written:
                old.unlink()
                warnings.warn(f"removed {old}, an output of the earlier run that this run did not write", stacklevel=3)


def _final_provenance(staged: Sequence[Path], out: Path, seed: int | None = None) -> dict[str, Any]:
    """Provenance naming the run's files where they will be (``out``), hashed where they are now."""
    prov = provenance(staged, seed=seed)
    files = json.loads(prov["inputs"])
    for f in files:
        f["path"] = str(out / Path(f["path"]).name)
    prov["inputs"] = json.dumps(files)
    return prov


def _run(inputs: Sequence[Path], out: Path, stage: Path, opts: PipelineOptions, hook: StepHook) -> PipelineResult:
    res = PipelineResult(out)
    files = {k: stage / v for k, v in (("dataset", "dataset.h5"), ("constraints", "constraints.h5"), ("policy", "policy.h5"))}
    robot = opts.robot or load_robot("iiwa")
    logs = expand_logs(inputs)
    truth_path = opts.truth
    default = default_truth(inputs) if truth_path is None else None

    ds, estimates = _step("ingest", hook, lambda: _ingest(logs, robot, files["dataset"], res, opts))
    cs = _step("estimate-constraints", hook, lambda: _estimate(ds, robot, files["constraints"], opts, out, res, estimates))
    holdout = list(opts.holdout) if opts.holdout else [cs.names()[-1]]
    policy = _step("fit-policy", hook, lambda: _fit(cs, robot, holdout, files["policy"], opts, out))
    truth = None
    if truth_path is not None:
        given: Path = truth_path  # narrowed, for the lambda
        truth = _step("evaluate", lambda *a: None, lambda: derive_truth(read_truth(given)))
    elif default is not None:
        # a truth.h5 found beside the logs is used only when it covers every demonstration
        try:
            truth = derive_truth(read_truth(default))
            why = truth_gap(truth, cs)
        except LwcplError as exc:
            why = str(exc)
        if why is not None:
            warnings.warn(f"not using {default} as ground truth: {why}; evaluating without it", stacklevel=2)
            truth = None
        else:
            truth_path = default
    ev = _step("evaluate", hook, lambda: evaluate_policy(policy, cs, truth=truth))
    res.files.update(files)
    res.figures["evaluation"] = {"demos": ev.demos, "pooled": ev.pooled, "per_demo": ev.per_demo, "truth": str(truth_path) if truth is not None else None}
    res.figures["constraints"] = [
        {k: r[k] for k in ("demo", "rank", "s_auto", "gap_ratio", "stability", "warnings", "notes", "model", "choice",
                           "surface_family", "normal", "normal_vs_circle_deg")}
        for r in summarise_constraints(cs)
    ]
    sims: dict[str, Any] = {}

    can_simulate = robot.name == SIM_ROBOT  # the test sim_robot applies
    # the simulations record policy.h5 as their input: hashed once for both
    sim_provenance = _final_provenance([files["policy"]], out, seed=opts.seed) if opts.simulate and can_simulate else {}
    if opts.simulate and not can_simulate:
        warnings.warn(f"simulation needs the KUKA iiwa of pybullet_data; the policy is for {robot.name}: "
                      "skipping the replays (pass --no-simulate to say so)", stacklevel=2)
    for kind in ("flat", "cylinder"):
        step = f"simulate {kind}"
        if not opts.simulate or not can_simulate:
            hook(step, "skip")
            continue
        sims[kind] = _step(step, hook, functools.partial(_simulate, kind, policy, files["policy"], cs, holdout, stage, opts,
                                                         res, sim_provenance))
    res.figures["simulation"] = {k: v.metrics.as_dict() for k, v in sims.items()}

    def _report() -> None:
        shown = [holdout[0], *[n for n in cs.names() if n not in holdout][:2]]
        res.reproductions = reproductions(cs, policy, robot, shown, opts.phi_b)
        res.figures["reproduction_radius_error"] = {n: r.radius_error for n, r in res.reproductions.items()}
        res.figures["reproduction_left_fields_s"] = {n: r.left_fields_s for n, r in res.reproductions.items()}
        res.figures["reproduction_estimated_radius"] = {n: r.estimated_radius for n, r in res.reproductions.items()
                                                        if r.estimated_radius is not None}
        res.figures["reproduction_radius_error_estimated"] = {n: r.radius_error_estimated
                                                              for n, r in res.reproductions.items()
                                                              if r.radius_error_estimated is not None}
        write_report(stage, res, ds=ds, cs=cs, policy=policy, sims=sims, holdout=holdout)

    _step("report", hook, _report)
    write_text(stage / "report.json", json_text(res.figures))
    return res


def _step(name: str, hook: StepHook, fn: Callable[[], Any]) -> Any:
    hook(name, "start")
    try:
        value = fn()
    except LwcplError as exc:  # the step's own error (class, exit code), the step named
        raise exc.reworded(f"pipeline step {name!r} failed: {exc}") from exc
    hook(name, "done")
    return value


def _ingest(logs: list[Path], robot: Robot, path: Path, res: PipelineResult, opts: PipelineOptions) -> tuple[Dataset, list[Any] | None]:
    """The dataset (written to ``path``); with a runner also each demonstration's estimate
    outcome, made in the same task as its log's ingest (the estimate step collects them)."""
    estimates = None
    if opts.runner is None:
        ds, report = ingest_logs(logs, robot, opts.ingest or IngestOptions())
    else:
        params = {"model": opts.model, "rank": opts.rank, "phi_b": opts.phi_b, "method": opts.svd, "trim": opts.trim}
        ds, report, estimates = read_and_estimate(logs, robot, opts.ingest or IngestOptions(), params, opts.runner)
    res.data_loss = report.data_loss + [f"--keep-going: skipped log {f.source} (exit {f.exit_code}): {flag_text(f.error, f.params)}"
                                        for f in report.failures]
    res.figures["ingest"] = [d.as_dict() for d in report.demos]
    res.figures["failed"] = [f.as_dict() | {"error": flag_text(f.error, f.params)} for f in report.failures]
    # each log was hashed once, by ingest (Demo.source_sha256)
    known = {d.source: d.source_sha256 for d in ds.demos if d.source_sha256}
    write_dataset(path, ds, force=opts.force, provenance=provenance([p for p in logs if p.is_file()], digests=known))
    return ds, estimates


def _estimate(ds: Dataset, robot: Robot, path: Path, opts: PipelineOptions, out: Path, res: PipelineResult,
              estimates: list[Any] | None) -> ConstraintSet:
    failures: list[Failure] | None = [] if opts.keep_going else None
    if estimates is None:
        cs = estimate_dataset(ds, rank=opts.rank, phi_b=opts.phi_b, model=opts.model, method=opts.svd, trim=opts.trim, robot=robot,
                              failures=failures)
    else:
        cs = collect_estimates(ds, estimates, failures, phi_b=opts.phi_b, method=opts.svd, model=opts.model)
    for f in failures or []:
        res.data_loss.append(f"--keep-going: skipped demonstration {f.source} (exit {f.exit_code}): {flag_text(f.error, f.params)}")
        res.figures.setdefault("failed", []).append(f.as_dict() | {"error": flag_text(f.error, f.params)})
    write_constraints(path, cs, force=opts.force, provenance=_final_provenance([path.parent / "dataset.h5"], out))
    return cs


def _fit(cs: ConstraintSet, robot: Robot, holdout: list[str], path: Path, opts: PipelineOptions, out: Path) -> LocallyWeightedPolicy:
    """The fitted policy, also written to ``path`` as an output (the run goes on with the one in memory)."""
    params = {**opts.fit, "method": opts.method, "regressors": opts.regressors}
    fit = fit_policy(cs, exclude=holdout, robot=robot, undetermined=opts.undetermined, seed=opts.seed, **params)
    write_policy(path, fit.policy, force=opts.force,
                 provenance=_final_provenance([path.parent / "constraints.h5"], out, seed=opts.seed))
    return fit.policy


def _unseen_normal(cs: ConstraintSet, holdout: list[str]) -> tuple[float, float, float]:
    """The held-out demonstration's plane normal (an orientation not in training), pointing up."""
    d = next(d for d in cs.demos if d.name == holdout[0])
    n = np.asarray(d.circle.normal if d.circle is not None else (0.0, 0.0, 1.0), float)
    n = n if n[2] >= 0 else -n
    x, y, z = (float(v) for v in n / np.linalg.norm(n))
    return x, y, z


def _simulate(kind: str, policy: LocallyWeightedPolicy, policy_path: Path, cs: ConstraintSet, holdout: list[str], stage: Path,
              opts: PipelineOptions, res: PipelineResult, prov: dict[str, Any]) -> SimulationResult:
    if kind == "flat":
        ro = ReplayOptions(surface="flat", normal=_unseen_normal(cs, holdout), duration=opts.sim_duration, seed=opts.seed)
    else:
        ro = ReplayOptions(surface="cylinder", radius=opts.cylinder_radius, duration=opts.sim_duration, seed=opts.seed)
    robot = sim_robot(policy)
    result = replay(policy, robot, ro)
    paths = {"sim": stage / f"sim_{kind}.h5", "mcap": stage / f"sim_{kind}.mcap", "plot": stage / f"sim_{kind}.png"}
    video, video_opts = None, None
    if kind == "flat" and opts.gif:
        if video_available(".gif"):
            video, video_opts = stage / "sim_flat.gif", VideoOptions(**GIF)
            paths["gif"] = video
        else:
            res.figures["gif_skipped"] = "Pillow is not installed"
    write_outputs(result, robot, output=paths["sim"], mcap=paths["mcap"], plot=paths["plot"], video=video,
                  video_options=video_opts, force=opts.force, provenance=prov, policy_name=policy_path.name)
    res.files.update({f"sim_{kind}_{k}": v for k, v in paths.items()})
    return result
