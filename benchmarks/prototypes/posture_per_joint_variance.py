"""Prototype: pull-hidden with each input joint's own posture variance v_a in the gains' penalty instead of v_m,
the mean over joints (the crossover h = 1/2 then holds for every joint). Validation seeds only.

    python benchmarks/prototypes/posture_per_joint_variance.py SEED [METHOD]

Measured, not kept (issue 12, session 8): LWCPL wiping 1.74 / 1.63 / 1.29 on seeds 1-3 against the library's
1.67 / 1.68 / 1.29 (posture_prior/validation_session8.txt).
"""
import sys
import runpy
import numpy as np
import lwcpl_cli.locally_weighted as LW
orig = LW.Observability.penalty
def per_joint(self, glob, rate, head, n):
    pen, target = orig(self, glob, rate, head, n)
    w = np.maximum(self.weight, 1e-300)
    mean = self.q_sum / w[:, None]
    var = np.maximum(self.q2_sum / w[:, None] - mean**2, 0.0)
    vbar = var.mean(axis=1)
    for a in range(n):  # rescale the q_a gain block's v_m part: v_m H -> v_a H (the ε q̄q̄ᵀ part is tiny)
        blk = slice(head + a * n, head + (a + 1) * n)
        pen[:, blk, blk] *= (var[:, a] / np.maximum(vbar, 1e-300))[:, None, None]
    return pen, target
LW.Observability.penalty = per_joint
sys.argv = ["posture_validation.py", *sys.argv[1:]]
runpy.run_path(str(__import__("pathlib").Path(__file__).with_name("posture_validation.py")), run_name="__main__")
