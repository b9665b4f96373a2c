"""The constraint estimators side by side against ground truth: closed form, surface model, auto.

    python benchmarks/bench_estimators.py [--trials 3] [--out benchmarks/results/bench_estimators.txt]

Prints, in one run (every figure is max over samples of |Ñ − N|, the largest entry):
1. the benchmark protocol (12 orientations per trial, 25 × 150 samples at 50 Hz, noise on ts
   and ns as in Fig. 3): the median over trials × orientations at 0-20 % noise;
2. human-mode demonstrations as lwcpl ingests them: sample_logs/ (default ingest and
   --smooth 0) and fresh `lwcpl synth` logs at 50 Hz and 100 Hz with the stated sensor model
   (1e-5 rad encoders, the driver's velocities), u differentiated from the positions: how many
   of 12 are within 1e-2;
3. the ground-truth-free checks (halves ΔÑ, Φ_A share) of each model against the truth over
   every estimate of 1-2: the share of broken estimates (error > 0.1) they flag and of good
   ones they flag wrongly;
4. free motion (random smooth joint paths, no constraint): the rank each model answers;
5. curved surfaces (spheres of 0.1-1 m touching the plane, noise-free): what each model
   gives and whether auto warns — neither model represents a sphere;
6. time per demonstration of each model.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from _truth import free_motion, surface_demo  # noqa: E402

from lwcpl_cli.artifacts.dataset import read_dataset  # noqa: E402
from lwcpl_cli.artifacts.truth import read_truth  # noqa: E402
from lwcpl_cli.synth.truth import derive_truth  # noqa: E402
from lwcpl_cli.constraint_models import estimate  # noqa: E402
from lwcpl_cli.robots import load_robot  # noqa: E402
from lwcpl_cli.synth.protocol import ProtocolConfig, observe, simulate_protocol  # noqa: E402

MODELS = ("closed-form", "surface", "auto")
LEVELS = (0.0, 0.05, 0.10, 0.15, 0.20)


def lwcpl(*args: str) -> None:
    subprocess.run([sys.executable, "-m", "lwcpl_cli", "-q", *args], check=True)


def run_estimates(robot, q, u, truth_n, normal=None):
    out = {}
    for m in MODELS:
        t0 = time.perf_counter()
        e = estimate(robot, q, u, model=m, circle_normal=normal)
        out[m] = (float(np.abs(e.N - truth_n).max()), e.diagnosis.undetermined, time.perf_counter() - t0, e)
    return out


def protocol(robot, trials: int, log: list[str], records: list) -> None:
    log.append("## 1. benchmark protocol (12 orientations, noise on ts and ns), median max|Ñ−N| over "
               f"{trials} trials × 12 orientations")
    log.append("| noise % | " + " | ".join(MODELS) + " | auto kept surface |")
    log.append("|---|" + "---|" * (len(MODELS) + 1))
    for level in LEVELS:
        errs = {m: [] for m in MODELS}
        kept = 0
        for trial in range(trials):
            truth = simulate_protocol(robot, ProtocolConfig(orientations=12), seed=100 + trial)
            ds = observe(truth, level, seed=100 + trial)
            for d in ds.demos:
                res = run_estimates(robot, d.q, d.u, truth.demos[d.name].N, d.circle.normal)
                for m in MODELS:
                    errs[m].append(res[m][0])
                    records.append((m, res[m][0], res[m][1], res[m][2], len(d.q)))
                kept += res["auto"][3].model == "surface"
        log.append(f"| {100 * level:.0f} | " + " | ".join(f"{np.median(errs[m]):.2g}" for m in MODELS)
                   + f" | {kept}/{trials * 12} |")


def human(robot, log: list[str], records: list) -> None:
    log.append("\n## 2. human mode as ingested: demonstrations (of 12) with max|Ñ−N| ≤ 1e-2, and the worst")
    log.append("| logs | ingest | " + " | ".join(MODELS) + " |")
    log.append("|---|---|" + "---|" * len(MODELS))
    with tempfile.TemporaryDirectory() as tmp:
        tmp_p = Path(tmp)
        cases = [("sample_logs (100 Hz)", ROOT / "sample_logs", [])]
        for rate in (50, 100):
            out = tmp_p / f"synth{rate}"
            lwcpl("synth", "--out", str(out), "--orientations", "12", "--seed", "11", "--rate", str(rate))
            cases.append((f"lwcpl synth --rate {rate} --seed 11", out, []))
        for name, folder, _ in cases:
            truth = derive_truth(read_truth(folder / "truth.h5"))
            for label, extra in (("default (--velocity auto)", []), ("--smooth 0", ["--smooth", "0"]),
                                 ("--velocity positions", ["--velocity", "positions"])):
                path = tmp_p / f"ds_{abs(hash((name, label)))}.h5"
                lwcpl("ingest", *map(str, sorted(folder.glob("*.mcap"))), "-o", str(path), *extra)
                ds = read_dataset(path)
                errs = {m: [] for m in MODELS}
                for d in ds.demos:
                    at = truth.demos[d.name].at(d.t)
                    res = run_estimates(robot, d.q, d.u, at["N"], d.circle.normal if d.circle else None)
                    for m in MODELS:
                        errs[m].append(res[m][0])
                        records.append((m, res[m][0], res[m][1], res[m][2], len(d.q)))
                log.append(f"| {name} | {label} | " + " | ".join(
                    f"{sum(e <= 1e-2 for e in errs[m])}/12 (worst {max(errs[m]):.2g})" for m in MODELS) + " |")


def checks(records: list, log: list[str]) -> None:
    log.append("\n## 3. ground-truth-free checks against the truth (every estimate of 1 and 2)")
    log.append("| model | broken (> 0.1) flagged | good flagged |")
    log.append("|---|---|---|")
    for m in MODELS:
        rows = [(e, f) for mm, e, f, _, _ in records if mm == m]
        bad = [f for e, f in rows if e > 0.1]
        good = [f for e, f in rows if e <= 0.1]
        log.append(f"| {m} | {sum(bad)}/{len(bad)} | {sum(good)}/{len(good)} |")


def free(robot, log: list[str]) -> None:
    log.append("\n## 4. free motion (10 random smooth joint paths, 2000 samples at 100 Hz, 1e-3 rad/s noise): rank answered")
    ranks = {m: [] for m in MODELS}
    for seed in range(10):
        q, u = free_motion(seed)
        for m in MODELS:
            ranks[m].append(estimate(robot, q, u, model=m).rank)
    for m in MODELS:
        log.append(f"- {m}: ranks {ranks[m]}")


def curved(robot, log: list[str]) -> None:
    log.append("\n## 5. spheres (noise-free, 6 × 150 samples): median over samples of max|Ñ−N|, kept model, warned")
    log.append("| sphere R m | seed | closed form | surface | auto kept | auto warned | held-out ratio |")
    log.append("|---|---|---|---|---|---|---|")
    for radius in (1.0, 0.4, 0.2, 0.1):
        for seed in (0, 1):
            d = surface_demo(robot, 0.2, -0.1, np.random.default_rng(seed), n_traj=6, sphere_radius=radius)
            est = {m: estimate(robot, d.q, d.u, model=m) for m in MODELS}
            med = {m: float(np.median(np.abs(e.N - d.N).max(axis=(1, 2)))) for m, e in est.items()}
            a = est["auto"]
            log.append(f"| {radius} | {seed} | {med['closed-form']:.2g} | {med['surface']:.2g} | {a.model} | "
                       f"{'yes' if a.warnings else 'no'} | {a.checks.get('cv_ratio') or float('nan'):.3g} |")


def timing(records: list, log: list[str]) -> None:
    log.append("\n## 6. time per demonstration (wall, this machine; kinematics included)")
    for m in MODELS:
        t = np.array([r[3] for r in records if r[0] == m])
        k = np.array([r[4] for r in records if r[0] == m])
        log.append(f"- {m}: median {1e3 * np.median(t):.1f} ms, {k.sum() / t.sum():,.0f} samples/s over {len(t)} estimates")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=3)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    robot = load_robot("iiwa")
    log: list[str] = [f"# bench_estimators: `python benchmarks/bench_estimators.py --trials {args.trials}`\n"]
    records: list = []
    t0 = time.perf_counter()
    protocol(robot, args.trials, log, records)
    human(robot, log, records)
    checks(records, log)
    free(robot, log)
    curved(robot, log)
    timing(records, log)
    log.append(f"\n(total {time.perf_counter() - t0:.0f} s)")
    text = "\n".join(log) + "\n"
    print(text)
    if args.out:
        args.out.write_text(text)


if __name__ == "__main__":
    main()
