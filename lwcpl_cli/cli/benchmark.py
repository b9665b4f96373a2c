"""`lwcpl benchmark`: the paper's Table I, Fig. 3 and closed form vs non-convex."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.progress import Progress
from rich.table import Table

from lwcpl_cli.cli import common
from lwcpl_cli.cli import options as opt
from lwcpl_cli.constraint_models import MODELS
from lwcpl_cli.errors import UsageError
from lwcpl_cli.outputs import check_output, write_text

if TYPE_CHECKING:  # the benchmark modules load scipy and the simulator: only on `lwcpl benchmark`
    from lwcpl_cli.bench.runner import BenchmarkResult


@common.command
def benchmark(
    trials: Annotated[int, typer.Option("--trials", "-t", help="Trials per experiment (the paper: 100).")] = 100,
    jobs: Annotated[int, typer.Option("--jobs", "-j", help="Parallel processes; results do not depend on it.")] = 1,
    parts: Annotated[str, typer.Option("--parts", help="Comma-separated: table1, noise, closed-form.")] = "table1,noise,closed-form",
    out: Annotated[Path | None, typer.Option("--out", "-o", help="Folder for benchmark.md, benchmark.json and fig3.png.")] = None,
    max_models: Annotated[int, typer.Option("--max-models", help="Cap on receptive fields per fit.")] = 50,
    sizes: Annotated[str, typer.Option("--sizes", help="closed-form: data sizes K, comma-separated.")] = "150,450,1500,3750",
    estimators: Annotated[str, typer.Option("--estimators", help="Constraint estimators scored side by side in Table I and Fig. 3, comma-separated: closed-form, auto, surface.")] = "closed-form,auto",
    posture_prior: opt.PosturePrior = opt.POSTURE_PRIOR,
    context_radius: opt.ContextRadius = opt.CONTEXT_RADIUS,
    slope_ridge: opt.SlopeRidge = opt.SLOPE_RIDGE,
    dask: opt.Dask = None,
    seed: common.Seed = 0,
    force: common.Force = False,
    json_out: common.Json = False,
    quiet: common.Quiet = False,
    verbose: common.Verbose = False,
) -> None:
    """Reproduce Table I and Fig. 3 (LWCPL vs LWCCL vs DPL) and time the closed form.

    Example: lwcpl benchmark --trials 100 --jobs 2 -o benchmarks/results
    """
    common.set_verbosity(quiet, verbose)
    from lwcpl_cli.bench import report
    from lwcpl_cli.bench.runner import check_benchmark, run_benchmark
    from lwcpl_cli.bench.trials import TrialSettings

    chosen = tuple(p.strip() for p in parts.split(",") if p.strip())
    if dask is not None and jobs != 1:
        raise UsageError("--jobs and --dask exclude each other: --dask runs the trials on the Dask workers")
    try:
        ks = tuple(int(s) for s in sizes.split(","))
    except ValueError:
        raise UsageError(f"--sizes expects comma-separated integers, got {sizes!r}") from None
    check_benchmark(trials, jobs, chosen, ks)  # before any folder is made

    chosen_est = tuple(e.strip() for e in estimators.split(",") if e.strip())
    bad = [e for e in chosen_est if e not in MODELS]
    if bad or not chosen_est:
        raise UsageError(f"unknown --estimators {', '.join(bad) or estimators!r}; expected some of {', '.join(MODELS)}")
    opt.fit_params(posture_prior=posture_prior, slope_ridge=slope_ridge, context_radius=context_radius)  # checked before any folder is made
    files = _outputs(out, force)
    settings = TrialSettings(seed=seed, max_models=max_models, estimators=chosen_est, posture_prior=posture_prior,
                             slope_ridge=slope_ridge, context_radius=context_radius)
    with Progress(disable=common.state.quiet or json_out, console=common.stderr, transient=True) as bar, \
            opt.task_runner(dask, bar) as runner:
        tasks = {} if runner else {p: bar.add_task(p, total=trials) for p in chosen if p != "closed-form"}
        result = run_benchmark(trials, jobs=jobs, settings=settings, parts=chosen, sizes=ks,
                               progress=lambda p, n: bar.advance(tasks[p], n), runner=runner)
    command = " ".join(["lwcpl", *sys.argv[1:]])
    if files:
        write_text(files["md"], report.markdown(result, command), force=force)
        report.write_json(result, files["json"], force=force)
        if result.noise:
            report.plot_noise(result.noise, files["png"], force=force)
        common.info(f"wrote {', '.join(str(f) for k, f in files.items() if k != 'png' or result.noise)}")
    if json_out:
        common.print_json(result.to_json() | {"raw": None})
        return
    _print(result)


def _outputs(out: Path | None, force: bool) -> dict[str, Path]:
    if out is None:
        return {}
    out.mkdir(parents=True, exist_ok=True)
    files = {"md": out / "benchmark.md", "json": out / "benchmark.json", "png": out / "fig3.png"}
    for f in files.values():
        check_output(f, force)
    return files


def _print(res: BenchmarkResult) -> None:
    from lwcpl_cli.bench.runner import METRICS

    if res.table1:
        t = Table(title=f"Table I — {res.trials} trials (units 10⁻², paper in brackets)")
        for col in ("method", "Nc", "regressors", *METRICS, "models"):
            t.add_column(col, justify="left" if col in ("method", "regressors") else "right")
        for e in sorted(res.table1, key=lambda r: (r["method"], r["nc"], r["regressors"])):
            paper = e.get("paper") or {}
            cells = [f"{100 * e[m]:.2f} ± {100 * e[m + '_std']:.2f}" + (f" [{100 * paper[m]:.2f}]" if m in paper else "") for m in METRICS]
            t.add_row(e["method"], str(e["nc"]), e["regressors"], *cells, f"{e['models']:.0f}")
        common.stdout.print(t)
    if res.noise:
        t = Table(title="Fig. 3 — LWCPL against noise (units 10⁻²)")
        for col in ("noise on", "noise %", "regressors", *METRICS):
            t.add_column(col, justify="right")
        for e in sorted(res.noise, key=lambda r: (r["noise_parts"], r["regressors"], r["noise"])):
            t.add_row(e["noise_parts"], f"{100 * e['noise']:.0f}", e["regressors"],
                      *[f"{100 * e[m]:.2f} ± {100 * e[m + '_std']:.2f}" for m in METRICS])
        common.stdout.print(t)
    if res.closed_form:
        t = Table(title="closed form vs non-convex (Lin et al.)")
        for col in ("K", "non-convex fed", "closed form", "Ñ error", "non-convex", "Ñ error ", "converged"):
            t.add_column(col, justify="right")
        for r in res.closed_form:
            t.add_row(str(r["K"]), r["nonconvex_data"], f"{r['closed_form_s'] * 1e3:.2f} ms", f"{r['closed_form_error']:.1e}",
                      f"{r['nonconvex_s'] * 1e3:.0f} ms", f"{r['nonconvex_error']:.1e}", f"{r['nonconvex_converged']}/{r['starts']}")
        common.stdout.print(t)
