"""The whole method in one call: ingest → estimate-constraints → fit-policy → evaluate → simulate.

Every step writes its artifact into the output folder, exactly as the separate commands
would, and a failing step stops the run with that step's error (and exit code).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lwcpl_cli.artifacts.constraints import write_constraints
from lwcpl_cli.artifacts.dataset import Dataset, write_dataset
from lwcpl_cli.artifacts.hdf5 import provenance
from lwcpl_cli.artifacts.policy import read_policy, write_policy
from lwcpl_cli.errors import LwcplError, UsageError
from lwcpl_cli.learning import estimate_dataset, evaluate_policy, fit_policy
from lwcpl_cli.robots import Robot, load_robot

LOG_SUFFIXES = (".mcap", ".bag", ".db3")
STEPS = ("ingest", "estimate-constraints", "fit-policy", "evaluate", "simulate flat", "simulate cylinder", "report")
StepHook = Callable[[str, str], None]


@dataclass
class PipelineOptions:
    """Choices of the one-shot run; None means the default of the step."""

    holdout: Sequence[str] | None = None  # default: the last demonstration
    truth: Path | None = None  # default: truth.h5 beside the logs, if there is one
    phi_b: str = "flat"
    rank: int | None = None
    method: str = "lwcpl"
    regressors: str = "wiping-tilt"
    seed: int = 0
    simulate: bool = True
    sim_duration: float = 8.0
    cylinder_radius: float = 0.4
    force: bool = False


@dataclass
class PipelineResult:
    out: Path
    files: dict[str, Path] = field(default_factory=dict)
    figures: dict[str, Any] = field(default_factory=dict)
    data_loss: list[str] = field(default_factory=list)


class StepFailed(LwcplError):
    """A step of the pipeline failed; carries that step's exit code."""

    def __init__(self, step: str, exc: LwcplError) -> None:
        super().__init__(f"pipeline step {step!r} failed: {exc}", path=exc.path)
        self.exit_code = exc.exit_code
        self.step = step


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


def run_pipeline(inputs: Sequence[Path], out: Path, opts: PipelineOptions, hook: StepHook | None = None) -> PipelineResult:
    """Run every step into folder ``out``; ``hook(step, "start"|"done"|"skip")`` reports progress."""
    hook = hook or (lambda step, status: None)
    out.mkdir(parents=True, exist_ok=True)
    res = PipelineResult(out)
    files = {k: out / v for k, v in (("dataset", "dataset.h5"), ("constraints", "constraints.h5"), ("policy", "policy.h5"))}
    existing = [f.name for f in (*files.values(), out / "report.md") if f.exists()]
    if existing and not opts.force:
        from lwcpl_cli.errors import OutputExists

        raise OutputExists(f"{out} already holds a run ({', '.join(existing)}); pass --force to overwrite it", path=str(out))
    robot = load_robot("iiwa")
    logs = expand_logs(inputs)
    truth_path = opts.truth if opts.truth is not None else default_truth(inputs)

    ds = _step("ingest", hook, lambda: _ingest(logs, robot, files["dataset"], res, opts))
    cs = _step("estimate-constraints", hook, lambda: _estimate(ds, robot, files["constraints"], opts))
    holdout = list(opts.holdout) if opts.holdout else [cs.names()[-1]]
    _step("fit-policy", hook, lambda: _fit(cs, robot, holdout, files["policy"], opts))
    policy = read_policy(files["policy"])
    truth = None
    if truth_path is not None:
        from lwcpl_cli.artifacts.truth import read_truth

        truth = read_truth(truth_path)
    ev = _step("evaluate", hook, lambda: evaluate_policy(policy, cs, truth=truth))
    res.files.update(files)
    res.figures["evaluation"] = {"demos": ev.demos, "pooled": ev.pooled, "per_demo": ev.per_demo, "truth": str(truth_path) if truth_path else None}
    res.figures["constraints"] = [
        {"demo": d.name, "rank": d.estimate.rank, "s_auto": d.estimate.diagnosis.s_auto,
         "gap_ratio": d.estimate.diagnosis.gap_ratio, "stability": d.estimate.diagnosis.stability,
         "warnings": d.estimate.warnings, "notes": d.estimate.diagnosis.notes}
        for d in cs.demos
    ]
    sims: dict[str, Any] = {}
    for kind in ("flat", "cylinder"):
        step = f"simulate {kind}"
        if not opts.simulate:
            hook(step, "skip")
            continue
        sims[kind] = _step(step, hook, lambda k=kind: _simulate(k, files["policy"], cs, holdout, out, opts, res))
    res.figures["simulation"] = {k: v.metrics.as_dict() for k, v in sims.items()}

    def _report() -> None:
        from lwcpl_cli.report import write_report

        write_report(out, res, ds=ds, cs=cs, policy=policy, robot=robot, sims=sims, holdout=holdout, phi_b=opts.phi_b)

    _step("report", hook, _report)
    (out / "report.json").write_text(json.dumps(res.figures, indent=2, default=_plain))
    return res


