"""Prototype: the posture-gain ridge chosen per fit by the evidence (MacKay's fixed point), not by
leave-one-orientation-out.

Why: every leave-one-orientation-out figure scores a held-out orientation in the directions its own
constraint shows, and Table I's error lies in the directions the test constraint hides (part 4), so those
figures cannot see what the ridge does there (posture_hidden_ridge.py: both scores prefer less
regularisation than the test would). The evidence (type-II maximum likelihood) reads the prior's spread
from the *well-determined* gains, how far they sit from the prior (the global model; its own gains from
−g·I), and applies that spread to all of them, the hidden ones too: the exchangeability a ridge assumes.

With unit weights per sample, model m pays s·Σ_k w_km·‖G_m − G_0‖² (the library's slope_ridge s). The
noise precision β and s follow the fixed point (Bishop, PRML 3.5.2), pooled over the models:
γ_m = n_G − s·Σw_m·tr[(A_m)⁻¹]_GG with A_m the model's regularised normal matrix,
s = Σγ_m / (β·Σ_m Σw_m·‖ΔG_m‖²), β = (N − Σ_m (P − n_G + γ_m)) / RSS, N = Σ_m Σ_k w_km·rank(P_k).

Rule (declared before the first run): validation seeds 1, 2 and 3 (30 trials each, Nc = 8, LWCPL wiping,
pull prior); the evidence's choice is worth taking further only if its summed test nUPE over them is below
the pull 1e-3 rule's (3.24 + 3.84 + 2.58 = 9.66).

    python benchmarks/prototypes/posture_evidence.py range 30 1 pull

Measured, not kept in the library (benchmarks/results/README.md).
"""
import os
import sys
import warnings

sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[1]))
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one BLAS thread, as the other benchmarks
import bench_generalise as G
import numpy as np

import lwcpl_cli.locally_weighted as LW
from lwcpl_cli.metrics import truth_metrics
from lwcpl_cli.robots import load_robot


def evidence_slope(pol, q, y, proj, centre, radius, states, *, start=1e-5, iterations=50):
    """(s, fitted (glob, params), history) by the pooled fixed point."""
    r = pol._psi_factors(q, centre, radius, None, states).project(LW.projection_targets(pol.method, y, proj))
    weights = pol.fields.weights(q)
    w_all = pol._with_global(weights)
    gram, rhs = LW.normal_equations(r, y, w_all)
    wsum = w_all.sum(axis=0)
    n = q.shape[1]
    cols = LW.slope_columns(pol.regressors, n)
    p = rhs.shape[1]
    n_g = int(cols.sum())
    ranks = np.round(np.einsum("kii->k", proj)) if proj is not None else np.full(q.shape[0], n)
    n_obs = float(np.sum(w_all * ranks[:, None]))
    m = weights.shape[1]
    s = start
    history = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for _ in range(iterations):
            glob, params = pol._solve(gram.copy(), rhs.copy(), wsum, s, n)
            allp = np.vstack([params, glob[None]])
            prior = LW.posture_pull_gains(gram[m], rhs[m], pol.regressors, n) if pol.posture_prior == "pull" else np.zeros(p)
            target = np.vstack([np.broadcast_to(glob, params.shape), prior[None]])
            delta2 = np.sum(((allp - target)[:, cols]) ** 2, axis=1)
            # the regularised normal matrices, as _solve_normal_equations builds them
            a = gram.copy()
            diag = np.einsum("mpp->mp", gram)
            rel = np.r_[np.full(m, pol.ridge), LW.GLOBAL_RIDGE]
            a[:, np.arange(p), np.arange(p)] += (rel * (diag.sum(axis=1) / p + 1e-12))[:, None] + s * wsum[:, None] * cols[None]
            inv_diag = np.einsum("mpp->mp", np.linalg.inv(a))
            gamma = n_g - s * wsum * inv_diag[:, cols].sum(axis=1)
            # residual: Σ_k w_km ‖y_k − R_k b_m‖² = bᵀGb − 2 bᵀr + Σ w y², per model
            yy = np.einsum("km,k->m", w_all, np.sum(y**2, axis=1))
            rss = float(np.sum(np.einsum("mp,mpq,mq->m", allp, gram, allp) - 2 * np.sum(allp * rhs, axis=1) + yy))
            beta = (n_obs - float(np.sum(p - n_g + gamma))) / max(rss, 1e-300)
            s_new = float(np.sum(gamma)) / (beta * float(np.sum(wsum * delta2)))
            history.append((s, float(np.sum(gamma)), beta))
            if abs(np.log(s_new / s)) < 1e-3:
                s = s_new
                break
            s = s_new
        fit = pol._solve(gram.copy(), rhs.copy(), wsum, s, n)
    return s, fit, history


if __name__ == "__main__":
    robot = load_robot("iiwa")
    trials = list(range(int(sys.argv[2]))) if sys.argv[1] == "range" else [int(a) for a in sys.argv[1].split(",")]
    rest = sys.argv[3:] if sys.argv[1] == "range" else sys.argv[2:]
    G.TRIAL_SEED[0] = int(rest[0])
    prior = rest[1]
    reg = rest[2] if len(rest) > 2 else "wiping"
    tests, chosen = [], []
    for t in trials:
        d = G.protocol_trial(robot, t)
        tr, te = d["train"], d["test"]
        fields = G._fields({}, tr.q, d["seed"])
        pol = G._policy(robot, "lwcpl", reg, {"posture_prior": prior}, fields, d["seed"], tr, d["states"])
        s, (pol.global_params_, pol.params_), hist = evidence_slope(pol, tr.q, tr.ns, tr.N, tr.centre, tr.radius, d["states"])
        m = truth_metrics(te["pi"], te["ns"], te["N"], pol.predict(te["q"], centre=te["centre"], radius=te["radius"]))
        tests.append(100 * m["nUPE"])
        chosen.append(s)
        print(f"# trial {t}: s {s:.3g} after {len(hist)} iterations, γ {hist[-1][1]:.1f}, test nUPE {tests[-1]:.2f}", flush=True)
    print(f"{prior} evidence: s median {np.median(chosen):.3g} (range {min(chosen):.3g} … {max(chosen):.3g}) "
          f"test mean {np.mean(tests):.2f} median {np.median(tests):.2f}", flush=True)
