"""Prototype: a posture-gain ridge in the directions each local model's data hide.

Each sample k shows the posture part's output only through C_k = P_k B_k (P_k = Ñ_k for LWCPL, B_k the
regressors' basis: N_ρ for the wiping family). Model m's data observe an output direction v with the
share v^T O_m v, O_m = Σ_k w_km C_k^T C_k / Σ_k w_km, and hide H_m = I − O_m. The ridge
``hidden`` · Σ_k w_km · tr((G_m − G_0)^T H_m (G_m − G_0)) pulls the gains G_m (output × input) towards the
global model's G_0 in those directions only, beside the library's isotropic posture-gain ridge (``iso``).
The isotropic ridge also pulls the well-observed gains, which a held-out orientation's error sees, so the
leave-one-orientation-out figure prefers it weak; this one leaves them to the data. In each
leave-one-orientation-out fold H_m is recomputed without the held-out orientation, as at test time.

Settings: (local isotropic ridge, hidden ridge, the global model's isotropic ridge); the library uses one
isotropic ridge for both models and no hidden ridge.

First rule (declared before any figure of this script was run; issue 12, session 8): on validation seeds 1
and 2 (30 trials each, Nc = 8, LWCPL wiping, pull prior), the setting with the least summed
leave-one-orientation-out error (part 3c's figure); adopted for the benchmark's seed 0 only if it is the
least on both seeds and its test nUPE there is below the isotropic pull 1e-3 rule's (3.24 / 3.84). Run on
a first grid: it picked (1e-4, 0, 0.1 … 1), test 3.73 / 4.26, so nothing was adopted by it.

Second rule (declared after that, before seed 3 was run): the previous session's hidden-direction score
(``hidden-LOO``, posture_hidden_loo.py) summed over validation seeds 1, 2 and 3 picks the setting; seed 3
is new. Adopted for seed 0 only if its summed test nUPE over the three seeds is below the pull 1e-3
rule's.

Third, a design with no constant to choose (declared after the two rules above had been run on seeds 1-3,
whose test figures had shown a plateau of good settings with the global model at the restricted pull model
and a hidden ridge of 0.01 … 10): the global model *is* the restricted model (its gains exactly −g·I; the
``1e4`` global ridge here), and each local model's hidden ridge is scaled by its own posture variance
(mean over joints, weighted; ``hidden variance``): a direction the model's data observe with share o is held
at the prior where (1 − o)·v_m outweighs o·var(q_j), i.e. where less than about half the model's weight
observes it. Declared before seed 0 or sample_logs were run with it: it becomes the library's default only if
(i) its summed LWCPL wiping test nUPE over validation seeds 1-3 is below the pull 1e-3 rule's (9.66),
(ii) sample_logs' leave-one-orientation-out "both" count (part 1) is not below the default's (9/11) and
(iii) LWCPL's wiping nUPE stays below LWCCL's on the validation seeds.

    python benchmarks/prototypes/posture_hidden_ridge.py range 30 1 pull   # trials 0-29 of seed 1
    python benchmarks/prototypes/posture_hidden_ridge.py range 30 1 pull wiping lwccl short   # a short grid, LWCCL

What the library made of it (changed after seed 0 had first been run, for exactness, not for a figure; the
library's posture_prior="pull-hidden", measured by posture_validation.py, differs from this script's
``hidden variance`` rows): the global model is the pull prior's (its gains pulled towards −g·I, not held
there), the hidden share counts only what the regressors' basis carries and the projector removes
(Bᵀ(I − PᵀP)B, so DPL hides nothing), and where no sample shows a direction the offset follows the
gains through the global model's prediction at the model's mean posture (a tie-break, HIDDEN_ANCHOR).
This script's own solve builds its prior only for ``pull``, so it does not run the library's design.

Measured on validation seeds only (benchmarks/results/README.md, "Eighth session").
"""
import os
import sys
import warnings

sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[1]))
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one BLAS thread, as the other benchmarks
import bench_generalise as G
import numpy as np
from posture_hidden_loo import hidden_shares

import lwcpl_cli.locally_weighted as LW
from lwcpl_cli.metrics import truth_metrics
from lwcpl_cli.regressors import CIRCLE_COLUMNS
from lwcpl_cli.robots import load_robot


