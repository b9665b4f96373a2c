"""The posture prior on human-mode data: leave-one-orientation-out replays on three more synth sets.

    python benchmarks/prototypes/posture_prior_human.py [--work runs/bench_radii]

For each of bench_radii's 0.05 m sets (seeds 101, 102, 103: 12 orientations each, as sample_logs) and for
sample_logs itself, every demonstration but the last is held out in turn (fit on the other 10 training
ones, the last left out as the pipeline does), replayed as the report does (bench_generalise part 1), and
counted within ±10 % radius and inside the fields all along; the zero prior (the default until session 8)
against `--posture-prior pull --slope-ridge 1e-3` and `pull-hidden`. Issue 12, sessions 7 and 8
(benchmarks/results/README.md).
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import os
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one BLAS thread, as the other benchmarks
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from bench_generalise import _demo_replay, sample_constraints  # noqa: E402
from bench_radii import CONTROL_SETS, constraints, make_data  # noqa: E402

from lwcpl_cli.robots import load_robot  # noqa: E402
from lwcpl_cli.workflow.steps import fit_policy  # noqa: E402

VARIANTS = {"zero prior (the default until session 8)": {"posture_prior": "zero"},
            "pull prior, slope 1e-3": {"posture_prior": "pull", "slope_ridge": 1e-3},
            "pull-hidden (the default from session 8)": {"posture_prior": "pull-hidden"}}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", default=str(Path(__file__).resolve().parents[2] / "runs" / "bench_radii"))
    args = ap.parse_args(argv)
    robot = load_robot("iiwa")
    sets = {"sample_logs": sample_constraints(robot, None)}
    for tag, spec in CONTROL_SETS.items():
        union, _ = make_data(Path(args.work), robot, {tag: spec}, f"union_{tag}")
        sets[tag] = constraints(union, robot)
    print("| data | variant | held out in turn: within ±10 % / inside all replay / both | median abs error | CPU s |")
    print("|---|---|---|---|---|")
    for name, cs in sets.items():
        names = cs.names()
        last = names[-1]
        for label, params in VARIANTS.items():
            t0 = time.process_time()
            res = []
            for j in names[:-1]:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    pol = fit_policy(cs, exclude=[last, j], robot=robot, **params).policy
                res.append(_demo_replay(robot, pol, cs, j))
            n = len(res)
            print(f"| {name} | {label} | {sum(abs(e) <= 0.1 for e, _ in res)}/{n} / {sum(i >= 1.0 for _, i in res)}/{n} / "
                  f"**{sum(abs(e) <= 0.1 and i >= 1.0 for e, i in res)}/{n}** | {100 * np.median([abs(e) for e, _ in res]):.1f} % | "
                  f"{time.process_time() - t0:.0f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