def _plain(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(type(obj))


def _step(name: str, hook: StepHook, fn: Callable[[], Any]) -> Any:
    hook(name, "start")
    try:
        value = fn()
    except StepFailed:
        raise
    except LwcplError as exc:
        raise StepFailed(name, exc) from exc
    hook(name, "done")
    return value


def _ingest(logs: list[Path], robot: Robot, path: Path, res: PipelineResult, opts: PipelineOptions) -> Dataset:
    from lwcpl_cli.ingest.pipeline import IngestOptions, ingest_logs

    ds, report = ingest_logs(logs, robot, IngestOptions())
    res.data_loss = report.data_loss
    res.figures["ingest"] = [d.as_dict() for d in report.demos]
    write_dataset(path, ds, force=opts.force, provenance=provenance([p for p in logs if p.is_file()]))
    return ds


def _estimate(ds: Dataset, robot: Robot, path: Path, opts: PipelineOptions) -> Any:
    cs = estimate_dataset(ds, rank=opts.rank, phi_b=opts.phi_b, robot=robot)
    write_constraints(path, cs, force=opts.force, provenance=provenance([path.parent / "dataset.h5"]))
    return cs


def _fit(cs: Any, robot: Robot, holdout: list[str], path: Path, opts: PipelineOptions) -> None:
    fit = fit_policy(cs, exclude=holdout, robot=robot, method=opts.method, regressors=opts.regressors, seed=opts.seed)
    write_policy(path, fit.policy, train_demos=fit.train, held_out=fit.held_out, demo_circles=fit.circles,
                 force=opts.force, provenance=provenance([path.parent / "constraints.h5"], seed=opts.seed))


def _unseen_normal(cs: Any, holdout: list[str]) -> tuple[float, float, float]:
    """The held-out demonstration's plane normal (an orientation not in training), pointing up."""
    d = next(d for d in cs.demos if d.name == holdout[0])
    n = np.asarray(d.circle.normal if d.circle is not None else (0.0, 0.0, 1.0), float)
    n = n if n[2] >= 0 else -n
    return tuple(float(v) for v in n / np.linalg.norm(n))  # type: ignore[return-value]


def _simulate(kind: str, policy_path: Path, cs: Any, holdout: list[str], out: Path, opts: PipelineOptions, res: PipelineResult) -> Any:
    from lwcpl_cli.sim.replay import ReplayOptions, replay, write_outputs

    if kind == "flat":
        ro = ReplayOptions(surface="flat", normal=_unseen_normal(cs, holdout), duration=opts.sim_duration, seed=opts.seed)
    else:
        ro = ReplayOptions(surface="cylinder", radius=opts.cylinder_radius, duration=opts.sim_duration, seed=opts.seed)
    result, robot = replay(policy_path, ro)
    paths = {"sim": out / f"sim_{kind}.h5", "mcap": out / f"sim_{kind}.mcap", "plot": out / f"sim_{kind}.png"}
    write_outputs(result, robot, output=paths["sim"], mcap=paths["mcap"], plot=paths["plot"], force=opts.force,
                  provenance=provenance([policy_path], seed=opts.seed), policy_name=policy_path.name)
    res.files.update({f"sim_{kind}_{k}": v for k, v in paths.items()})
    return result
