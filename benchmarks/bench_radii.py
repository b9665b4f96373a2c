"""Issue 12: demonstrations asked for several radii — does the radius family learn α ≈ 1 and the offset?

    python benchmarks/bench_radii.py [--work runs/bench_radii] [--no-loo] [--loo-set r05] [--regressors wiping-tilt,...]
                                     [--control same-radius|one-set]

sample_logs' 12 demonstrators were all asked for 5.00 cm, so ``wiping-tilt-radius`` learns α ≈ 0.007 and
the policy ignores ``--circle-radius``. Here the data are asked for three radii (the design,
``benchmarks/bench_radii_design.md``, was fixed before any figure): ``lwcpl synth --mode human`` sets of 12
orientations at 0.04 / 0.05 / 0.06 m, seeds 101 / 102 / 103, synth defaults otherwise; the union (36
demonstrations, named r04_wipe_NN …) ingested and estimated as `lwcpl pipeline` does; r05_wipe_12 held out.

For the default regressors (``wiping-tilt``) and ``wiping-tilt-radius`` it prints: the held-out replay
(bench_generalise part 1's, the report's: 600 steps under its estimated constraint, context = its ingest
radius) radius error and share inside the fields, its nUPE against the 0.05 set's truth, the
leave-one-out over the training demonstrations (fit on the others, replay the one left out), the learnt r₀ and α of
the global model (``regressors.learnt_radius``), and PyBullet replays (flat, `lwcpl simulate`'s
defaults) with ``--circle-radius`` 0.04 and 0.07: the radius wiped. One process; CPU times are
``time.process_time``. ``--control same-radius``: the same three seeds (so the same 36 orientations), all
asked 0.05 m, named c101 / c102 / c103, c102_wipe_12 held out; ``--control one-set``: the c102 set alone
(12 orientations, 11 training demonstrations).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from pathlib import Path
from typing import Any

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_generalise import _demo_replay, _truth_args  # noqa: E402

from lwcpl_cli.metrics import truth_metrics  # noqa: E402
from lwcpl_cli.regressors import RADIUS_LEARNT, learnt_radius  # noqa: E402
from lwcpl_cli.robots import load_robot  # noqa: E402
from lwcpl_cli.workflow.steps import estimate_dataset, fit_policy  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
#: tag -> (asked radius (m), synth seed); fixed before any figure (bench_radii_design.md)
SETS = {"r04": (0.04, 101), "r05": (0.05, 102), "r06": (0.06, 103)}
HELD = "r05_wipe_12"
#: the control (``--control``, bench_radii_design.md, written before its figures): the same seeds, so the same
#: 36 orientations and demonstrators, all asked 0.05 m; c102 is the r05 set itself
CONTROL_SETS = {"c101": (0.05, 101), "c102": (0.05, 102), "c103": (0.05, 103)}
CONTROL_HELD = "c102_wipe_12"
#: the baseline of both (``--control one-set``): the r05 set alone (12 orientations, one asked radius), as sample_logs
ONE_SET = {"c102": (0.05, 102)}
#: --control -> (sets, held-out demonstration, the folder of links to the union's logs)
DATA = {"": (SETS, HELD, "union"), "same-radius": (CONTROL_SETS, CONTROL_HELD, "union_control"),
        "one-set": (ONE_SET, CONTROL_HELD, "union_one_set")}
REGRESSORS = ("wiping-tilt", "wiping-tilt-radius")
SIM_RADII = (0.04, 0.07)


def make_data(work: Path, robot: Any, sets: dict[str, tuple[float, int]], name: str) -> tuple[Path, dict[str, Any]]:
    """The synth sets (made once, reused) and a folder ``name`` of links to their logs under unique names."""
    from lwcpl_cli.artifacts.truth import read_truth
    from lwcpl_cli.synth.generate import synth_human
    from lwcpl_cli.synth.human import HumanConfig
    from lwcpl_cli.synth.truth import derive_truth

    union = work / name
    union.mkdir(parents=True, exist_ok=True)
    truths = {}
    for tag, (radius, seed) in sets.items():
        out = work / tag
        if not (out / "truth.h5").exists():
            synth_human(out, robot, HumanConfig(radius=radius), seed=seed, force=True)
        for log in sorted(out.glob("wipe_*.mcap")):
            link = union / f"{tag}_{log.name}"
            if not link.exists():
                link.symlink_to(log.resolve())
        truths[tag] = derive_truth(read_truth(out / "truth.h5"))
    return union, truths


def constraints(union: Path, robot: Any) -> Any:
    from lwcpl_cli.ingest.log_ingest import IngestOptions, ingest_logs

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds, _ = ingest_logs(sorted(union.glob("*.mcap")), robot, IngestOptions())
        return estimate_dataset(ds, robot=robot)


def fit(cs: Any, robot: Any, exclude: list[str], regressors: str) -> Any:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fit_policy(cs, exclude=exclude, robot=robot, regressors=regressors).policy


def held_nupe(truths: dict[str, Any], cs: Any, pol: Any, held: str = HELD) -> float:
    """nUPE of the held-out demo against its own set's truth (where it is named wipe_12)."""
    from dataclasses import replace

    d = next(x for x in cs.demos if x.name == held)
    tag, own = held.split("_", 1)
    return float(truth_metrics(**_truth_args(truths[tag], replace(d, name=own), pol))["nUPE"])


