"""Prototype: posture-gain ridge scaled by each model's posture variance (relative), with the pull prior.

    python benchmarks/prototypes/posture_relative_ridge.py range 30 1   # trials 0-29 of seed 1 (or: 87,81,... x 0)

Issue 12, session 7: measured, not kept in the library (benchmarks/results/README.md).
"""
import sys
sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[1]))
import os
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one BLAS thread, as the other benchmarks
import numpy as np
import bench_generalise as G
import lwcpl_cli.locally_weighted as LW
from lwcpl_cli.metrics import truth_metrics
from lwcpl_cli.robots import load_robot

class RelPolicy(LW.LocallyWeightedPolicy):
    rel = 0.0
    floor = 1e-5
    def _set_var(self, q, fields):
        w = self._with_global(fields.weights(q))
        W = w.sum(axis=0)
        mu = (w.T @ q) / W[:, None]
        self._var = np.maximum((w.T @ q**2) / W[:, None] - mu**2, 0.0)
    def fit(self, q, y, projectors=None, **kw):
        self._set_var(q, self.fields)
        return super().fit(q, y, projectors, **kw)
    def slope_ridge_errors(self, q, y, projectors, groups, slope_ridges, **kw):
        self._set_var(q, self.fields)
        return super().slope_ridge_errors(q, y, projectors, groups, slope_ridges, **kw)
    def _solve(self, gram, rhs, weight_sums, slope_ridge, n):
        # slope_ridge is the relative strength here; the absolute floor stays
        mask = LW.slope_columns(self.regressors, n)
        p = mask.size
        cols = np.zeros((self._var.shape[0], p))
        idx = np.flatnonzero(mask)
        cols[:, idx] = np.repeat(self._var, n, axis=1)  # column head + j*n + i -> var of q_j
        slope_abs = self.floor * weight_sums[:, None] * mask[None, :]
        slope = slope_abs + slope_ridge * weight_sums[:, None] * cols
        m = gram.shape[0] - (1 if self.uses_global else 0)
        prior = LW.posture_pull_gains(gram[m], rhs[m], self.regressors, n) if self.posture_prior == "pull" else None
        glob = LW._solve_normal_equations(gram[m:], rhs[m:], LW.GLOBAL_RIDGE, prior, slope=slope[m:])[0]
        return glob, LW._solve_normal_equations(gram[:m], rhs[:m], self.ridge, glob, slope=slope[:m])

robot = load_robot("iiwa")
trials = [int(a) for a in sys.argv[1].split(",")] if sys.argv[1] != "range" else list(range(int(sys.argv[2])))
G.TRIAL_SEED[0] = int(sys.argv[3]) if len(sys.argv) > 3 else 0
reg = sys.argv[4] if len(sys.argv) > 4 else "wiping"
grid = (0.0, 1e-3, 1e-2, 3e-2, 0.1, 0.3, 1.0, 3.0)
loo = {c: 0.0 for c in grid}
test = {c: [] for c in grid}
for t in trials:
    d = G.protocol_trial(robot, t)
    tr, te = d["train"], d["test"]
    fields = G._fields({}, tr.q, d["seed"])
    probe = RelPolicy(robot, method="lwcpl", regressors=reg, max_models=50, fields=fields, seed=d["seed"], posture_prior="pull")
    e = probe.slope_ridge_errors(tr.q, tr.ns, tr.N, tr.groups, grid, centre=tr.centre, radius=tr.radius, states=d["states"])
    for c in grid:
        loo[c] += e[c]
        pol = RelPolicy(robot, method="lwcpl", regressors=reg, max_models=50, fields=fields, seed=d["seed"], posture_prior="pull", slope_ridge=c)
        pol.fit(tr.q, tr.ns, tr.N, centre=tr.centre, radius=tr.radius, states=d["states"])
        m = truth_metrics(te["pi"], te["ns"], te["N"], pol.predict(te["q"], centre=te["centre"], radius=te["radius"]))
        test[c].append(100 * m["nUPE"])
for c in grid:
    print(f"rel {c:g}: LOO {loo[c]:.4f} test mean {np.mean(test[c]):.2f} median {np.median(test[c]):.2f}")