def hidden_penalty(s: np.ndarray, wsum: np.ndarray, n: int, p: int, head: int) -> np.ndarray:
    """(M, P, P): I_n ⊗ H_m on the gain block (column head + a·n + j: input a, output j), H_m = I − O_m."""
    obar = s / np.maximum(wsum, 1e-300)[:, None, None]
    hide = np.eye(n)[None] - obar
    out = np.zeros((s.shape[0], p, p))
    for a in range(n):
        sl = slice(head + a * n, head + (a + 1) * n)
        out[:, sl, sl] = hide
    return out


def solve(pol, gram, rhs, wsum_all, s, iso, hidden, n, iso_global=None, var=None):
    """The library's solve (iso ridge, pull prior, ridge towards the global model) plus the hidden ridge;
    ``iso_global`` the global model's own posture-gain ridge (the library uses ``iso`` for both)."""
    m = s.shape[0]
    cols = LW.slope_columns(pol.regressors, n)
    iso_global = iso if iso_global is None else iso_global
    prior = LW.posture_pull_gains(gram[m], rhs[m], pol.regressors, n) if pol.posture_prior == "pull" else None
    glob = LW._solve_normal_equations(gram[m:].copy(), rhs[m:], LW.GLOBAL_RIDGE, prior,
                                      slope=(iso_global * wsum_all[m] * cols)[None] if iso_global > 0 else None)[0]
    p = rhs.shape[1]
    head = CIRCLE_COLUMNS.get(pol.regressors, 0)
    g, r = gram[:m].copy(), rhs[:m].copy()
    if hidden != 0:  # hidden < 0: the scale is each model's own posture variance (mean over joints), rad²
        scale = var if hidden < 0 else hidden
        pen = (scale * wsum_all[:m])[:, None, None] * hidden_penalty(s, wsum_all[:m], n, p, head)
        g += pen
        r += np.einsum("mpq,q->mp", pen, glob)
    slope = iso * wsum_all[:m, None] * cols[None, :] if iso > 0 else None
    return glob, LW._solve_normal_equations(g, r, pol.ridge, glob, slope=slope)


def run(pol, q, y, proj, groups, grid, centre, radius, states):
    """{setting: (LOO error, full-fit params)}"""
    fac = pol._psi_factors(q, centre, radius, None, states)
    proj = LW.projection_targets(pol.method, y, proj)
    r = fac.project(proj)
    n = q.shape[1]
    if proj is None:
        proj = np.broadcast_to(np.eye(n), (q.shape[0], n, n))
    c = r.basis if r.basis is not None else np.broadcast_to(np.eye(n), (q.shape[0], n, n))
    ctc = np.einsum("kji,kjl->kil", c, c)
    weights = pol.fields.weights(q)
    w_all = pol._with_global(weights)
    masks = [groups == g for g in np.unique(groups)]
    rows = [r.take(g) for g in masks]
    sums_of = [LW.normal_equations(r_g, y[g], w_all[g]) for r_g, g in zip(rows, masks, strict=True)]
    gram, rhs = (np.sum([e[i] for e in sums_of], axis=0) for i in (0, 1))
    s_all = np.einsum("km,kij->mij", weights, ctc)
    q1, q2 = weights.T @ q, weights.T @ q**2  # (M, n): Σ w q, Σ w q²

    def variance(wq1, wq2, ws):  # each model's weighted posture variance, mean over joints
        mean = wq1 / np.maximum(ws, 1e-300)[:, None]
        return np.maximum(wq2 / np.maximum(ws, 1e-300)[:, None] - mean**2, 0.0).mean(axis=1)
    wsum = w_all.sum(axis=0)
    # the previous prototype's hidden-direction score: the held-out error counted in the directions the remaining
    # orientations' projectors hide near each held-out sample
    hides = hidden_shares(weights, proj, masks)
    loo = {}
    hid = {}
    fits = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for setting in grid:
            iso, hidden, iso_g = setting
            err = herr = 0.0
            for g, r_g, (gram_g, rhs_g), hide in zip(masks, rows, sums_of, hides, strict=True):
                s_g = s_all - np.einsum("km,kij->mij", weights[g], ctc[g])
                ws_g = wsum - w_all[g].sum(axis=0)
                var_g = variance(q1 - weights[g].T @ q[g], q2 - weights[g].T @ q[g] ** 2, ws_g[: weights.shape[1]])
                _, params = solve(pol, gram - gram_g, rhs - rhs_g, ws_g, s_g, iso, hidden, n, iso_g, var_g)
                w = weights[g]
                mix = (w / np.maximum(w.sum(axis=1, keepdims=True), 1e-300)) @ params
                e = r_g.apply(mix) - y[g]
                err += float(np.sum(e**2))
                herr += float(np.einsum("ki,kij,kj->", e, hide, e))
            loo[setting] = err / float(np.sum(y**2))
            hid[setting] = herr / float(np.sum(y**2))
            fits[setting] = solve(pol, gram, rhs, wsum, s_all, iso, hidden, n, iso_g, variance(q1, q2, wsum[: weights.shape[1]]))
    return loo, hid, fits


