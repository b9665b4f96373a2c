"""Prototype: leave-one-orientation-out scored only in the directions the other orientations' data hide
near each held-out sample: e_k^T (I - O(x_k)) e_k, O(x_k) the field-weighted mean of the remaining data's
projectors (the share of each direction the neighbours observe).

    python benchmarks/prototypes/posture_hidden_loo.py range 30 1 pull   # trials 0-29 of seed 1, pull prior

Issue 12, session 7: measured, not kept in the library (benchmarks/results/README.md).
"""
import sys
import warnings
sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[1]))
import os
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one BLAS thread, as the other benchmarks
import numpy as np
import bench_generalise as G
import lwcpl_cli.locally_weighted as LW
from lwcpl_cli.metrics import truth_metrics
from lwcpl_cli.robots import load_robot

def hidden_shares(weights, proj, masks):
    """Per group (a (K,) mask of the held-out samples): I − O(x_k) at its samples, O the fields' mix (weights (K, M))
    of the mean projectors of the remaining samples' (proj (K, n, n)): what the others hide near each held-out one."""
    n = proj.shape[1]
    proj_sum = np.einsum("km,kij->mij", weights, proj)  # per model, the weighted sum of projectors
    out = []
    for g in masks:
        w = weights[g]
        obar = (proj_sum - np.einsum("km,kij->mij", w, proj[g])) / np.maximum(weights.sum(axis=0) - w.sum(axis=0), 1e-300)[:, None, None]
        wn = w / np.maximum(w.sum(axis=1, keepdims=True), 1e-300)
        out.append(np.eye(n)[None] - np.einsum("km,mij->kij", wn, obar))  # observed share per direction, subtracted
    return out


def errors(pol, q, y, proj, groups, grid, centre, radius, states):
    r = pol._psi_factors(q, centre, radius, None, states).project(LW.projection_targets(pol.method, y, proj))
    fields = pol.fields
    weights = fields.weights(q)
    w_all = pol._with_global(weights)
    masks = [groups == g for g in np.unique(groups)]
    rows = [r.take(g) for g in masks]
    sums_of = [LW.normal_equations(r_g, y[g], w_all[g]) for r_g, g in zip(rows, masks, strict=False)]
    gram, rhs = (np.sum([e[i] for e in sums_of], axis=0) for i in (0, 1))
    out = {c: [0.0, 0.0] for c in grid}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for g, r_g, (gram_g, rhs_g), hide in zip(masks, rows, sums_of, hidden_shares(weights, proj, masks), strict=False):
            w = weights[g]
            wn = w / np.maximum(w.sum(axis=1, keepdims=True), 1e-300)
            sums_g = w_all[g].sum(axis=0)
            for c in grid:
                glob, params = pol._solve(gram - gram_g, rhs - rhs_g, w_all.sum(axis=0) - sums_g, float(c), q.shape[1])
                mix = wn @ params
                e = r_g.apply(mix) - y[g]
                out[c][0] += float(np.sum(e**2))
                out[c][1] += float(np.einsum("ki,kij,kj->", e, hide, e))
    tot = float(np.sum(y**2))
    return {c: (v[0] / tot, v[1] / tot) for c, v in out.items()}

if __name__ == "__main__":
    robot = load_robot("iiwa")
    trials = [int(a) for a in sys.argv[1].split(",")] if sys.argv[1] != "range" else list(range(int(sys.argv[2])))
    G.TRIAL_SEED[0] = int(sys.argv[3])
    prior = sys.argv[4]
    reg = sys.argv[5] if len(sys.argv) > 5 else "wiping"
    grid = (0.0, 1e-5, 1e-4, 1e-3, 1e-2, 3e-2, 0.1, 0.3, 1.0)
    acc = {c: [0.0, 0.0] for c in grid}
    test = {c: [] for c in grid}
    for t in trials:
        d = G.protocol_trial(robot, t)
        tr, te = d["train"], d["test"]
        fields = G._fields({}, tr.q, d["seed"])
        probe = LW.LocallyWeightedPolicy(robot, method="lwcpl", regressors=reg, max_models=50, fields=fields, seed=d["seed"], posture_prior=prior)
        e = errors(probe, tr.q, tr.ns, tr.N, tr.groups, grid, tr.centre, tr.radius, d["states"])
        for c in grid:
            acc[c][0] += e[c][0]
            acc[c][1] += e[c][1]
            pol = G._policy(robot, "lwcpl", reg, {"slope_ridge": c, "posture_prior": prior}, fields, d["seed"], tr, d["states"])
            m = truth_metrics(te["pi"], te["ns"], te["N"], pol.predict(te["q"], centre=te["centre"], radius=te["radius"]))
            test[c].append(100 * m["nUPE"])
    for c in grid:
        print(f"{prior} slope {c:g}: LOO {acc[c][0]:.4f} hidden-LOO {acc[c][1]:.5f} test mean {np.mean(test[c]):.2f} median {np.median(test[c]):.2f}", flush=True)