def sim_radius(pol: Any, work: Path, reg: str, circle_radius: float) -> float:
    """Radius wiped (fitted circle, cm) by `lwcpl simulate POLICY --circle-radius R` (flat, defaults)."""
    from lwcpl_cli.artifacts.policy import write_policy
    from lwcpl_cli.sim.replay import ReplayOptions, load_sim_policy, replay

    path = work / f"policy_{reg}.h5"
    write_policy(path, pol, force=True)
    policy, robot = load_sim_policy(path)
    res = replay(policy, robot, ReplayOptions(circle_radius=circle_radius))
    return 100.0 * float(res.metrics.as_dict()["circle_radius"])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", default=str(ROOT / "runs" / "bench_radii"), help="folder for the synth sets and policies")
    ap.add_argument("--no-loo", action="store_true", help="skip the leave-one-out over the training demonstrations")
    ap.add_argument("--loo-set", default="", help="LOO: replay only the training demonstrations of this set (r04, r05, r06; "
                    "c101 …; each still fitted on all the other training demonstrations)")
    ap.add_argument("--regressors", default=",".join(REGRESSORS), help="comma list of regressors to measure")
    ap.add_argument("--control", choices=("same-radius", "one-set"), help="same-radius: the same three seeds "
                    "(orientations), all asked 0.05 m; one-set: the 0.05 m set alone (12 orientations)")
    args = ap.parse_args(argv)
    sets, held, union_name = DATA[args.control or ""]
    work = Path(args.work)
    robot = load_robot("iiwa")
    t0 = time.process_time()
    union, truths = make_data(work, robot, sets, union_name)
    cs = constraints(union, robot)
    radii = {d.name: d.circle.radius for d in cs.demos}
    print(f"# bench_radii: {len(cs.demos)} demonstrations ({', '.join(f'{t} {r:.2f} m seed {s}' for t, (r, s) in sets.items())}), "
          f"{held} held out; data and estimation {time.process_time() - t0:.0f} s CPU")
    for tag in sets:
        rs = [100 * v for k, v in radii.items() if k.startswith(tag)]
        print(f"ingest radii of {tag}: {min(rs):.2f}–{max(rs):.2f} cm (median {np.median(rs):.2f})")
    train = [n for n in cs.names() if n != held]
    loo_names = [n for n in train if n.startswith(args.loo_set)]
    print(f"\n| regressors | held-out radius error | inside fields | nUPE | LOO ({len(loo_names)} of the {len(train)}): within ±10 % / inside / both / "
          "median abs error | r₀ (cm), α | PyBullet --circle-radius 0.04 / 0.07: wiped (cm) | CPU s |")
    print("|---|---|---|---|---|---|---|---|")
    for reg in args.regressors.split(","):
        t1 = time.process_time()
        pol = fit(cs, robot, [held], reg)
        err, inside = _demo_replay(robot, pol, cs, held)
        nupe = held_nupe(truths, cs, pol, held)
        law = "–"
        if reg in RADIUS_LEARNT:
            r0, alpha = learnt_radius(pol.global_params_)
            law = f"{100 * float(np.ravel(r0)[0]):.2f}, {float(np.ravel(alpha)[0]):.3f}"
        loo = "–"
        if not args.no_loo:
            res = [_demo_replay(robot, fit(cs, robot, [held, j], reg), cs, j) for j in loo_names]
            worst = sorted(((abs(e), j, e) for (e, _), j in zip(res, loo_names, strict=True)), reverse=True)[:3]
            loo = (f"{sum(abs(e) <= 0.1 for e, _ in res)}/{len(res)} / {sum(i >= 1.0 for _, i in res)}/{len(res)} / "
                   f"**{sum(abs(e) <= 0.1 and i >= 1.0 for e, i in res)}/{len(res)}** / "
                   f"{100 * np.median([abs(e) for e, _ in res]):.1f} % (worst "
                   + ", ".join(f"{j} {100 * e:+.1f} %" for _, j, e in worst) + ")")
        sims = " / ".join(f"{sim_radius(pol, work, reg, r):.2f}" for r in SIM_RADII)
        print(f"| {reg} | {100 * err:+.1f} % | {100 * inside:.0f} % | {nupe:.4f} | {loo} | {law} | {sims} | "
              f"{time.process_time() - t1:.0f} |", flush=True)
    print(f"\n{time.process_time() - t0:.0f} s of CPU in all")
    return 0


if __name__ == "__main__":
    sys.exit(main())