if __name__ == "__main__":
    robot = load_robot("iiwa")
    trials = list(range(int(sys.argv[2]))) if sys.argv[1] == "range" else [int(a) for a in sys.argv[1].split(",")]
    sys.argv[1:] = sys.argv[1:] if sys.argv[1] == "range" else ["range", "0", *sys.argv[2:]]
    G.TRIAL_SEED[0] = int(sys.argv[3])
    prior = sys.argv[4]
    reg = sys.argv[5] if len(sys.argv) > 5 else "wiping"
    method = sys.argv[6] if len(sys.argv) > 6 else "lwcpl"
    # the library's isotropic ridge (local = global), then the global model's ridge apart, then the hidden ridge
    grid = [(c, 0.0, c) for c in (1e-5, 1e-4, 1e-3, 3e-3, 1e-2, 3e-2, 0.1)] \
        + [(c, 0.0, gg) for c in (1e-5, 1e-4, 1e-3) for gg in (0.1, 1.0)] \
        + [(c, h, gg) for c in (1e-5, 1e-4) for h in (1e-2, 0.1, 1.0, 10.0) for gg in (1e-5, 0.1, 1.0)]
    if len(sys.argv) > 7:  # a shorter grid: the library's pull 1e-3 and the hidden ridge's plateau
        grid = [(1e-3, 0.0, 1e-3), (1e-5, 0.1, 1.0), (1e-4, 0.1, 1.0), (1e-5, 0.01, 1.0), (1e-5, 1.0, 1.0),
                (1e-5, -1.0, 1e4), (1e-4, -1.0, 1e4), (1e-3, -1.0, 1e4)]
    acc = {c: 0.0 for c in grid}
    hacc = {c: 0.0 for c in grid}
    test = {c: [] for c in grid}
    cpe = {c: [] for c in grid}
    for t in trials:
        d = G.protocol_trial(robot, t)
        tr, te = d["train"], d["test"]
        fields = G._fields({}, tr.q, d["seed"])
        pol = G._policy(robot, method, reg, {"posture_prior": prior}, fields, d["seed"], tr, d["states"])
        y = tr.u if method == "dpl" else tr.ns
        loo, hid, fits = run(pol, tr.q, y, tr.N if method == "lwcpl" else None, tr.groups, grid, tr.centre, tr.radius, d["states"])
        for c in grid:
            acc[c] += loo[c]
            hacc[c] += hid[c]
            pol.global_params_, pol.params_ = fits[c]
            m = truth_metrics(te["pi"], te["ns"], te["N"], pol.predict(te["q"], centre=te["centre"], radius=te["radius"]))
            test[c].append(100 * m["nUPE"])
            cpe[c].append(100 * m["nCPE"])
        print(f"# trial {t} done", flush=True)
    for c in grid:
        print(f"{prior} iso {c[0]:g} hidden {'variance' if c[1] < 0 else f'{c[1]:g}'} global iso {c[2]:g}: LOO {acc[c]:.4f} hidden-LOO {hacc[c]:.5f} test mean {np.mean(test[c]):.2f} "
              f"median {np.median(test[c]):.2f} nCPE mean {np.mean(cpe[c]):.3f}", flush=True)
