"""Does this machine slow two busy processes down by itself? The same fixed work alone, then in two
processes at once, without Dask: what two Dask workers on a 2-core VM pay whatever Dask does.

    python benchmarks/bench_two_processes.py [--reps 6] [--calls 150]

The work: ``estimate_constraint`` on one generated surface (numpy, LAPACK and pinocchio, as a
fleet log's estimate), ``--calls`` times; CPU time (``time.process_time``) per call. Prints, per
repetition, the time alone and each process's time when both run at once.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def work(calls: int) -> float:
    sys.path.insert(0, str(ROOT / "tests"))
    import numpy as np
    from _truth import surface_demo

    from lwcpl_cli.constraints import estimate_constraint
    from lwcpl_cli.robots import load_robot

    robot = load_robot("iiwa")
    d = surface_demo(robot, 0.3, 0.2, np.random.default_rng(0), n_traj=2)
    estimate_constraint(robot, d.q, d.u)  # warm: imports, workspaces
    t0 = time.process_time()
    for _ in range(calls):
        estimate_constraint(robot, d.q, d.u)
    return (time.process_time() - t0) / calls * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=6)
    ap.add_argument("--calls", type=int, default=150)
    args = ap.parse_args()
    ctx = mp.get_context("spawn")
    for rep in range(args.reps):
        with ctx.Pool(1) as pool:
            alone = pool.map(work, [args.calls])[0]
        with ctx.Pool(2) as pool:
            both = pool.map(work, [args.calls, args.calls])
        print(f"rep {rep}: alone {alone:.2f} ms a call; two at once {both[0]:.2f} / {both[1]:.2f} ms "
              f"({max(both) / alone:.2f}x)", flush=True)


if __name__ == "__main__":
    main()
