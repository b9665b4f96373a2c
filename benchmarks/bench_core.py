"""Core throughput: estimate-constraints (kinematics included) and fit-policy, beside their floors.

    python benchmarks/bench_core.py [--samples 24000] [--models 100] [--repeat 5]

Prints, in one run:
- closed-form estimation samples/s (FK + Jacobians + Φ + SVD of H + Ñ + split) beside the
  floor: pinocchio's computeFrameJacobian alone, called once per sample;
- the SVD vs Gram variants of the closed form, and the surface model (eq. 25 fitted
  directly, which also runs the closed form for a start) and auto (both, compared);
- fit-policy time (receptive fields given, the WLS of every local model) for K samples,
  q = 7, M models, wiping regressors, beside one GEMM of the same FLOPs (M·K·P(P+1)/2·2).
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from _truth import surface_demo  # noqa: E402

from lwcpl_cli.constraint_models import estimate  # noqa: E402
from lwcpl_cli.constraints import estimate_constraint  # noqa: E402
from lwcpl_cli.locally_weighted import LocallyWeightedPolicy, ReceptiveFields, fit_receptive_fields  # noqa: E402
from lwcpl_cli.robots import load_robot  # noqa: E402


CLOCK = time.perf_counter


def best(fn, repeat):
    times = []
    for _ in range(repeat):
        t0 = CLOCK()
        fn()
        times.append(CLOCK() - t0)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=24000)
    ap.add_argument("--models", type=int, default=100)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--cpu", action="store_true", help="time with the process's CPU clock (a busy machine)")
    args = ap.parse_args()
    global CLOCK
    CLOCK = time.process_time if args.cpu else time.perf_counter
    import pinocchio as pin

    robot = load_robot("iiwa")
    rng = np.random.default_rng(0)
    n_traj = max(1, args.samples // 150 // 12)
    demos = [surface_demo(robot, 0.4 * np.cos(a), 0.4 * np.sin(a), rng, n_traj=n_traj) for a in np.linspace(0, 6.0, 12)]
    q = np.concatenate([d.q for d in demos])[: args.samples]
    one = demos[0]
    k1 = one.q.shape[0]

    model, data, fid = robot.model, robot.new_data(), robot.tool_frame_id
    qs = np.ascontiguousarray(one.q)
    floor = best(lambda: [pin.computeFrameJacobian(model, data, x, fid, pin.LOCAL_WORLD_ALIGNED) for x in qs], args.repeat)
    t_svd = best(lambda: estimate_constraint(robot, one.q, one.u), args.repeat)
    t_gram = best(lambda: estimate_constraint(robot, one.q, one.u, method="gram"), args.repeat)
    t_plain = best(lambda: estimate_constraint(robot, one.q, one.u, trim=0.0), args.repeat)
    print(f"# estimate-constraints, one surface of K = {k1} samples (kinematics included)")
    print(f"floor (pinocchio computeFrameJacobian per sample): {k1 / floor:12,.0f} samples/s")
    print(f"closed form, economy SVD of H:                     {k1 / t_svd:12,.0f} samples/s  ({t_svd * 1e3:.2f} ms)")
    print(f"closed form, Gram eigendecomposition:              {k1 / t_gram:12,.0f} samples/s  ({t_gram * 1e3:.2f} ms)")
    print(f"closed form, SVD without outlier trimming:         {k1 / t_plain:12,.0f} samples/s  ({t_plain * 1e3:.2f} ms)")
    t_surface = best(lambda: estimate(robot, one.q, one.u, model="surface"), args.repeat)
    t_auto = best(lambda: estimate(robot, one.q, one.u, model="auto"), args.repeat)
    print(f"surface model (eq. 25 fitted; closed form included): {k1 / t_surface:12,.0f} samples/s  ({t_surface * 1e3:.2f} ms)")
    print(f"auto (both, held-out comparison):                  {k1 / t_auto:12,.0f} samples/s  ({t_auto * 1e3:.2f} ms)")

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
    t_fit = best(lambda: pol.fit(q, ns, nproj, centre=centre, radius=radius), args.repeat)
    m, p = fields.n_models, pol.params_.shape[1]
    t_fields = best(lambda: fit_receptive_fields(q, seed=0), 1)
    tri = p * (p + 1) // 2
    a = np.random.default_rng(1).normal(size=(m, k))
    b = np.random.default_rng(2).normal(size=(k, tri))
    t_gemm = best(lambda: a @ b, args.repeat)
    from threadpoolctl import threadpool_limits

    with threadpool_limits(1, user_api="blas"):
        t_gemm1 = best(lambda: a @ b, args.repeat)
    print(f"\n# fit-policy, K = {k} samples, q = 7, M = {m} models, P = {p} wiping parameters")
    print(f"LWCPL fit (Ψ, R = ÑΨ, normal equations, {m} solves):  {t_fit:.3f} s")
    print(f"one GEMM of the same FLOPs ({m}×{k} @ {k}×{tri}):       {t_gemm:.3f} s threaded, {t_gemm1:.3f} s on one thread (as the fit)")
    print(f"receptive fields grown to coverage ≥ 0.7 (k-means):    {t_fields:.3f} s  -> {fit_receptive_fields(q, seed=0).n_models} models")


if __name__ == "__main__":
    main()
