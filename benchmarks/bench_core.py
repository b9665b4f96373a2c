"""Core throughput: estimate-constraints (kinematics included) and fit-policy, beside their floors.

    python benchmarks/bench_core.py [--samples 24000] [--models 100] [--repeat 5] [--cpu]
                                    [--baseline DIR [--rounds N]] [--pipeline] [--estimate-only | --fit-only]

Prints, in one run:
- closed-form estimation samples/s (FK + Jacobians + Φ + SVD of H + Ñ + split) beside the
  floor: pinocchio's computeFrameJacobian alone, called once per sample;
- the SVD vs Gram variants of the closed form, and the surface model (eq. 25 fitted
  directly, which also runs the closed form for a start) and auto (both, compared);
- fit-policy time (receptive fields given, the WLS of every local model) for K samples,
  q = 7, M models, wiping regressors, beside one GEMM of the same FLOPs (M·K·P(P+1)/2·2);
- fit-policy with its receptive-field growth (what ``lwcpl fit-policy`` runs), as a multiple
  of that GEMM on one thread.

``--baseline DIR`` runs the same measurements, in the same session, on the lwcpl_cli of
another checkout (``git worktree add --detach DIR COMMIT``) and prints both side by side;
``--rounds N`` measures both N times, alternating, each in a fresh child process, and keeps each
figure's best (a busy machine's load drifts; alternating gives both the same share of it);
``--estimate-only`` skips the fit figures, ``--fit-only`` the estimate-constraints ones;
``--pipeline`` adds ``lwcpl pipeline sample_logs --out TMP`` (wall and CPU time of the child).
``--cpu`` times with the process's CPU clock, for a busy machine.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

CLOCK = time.perf_counter


def best(fn, repeat):
    fn()  # warm: lazy imports, the BLAS controller, first-touch pages
    times = []
    for _ in range(repeat):
        t0 = CLOCK()
        fn()
        times.append(CLOCK() - t0)
    return min(times)


def measure(args: argparse.Namespace) -> dict[str, float]:
    """Every figure of this checkout's lwcpl_cli (whichever is first on sys.path)."""
    import pinocchio as pin
    from _truth import surface_demo
    from threadpoolctl import threadpool_limits

    from lwcpl_cli.constraint_models import estimate
    from lwcpl_cli.constraints import estimate_constraint
    from lwcpl_cli.kinematics import tool_states
    from lwcpl_cli.locally_weighted import (
        LocallyWeightedPolicy,
        ReceptiveFields,
        fit_receptive_fields,
    )
    from lwcpl_cli.robots import load_robot

    robot = load_robot("iiwa")
    rng = np.random.default_rng(0)
    n_traj = max(1, args.samples // 150 // 12)
    demos = [surface_demo(robot, 0.4 * np.cos(a), 0.4 * np.sin(a), rng, n_traj=n_traj) for a in np.linspace(0, 6.0, 12)]
    q = np.concatenate([d.q for d in demos])[: args.samples]
    one = demos[0]
    k1 = one.q.shape[0]
    fig: dict[str, float] = {"K1": k1}

    model, data, fid = robot.model, robot.new_data(), robot.tool_frame_id
    qs = np.ascontiguousarray(one.q)
    if not args.fit_only:
        fig["floor"] = k1 / best(lambda: [pin.computeFrameJacobian(model, data, x, fid, pin.LOCAL_WORLD_ALIGNED) for x in qs], args.repeat)
        fig["svd"] = k1 / best(lambda: estimate_constraint(robot, one.q, one.u), args.repeat)
        fig["gram"] = k1 / best(lambda: estimate_constraint(robot, one.q, one.u, method="gram"), args.repeat)
        fig["plain"] = k1 / best(lambda: estimate_constraint(robot, one.q, one.u, trim=0.0), args.repeat)
        # the call `lwcpl estimate-constraints --model closed-form` makes for each demonstration
        # (it keeps no tool states, so the estimate makes its own), and the pipeline's (one
        # kinematics pass, kept for the fit, then the estimate given it)
        fig["cli"] = k1 / best(lambda: estimate(robot, one.q, one.u, model="closed-form"), args.repeat)
        fig["cli_states"] = k1 / best(lambda: estimate(robot, one.q, one.u, model="closed-form",
                                                       states=tool_states(robot, one.q)), args.repeat)
        fig["surface"] = k1 / best(lambda: estimate(robot, one.q, one.u, model="surface"), args.repeat)
        fig["auto"] = k1 / best(lambda: estimate(robot, one.q, one.u, model="auto"), args.repeat)
    if args.estimate_only:
        return fig

    ests = [estimate_constraint(robot, d.q, d.u) for d in demos]
    ns = np.concatenate([e.ns_u for e in ests])[: args.samples]
    nproj = np.concatenate([e.N for e in ests])[: args.samples]
    centre = np.concatenate([np.tile(d.centre, (len(d.q), 1)) for d in demos])[: args.samples]
    radius = np.concatenate([np.full(len(d.q), d.radius) for d in demos])[: args.samples]
    k = q.shape[0]
    fields = fit_receptive_fields(q, initial_models=args.models, max_models=args.models, seed=0)
    fields = ReceptiveFields(fields.centres, fields.widths)
    pol = LocallyWeightedPolicy(robot, fields=fields)
    warnings.simplefilter("ignore")  # a fixed M = 100 need not reach the coverage target
    fig["fit"] = best(lambda: pol.fit(q, ns, nproj, centre=centre, radius=radius), args.repeat)
    m, p = fields.n_models, pol.params_.shape[1]
    grow = LocallyWeightedPolicy(robot)  # the defaults of lwcpl fit-policy: fields grown to coverage 0.7
    fig["fit_grown"] = best(lambda: grow.fit(q, ns, nproj, centre=centre, radius=radius), max(1, args.repeat // 2))
    fig["fields"] = best(lambda: fit_receptive_fields(q, seed=0), max(1, args.repeat // 2))
    fig["grown_models"] = grow.n_models_
    tri = p * (p + 1) // 2
    a = np.random.default_rng(1).normal(size=(m, k))
    b = np.random.default_rng(2).normal(size=(k, tri))
    fig["gemm"] = best(lambda: a @ b, args.repeat)
    with threadpool_limits(1, user_api="blas"):
        fig["gemm1"] = best(lambda: a @ b, args.repeat)
        # the grown fit's normal equations: its local models and the global one, in one GEMM
        a_grown = np.random.default_rng(3).normal(size=(grow.n_models_ + 1, k))
        fig["gemm1_grown"] = best(lambda: a_grown @ b, args.repeat)
    fig.update(K=k, M=m, P=p, tri=tri)
    return fig


def pipeline_time(pythonpath: str | None) -> dict[str, float]:
    """Wall and CPU seconds of ``lwcpl pipeline sample_logs --out TMP`` in a child process."""
    env = dict(os.environ, MPLBACKEND="Agg")
    if pythonpath:
        env["PYTHONPATH"] = pythonpath
    with tempfile.TemporaryDirectory() as tmp:
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "lwcpl_cli", "-q", "pipeline", str(ROOT / "sample_logs"), "--out", tmp],
                       env=env, cwd=tmp, check=True, stdout=subprocess.DEVNULL)
        wall = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"pipeline_wall": wall, "pipeline_cpu": cpu}


ROWS = [
    # key, label, unit, higher is better
    ("floor", "floor (pinocchio computeFrameJacobian per sample)", "samples/s", True),
    ("svd", "closed form, economy SVD of H", "samples/s", True),
    ("gram", "closed form, Gram eigendecomposition", "samples/s", True),
    ("plain", "closed form, SVD without outlier trimming", "samples/s", True),
    ("cli", "closed form as estimate-constraints calls it", "samples/s", True),
    ("cli_states", "the same, tool states made first and kept (pipeline)", "samples/s", True),
    ("surface", "surface model (eq. 25 fitted; closed form included)", "samples/s", True),
    ("auto", "auto (both, held-out comparison)", "samples/s", True),
    ("fit", "fit, receptive fields given (Ψ, R = ÑΨ, normal equations)", "s", False),
    ("fields", "receptive fields grown to coverage ≥ 0.7 (k-means)", "s", False),
    ("fit_grown", "fit-policy with its field growth (the CLI's defaults)", "s", False),
    ("gemm1", "one GEMM of the same FLOPs, one thread (as the fit)", "s", False),
    ("gemm", "the same GEMM, threaded", "s", False),
    ("gemm1_grown", "one-thread GEMM of the grown fit's FLOPs (M + 1 models)", "s", False),
    ("grown_over_gemm1", "fit-policy with field growth / that GEMM", "×", False),
    ("pipeline_wall", "lwcpl pipeline sample_logs --out TMP, wall", "s", False),
    ("pipeline_cpu", "lwcpl pipeline sample_logs --out TMP, CPU (user + sys)", "s", False),
]


def show(fig: dict[str, float], base: dict[str, float] | None) -> None:
    for f in (fig, base):
        if f is not None and "fit_grown" in f:
            f["grown_over_gemm1"] = f["fit_grown"] / f.get("gemm1_grown", f["gemm1"])
    fit = (f"fit-policy: K = {fig['K']:.0f} samples, q = 7, M = {fig['M']:.0f} models, P = {fig['P']:.0f} wiping "
           f"parameters; GEMM {fig['M']:.0f}×{fig['K']:.0f} @ {fig['K']:.0f}×{fig['tri']:.0f}; "
           f"grown fields: {fig['grown_models']:.0f} models; " if "K" in fig else "")
    print(f"# estimate-constraints: one surface of K = {fig['K1']:.0f} samples (kinematics included); {fit}"
          f"clock: {'CPU' if CLOCK is time.process_time else 'wall'}")
    head = f"{'figure':58s} {'this checkout':>16s}"
    if base is not None:
        head += f" {'baseline':>16s} {'after/before':>13s}"
    print(head)
    for key, label, unit, _higher in ROWS:
        if key not in fig:
            continue
        fmt = (lambda v, u=unit: f"{v:12,.0f} {u}") if unit == "samples/s" else (lambda v, u=unit: f"{v:10.3f} {u:>4s}")
        line = f"{label:58s} {fmt(fig[key]):>16s}"
        if base is not None and key in base:
            line += f" {fmt(base[key]):>16s} {fig[key] / base[key]:12.2f}×"
        print(line)


def _best_of(runs: list[dict[str, float]]) -> dict[str, float]:
    """Each figure's best over the rounds: the most samples/s, the fewest seconds."""
    higher = {key for key, _label, _unit, up in ROWS if up}
    return {k: (max if k in higher else min)(r[k] for r in runs) for k in runs[0]}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=24000)
    ap.add_argument("--models", type=int, default=100)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--cpu", action="store_true", help="time with the process's CPU clock (a busy machine)")
    ap.add_argument("--baseline", type=Path, help="a checkout whose lwcpl_cli is measured in the same run")
    ap.add_argument("--pipeline", action="store_true", help="also time lwcpl pipeline sample_logs")
    ap.add_argument("--rounds", type=int, default=1, help="with --baseline: alternating rounds, best of each kept")
    ap.add_argument("--estimate-only", action="store_true", help="only the estimate-constraints figures")
    ap.add_argument("--fit-only", action="store_true", help="only the fit-policy figures")
    ap.add_argument("--json", action="store_true", help=argparse.SUPPRESS)  # a baseline child's output
    args = ap.parse_args()
    global CLOCK
    CLOCK = time.process_time if args.cpu else time.perf_counter
    if args.json:
        print(json.dumps(measure(args)))
        return
    base = None
    if args.baseline is not None:
        child = [a for a in sys.argv[1:] if a not in ("--pipeline",)]
        i = child.index("--baseline")
        del child[i : i + 2]

        def run_child(pythonpath: Path) -> dict[str, float]:
            env = dict(os.environ, PYTHONPATH=str(pythonpath.resolve()))
            out = subprocess.run([sys.executable, __file__, *child, "--json"], env=env, check=True,
                                 capture_output=True, text=True).stdout
            return json.loads(out.strip().splitlines()[-1])

        if args.rounds > 1:
            runs: dict[str, list[dict[str, float]]] = {"base": [], "this": []}
            for _ in range(args.rounds):
                runs["base"].append(run_child(args.baseline))
                runs["this"].append(run_child(ROOT))
            base, fig = (_best_of(runs[k]) for k in ("base", "this"))
        else:
            base = run_child(args.baseline)
            fig = measure(args)
    else:
        fig = measure(args)
    if args.pipeline:
        fig.update(pipeline_time(str(ROOT)))
        if base is not None:
            base.update(pipeline_time(str(args.baseline.resolve())))
    show(fig, base)


if __name__ == "__main__":
    main()
