"""Prototype: each local model's posture gains pulled towards -g_m I, g_m the rate of its own restricted fit.

    python benchmarks/prototypes/posture_local_pull.py range 30 1   # trials 0-29 of seed 1 (or: 87,81,... x 0)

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

def rates(gram, rhs, reg, n):
    p = rhs.shape[1]
    head = LW.CIRCLE_COLUMNS.get(reg, 0)
    diagonal = head + (n + 1) * np.arange(n)
    free = np.setdiff1d(np.arange(p), head + np.arange(n * n))
    t = np.zeros((p, free.size + 1))
    t[free, np.arange(free.size)] = 1.0
    t[diagonal, free.size] = -1.0
    red = LW._solve_normal_equations(np.einsum("pa,mpq,qb->mab", t, gram, t), rhs @ t, LW.GLOBAL_RIDGE)
    return np.maximum(red[:, -1], 0.0), diagonal

class LocalPull(LW.LocallyWeightedPolicy):
    mode = "local"
    def _solve(self, gram, rhs, weight_sums, slope_ridge, n):
        mask = LW.slope_columns(self.regressors, n)
        slope = slope_ridge * weight_sums[:, None] * mask[None, :]
        m = gram.shape[0] - 1
        g, diag = rates(gram.copy(), rhs, self.regressors, n)
        prior = np.zeros(rhs.shape[1])
        prior[diag] = -g[m]
        glob = LW._solve_normal_equations(gram[m:], rhs[m:], LW.GLOBAL_RIDGE, prior, slope=slope[m:])[0]
        # per local model: the target is the global model's, but its gains -g_m I
        target = np.tile(glob, (m, 1))
        gains = np.flatnonzero(mask)
        target[:, gains] = 0.0
        target[:, diag] = -g[:m][:, None]
        # _solve_normal_equations takes one target vector: solved here: (G + lam I + S) b = r + (lam + S) target
        gl = gram[:m].copy()
        r = rhs[:m].copy()
        p = r.shape[1]
        lam = self.ridge * (np.einsum("mpp->mp", gl).sum(axis=1) / p + 1e-12)
        pull = lam[:, None] + slope[:m]
        gl[:, np.arange(p), np.arange(p)] += pull
        r = r + pull * target
        return glob, np.linalg.solve(gl, r[:, :, None])[:, :, 0]

robot = load_robot("iiwa")
trials = [int(a) for a in sys.argv[1].split(",")] if sys.argv[1] != "range" else list(range(int(sys.argv[2])))
G.TRIAL_SEED[0] = int(sys.argv[3])
reg = sys.argv[4] if len(sys.argv) > 4 else "wiping"
grid = (1e-5, 1e-4, 1e-3, 1e-2, 3e-2, 0.1, 0.3, 1.0)
loo = {c: 0.0 for c in grid}
test = {c: [] for c in grid}
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    for t in trials:
        d = G.protocol_trial(robot, t)
        tr, te = d["train"], d["test"]
        fields = G._fields({}, tr.q, d["seed"])
        probe = LocalPull(robot, method="lwcpl", regressors=reg, max_models=50, fields=fields, seed=d["seed"])
        e = probe.slope_ridge_errors(tr.q, tr.ns, tr.N, tr.groups, grid, centre=tr.centre, radius=tr.radius, states=d["states"])
        for c in grid:
            loo[c] += e[c]
            pol = LocalPull(robot, method="lwcpl", regressors=reg, max_models=50, fields=fields, seed=d["seed"], slope_ridge=c)
            pol.fit(tr.q, tr.ns, tr.N, centre=tr.centre, radius=tr.radius, states=d["states"])
            m = truth_metrics(te["pi"], te["ns"], te["N"], pol.predict(te["q"], centre=te["centre"], radius=te["radius"]))
            test[c].append(100 * m["nUPE"])
for c in grid:
    print(f"local pull slope {c:g}: LOO {loo[c]:.4f} test mean {np.mean(test[c]):.2f} median {np.median(test[c]):.2f}", flush=True)
