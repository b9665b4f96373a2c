"""Each demonstration's context radius as a latent: one fixed effect per circle in a global fit (prototype).

    python benchmarks/prototypes/latent_radius.py human [--work runs/bench_radii]   # rule parts 1, 2
    python benchmarks/prototypes/latent_radius.py SEED                              # rule part 3 (1, 2, 3)
    python benchmarks/prototypes/latent_radius.py human|SEED --library              # the same with the library's
    python benchmarks/prototypes/latent_radius.py estimates=SEED                    # the library's estimates, protocol

**Why.** The wiping regressors take the circle's radius r as an input, Ψ_κ = [c⊥, c(1 − r/‖c‖)] (eq. 36), and
the logs hold only the radius each demonstrator drew (the ingest circle's). Under its constraint the law runs
up to ±9 % off the radius it is given (fourth session), so the drawn radius is the asked one plus an offset
that differs from demonstration to demonstration: an error in a regressor, which biases the circle gain k
towards zero (sample_logs: k = 6.99 against the truth's 8; fitted with the asked 5.00 cm instead, 7.59).
Treat each circle's asked radius as unknown: since c(1 − r/‖c‖) = c − r·c/‖c‖, a global fit with the column
J⁺c and one column −J⁺c/‖c‖ per circle (a fixed effect β_g) is linear, and r̂_g = β_g / k. The local models
are then fitted with r̂_g as each circle's context. At prediction nothing changes (r is given, as now).

**The rule, declared before these figures were run** (written in this docstring and committed first; seen
before: sample_logs' wipe_12 replay +10.0 % and nUPE 0.100 against 0.163, wipe_02 +8.1 %, its LOO 9/11 both
with median 4.7 % against 3.9 %, all from the ALS and global prototypes of /tmp): the latent radius becomes the
default for the wiping families if on the three human-mode validation sets (bench_radii's control sets, seeds
101–103, all asked 0.05 m, 12 orientations; never sample_logs, never seed 0), each of the first 11
orientations held out in turn (the last left out, as the pipeline does):
1. the held-out truth nUPE is lower in median over the 33 fits, and lower in median in at least 2 of the 3 sets;
2. the report's replay (the ingest radius as the context) within ±10 % and inside the fields all along drops
   by at most 1 of 33;
3. Table I LWCPL wiping mean nUPE on validation seeds 1–3 (30 trials at Nc = 8) rises by at most 5 % in each;
and, if adopted, `lwcpl simulate --circle-radius 0.04 / 0.07` must still wipe within ±10 % of the asked radius.

Issue 12, session 9 (benchmarks/results/README.md, "Ninth session").
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
import warnings
from pathlib import Path
from typing import Any

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one BLAS thread, as the other benchmarks
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import bench_generalise as G  # noqa: E402
import numpy as np  # noqa: E402

from lwcpl_cli.kinematics import tool_states  # noqa: E402
from lwcpl_cli.locally_weighted import SLOPE_RIDGE, LocallyWeightedPolicy, slope_columns  # noqa: E402
from lwcpl_cli.metrics import truth_metrics  # noqa: E402
from lwcpl_cli.robots import load_robot  # noqa: E402


def latent_radii(robot: Any, q: Any, ns: Any, proj: Any, centre: Any, radius: Any, regressors: str = "wiping-tilt",
                 states: Any = None) -> Any:
    """Per sample, the latent radius of its circle (samples grouped by their (centre, radius)); (K,)."""
    states = states if states is not None else tool_states(robot, q)
    keys = np.concatenate([centre, np.asarray(radius, float)[:, None]], axis=1)
    _, groups = np.unique(np.round(keys, 12), axis=0, return_inverse=True)
    groups = groups.ravel()
    pol = LocallyWeightedPolicy(robot, regressors=regressors)
    psi0 = pol._psi_factors(q, centre, 0.0, None, states).dense()
    unit = psi0[:, :, 1] - pol._psi_factors(q, centre, 1.0, None, states).head[:, :, 1]  # J⁺ c/‖c‖
    r = np.einsum("kij,kjp->kip", proj, psi0)
    u = -np.einsum("kij,kj->ki", proj, unit)
    n_g, p = groups.max() + 1, psi0.shape[2]
    x = np.zeros((q.shape[0], q.shape[1], p + n_g))
    x[:, :, :p] = r
    x[np.arange(q.shape[0]), :, p + groups] = u
    a, y = x.reshape(-1, p + n_g), ns.reshape(-1)
    gram = a.T @ a
    gram[np.diag_indices(p)] += SLOPE_RIDGE * q.shape[0] * slope_columns(regressors, q.shape[1])
    gram[np.diag_indices(p + n_g)] += 1e-10 * np.trace(gram) / (p + n_g)
    theta = np.linalg.solve(gram, a.T @ y)
    k = theta[1]
    if k <= 0:
        return np.asarray(radius, float)
    return np.maximum(theta[p:][groups] / k, 0.0)


def _with_radii(cs: Any, radii: dict[str, float]) -> Any:
    return dataclasses.replace(cs, demos=[dataclasses.replace(d, circle=dataclasses.replace(
        d.circle, radius=radii.get(d.name, d.circle.radius))) for d in cs.demos])


#: with --library: the library's context_radius ("latent" or "measured") instead of this prototype's estimate
LIBRARY = [False]


def fit_set(cs: Any, robot: Any, exclude: list[str], latent: bool) -> Any:
    if LIBRARY[0]:
        return G._fit(cs, robot, exclude, {"context_radius": "latent" if latent else "measured"})
    if not latent:
        return G._fit(cs, robot, exclude, {"context_radius": "measured"})
    train = [d for d in cs.demos if d.name not in exclude]
    cat = np.concatenate
    q = cat([d.q for d in train])
    rad = latent_radii(robot, q, cat([d.estimate.ns_u for d in train]), cat([d.estimate.N for d in train]),
                       cat([np.tile(d.circle.centre, (len(d.q), 1)) for d in train]),
                       cat([np.full(len(d.q), d.circle.radius) for d in train]))
    starts = np.cumsum([0] + [len(d.q) for d in train])
    return G._fit(_with_radii(cs, {d.name: float(rad[s]) for d, s in zip(train, starts, strict=False)}), robot,
                  exclude, {"context_radius": "measured"})


def human(work: Path) -> None:
    from bench_radii import CONTROL_SETS, constraints, make_data

    from lwcpl_cli.workflow.steps import truth_at

    robot = load_robot("iiwa")
    print("| set | context | held-out nUPE median / mean (11) | within ±10 % and inside all along | median abs radius error | CPU s |")
    print("|---|---|---|---|---|---|")
    for tag, spec in CONTROL_SETS.items():
        _, truths = make_data(work, robot, {tag: spec}, f"union_{tag}")
        cs = constraints(work / tag, robot)
        truth = truths[tag]
        names = cs.names()
        for latent in (False, True):
            t0 = time.process_time()
            nupe, rep = [], []
            for j in names[:-1]:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    pol = fit_set(cs, robot, [names[-1], j], latent)
                d = next(x for x in cs.demos if x.name == j)
                t = truth_at(truth, d)
                m = truth_metrics(t["pi"], t["ns"], t["N"], pol.predict(d.q, centre=d.circle.centre, radius=d.circle.radius))
                nupe.append(m["nUPE"])
                rep.append(G._demo_replay(robot, pol, cs, j))
            both = sum(abs(e) <= 0.1 and i >= 1.0 for e, i in rep)
            print(f"| {tag} | {'latent' if latent else 'measured'} | {np.median(nupe):.4f} / {np.mean(nupe):.4f} | "
                  f"{both}/{len(rep)} | {100 * np.median([abs(e) for e, _ in rep]):.1f} % | {time.process_time() - t0:.0f} |",
                  flush=True)
            print("  per demo nUPE: " + " ".join(f"{v:.3f}" for v in nupe), flush=True)


def protocol(seed: int) -> None:
    robot = load_robot("iiwa")
    G.TRIAL_SEED[0] = seed
    for latent in (False, True):
        res = []
        t0 = time.process_time()
        for t in range(30):
            d = G.protocol_trial(robot, t)
            tr, te = d["train"], d["test"]
            params = {"context_radius": "latent" if latent and LIBRARY[0] else "measured"}
            if latent and not LIBRARY[0]:
                tr = dataclasses.replace(tr, radius=latent_radii(robot, tr.q, tr.ns, tr.N, tr.centre, tr.radius,
                                                                 "wiping", d["states"]))
            pol = G._policy(robot, "lwcpl", "wiping", params, G._fields({}, tr.q, d["seed"]), d["seed"], tr, d["states"])
            m = truth_metrics(te["pi"], te["ns"], te["N"], pol.predict(te["q"], centre=te["centre"], radius=te["radius"]))
            res.append(100 * m["nUPE"])
        print(f"seed {seed} lwcpl wiping {'latent' if latent else 'measured'}: nUPE mean {np.mean(res):.2f} "
              f"median {np.median(res):.2f}  cpu {time.process_time() - t0:.1f}s", flush=True)


def protocol_estimates(seed: int) -> None:
    """How far the library's estimates land from the protocol's exact contexts (LWCPL, wiping, Nc = 8, 30 trials)."""
    robot = load_robot("iiwa")
    G.TRIAL_SEED[0] = seed
    rel: list[float] = []
    for t in range(30):
        d = G.protocol_trial(robot, t)
        tr = d["train"]
        pol = G._policy(robot, "lwcpl", "wiping", {}, G._fields({}, tr.q, d["seed"]), d["seed"], tr, d["states"])
        rel += list(np.abs(pol.context_radii_[:, 4] / pol.context_radii_[:, 3] - 1))
    r = 100 * np.array(rel)
    print(f"seed {seed}: {r.size} circles estimated; |r̂/r − 1| median {np.median(r):.1f} %, 90th percentile "
          f"{np.percentile(r, 90):.1f} %, max {r.max():.1f} %")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("what", help="human, a validation seed, or estimates=SEED")
    ap.add_argument("--library", action="store_true", help="the library's context_radius, not this prototype's")
    ap.add_argument("--work", default=str(Path(__file__).resolve().parents[2] / "runs" / "bench_radii"))
    args = ap.parse_args()
    LIBRARY[0] = args.library
    if args.what == "human":
        human(Path(args.work))
    elif args.what.startswith("estimates="):
        protocol_estimates(int(args.what.split("=")[1]))
    else:
        protocol(int(args.what))
