"""Run the benchmark: trials in parallel processes, then summaries beside the paper.

Results depend on (seed, trial) only: each trial seeds itself (:func:`trial_seed`) and
results are gathered in trial order, so ``--jobs`` changes the time, never the figures.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from functools import partial
from typing import Any

import numpy as np

from lwcpl_cli.bench.compare import compare_estimators
from lwcpl_cli.bench.trials import TrialSettings, noise_trial, table1_trial
from lwcpl_cli.distributed import Counts, ProcessRunner, Progress, Runner, run_tasks
from lwcpl_cli.errors import UsageError

# Table I of the paper, units 10⁻² in the paper, stored as plain fractions.
PAPER_TABLE1: dict[tuple[str, int, str], tuple[float, float, float]] = {
    ("lwccl", 8, "linear"): (98.9340, 20.2400, 0.0025), ("lwccl", 8, "wiping"): (8.5383, 7.8854, 0.0116),
    ("lwccl", 12, "linear"): (121.2230, 54.2080, 0.0017), ("lwccl", 12, "wiping"): (8.8016, 8.4910, 0.0109),
    ("lwccl", 20, "linear"): (129.4740, 90.8640, 0.0020), ("lwccl", 20, "wiping"): (4.6645, 4.4138, 0.0092),
    ("lwcpl", 8, "linear"): (0.3093, 0.0271, 0.0084), ("lwcpl", 8, "wiping"): (0.1519, 0.0239, 0.0135),
    ("lwcpl", 12, "linear"): (0.3069, 0.0137, 0.0064), ("lwcpl", 12, "wiping"): (0.1428, 0.0255, 0.0127),
    ("lwcpl", 20, "linear"): (0.3009, 0.0085, 0.0049), ("lwcpl", 20, "wiping"): (0.1131, 0.0215, 0.0111),
}
METRICS = ("nUPE", "nCPE", "nCCE")
PARTS = ("table1", "noise", "closed-form")


@dataclass
class BenchmarkResult:
    settings: dict[str, Any]
    trials: int
    jobs: int
    seconds: dict[str, float] = field(default_factory=dict)
    table1: list[dict[str, Any]] = field(default_factory=list)
    noise: list[dict[str, Any]] = field(default_factory=list)
    closed_form: list[dict[str, Any]] = field(default_factory=list)
    raw: dict[str, list[dict[str, Any]]] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


def _map(fn: Callable[..., list[dict[str, Any]]], trials: int, settings: TrialSettings,
         runner: Runner, label: str) -> list[dict[str, Any]]:
    # run_tasks keeps trial order; --jobs runs in spawned workers with one BLAS thread each even
    # for --jobs 1, Dask workers likewise: the same floating-point summation order whatever N,
    # so results are bit-identical across N and runners
    chunks = run_tasks(partial(fn, settings=settings), range(trials), runner, label=label, stop_on_error=True, blas_threads=1)
    return [row for chunk in chunks for row in chunk]


def _advance(progress: Callable[[str, int], None]) -> Progress:
    """progress(part, n finished since the last call) from the runner's counts."""
    seen: dict[str, int] = {}

    def report(label: str, counts: Counts) -> None:
        finished = counts.done + counts.failed
        if finished > seen.get(label, 0):
            progress(label, finished - seen.get(label, 0))
        seen[label] = finished

    return report


def summarise(rows: list[dict[str, Any]], keys: tuple[str, ...]) -> list[dict[str, Any]]:
    """Mean ± std of the metrics over trials for each combination of ``keys``."""
    groups: dict[tuple[Any, ...], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault(tuple(r[k] for k in keys), []).append(r)
    out = []
    for key, items in groups.items():
        entry: dict[str, Any] = dict(zip(keys, key, strict=True))
        entry["trials"] = len(items)
        for m in (*METRICS, "models", "coverage", "N_error_median"):
            if m not in items[0]:
                continue
            values = np.array([float(i[m]) for i in items])
            entry[m] = float(np.mean(values))
            entry[f"{m}_std"] = float(np.std(values))
            entry[f"{m}_median"] = float(np.median(values))
        if "method" in entry and "nc" in entry:
            paper = PAPER_TABLE1.get((entry["method"], entry["nc"], entry["regressors"]))
            entry["paper"] = dict(zip(METRICS, paper, strict=True)) if paper else None
        out.append(entry)
    return out


def check_benchmark(trials: int, jobs: int, parts: tuple[str, ...], sizes: tuple[int, ...]) -> None:
    """Refuse settings :func:`run_benchmark` cannot run (UsageError naming the parameter)."""
    unknown = [p for p in parts if p not in PARTS]
    if unknown or not parts:
        raise UsageError(f"unknown parts {', '.join(unknown) or repr(','.join(parts))}; expected some of {', '.join(PARTS)}",
                         params=("parts",))
    if trials < 1 or jobs < 1:
        raise UsageError(f"trials and jobs must be at least 1, got {trials} and {jobs}", params=("trials", "jobs"))
    if "closed-form" in parts and (not sizes or min(sizes) < 1):
        raise UsageError(f"sizes must be positive sample counts, got {', '.join(map(str, sizes)) or 'none'}", params=("sizes",))


def run_benchmark(trials: int = 100, *, jobs: int = 1, settings: TrialSettings | None = None,
                  parts: tuple[str, ...] = PARTS, sizes: tuple[int, ...] = (150, 450, 1500, 3750),
                  progress: Callable[[str, int], None] | None = None, runner: Runner | None = None) -> BenchmarkResult:
    """Table I, Fig. 3 and the closed form against the non-convex estimator; trials on
    ``runner`` (default: ``jobs`` spawned processes, with ``progress``)."""
    check_benchmark(trials, jobs, parts, sizes)
    settings = settings or TrialSettings()
    runner = runner or ProcessRunner(jobs, progress=_advance(progress) if progress else None)
    result = BenchmarkResult(settings=asdict(settings), trials=trials, jobs=runner.workers)
    for part, fn, keys in (("table1", table1_trial, ("estimator", "nc", "method", "regressors")),
                           ("noise", noise_trial, ("estimator", "noise_parts", "noise", "method", "regressors"))):
        if part not in parts:
            continue
        t0 = time.perf_counter()
        rows = _map(fn, trials, settings, runner, part)
        result.seconds[part] = time.perf_counter() - t0
        result.raw[part] = rows
        setattr(result, part, summarise(rows, keys))
    if "closed-form" in parts:
        t0 = time.perf_counter()
        result.closed_form = compare_estimators(sizes, seed=settings.seed)
        result.seconds["closed-form"] = time.perf_counter() - t0
    return result
