"""Two variants of ``pull-hidden``'s penalty, measured on the validation seeds and sample_logs, and not kept.

    python benchmarks/prototypes/posture_hidden_variants.py context[=SCALE] SEED [METHOD [REGRESSORS]]
    python benchmarks/prototypes/posture_hidden_variants.py sharpen[=POWER] SEED|sample [METHOD [REGRESSORS]]

- ``context``: the linear family's circle-context gains (the features c_ρ) pay the hidden-direction penalty too,
  towards the global model's context gains, weighed by the context's own variance (mean over its two
  components) × SCALE (default 1), as the posture gains are by v_m; the offset's tie-break targets the global
  model's prediction at the model's mean features. The question: does the global model, which sees every
  orientation, carry the row-space part of J_ρ⁺κ that one model's orientations hide?
- ``sharpen``: the hidden share H_m is replaced by H_m^POWER (default 2; eigenvalues in [0, 1]), so a direction
  counts as hidden only when nearly every sample of the model hides it: the simplest form of "a direction is
  seen when any one orientation shows it well". Where the samples' I − PᵀP are projectors (B = I), their
  harmonic mean (each plus δI) is a spectral function of their arithmetic mean H, so a sharper function of H is
  what such a share over the samples comes to (with the wiping basis B = N_ρ, approximately). The question:
  is sample_logs' wipe_02 (+8.3 %) held by directions it alone shows in fields other orientations dominate?

SEED runs ``posture_validation.validate`` (30 protocol trials at Nc = 8, never seed 0); ``sample`` runs
bench_generalise's part 1 (sample_logs, with the leave-one-out) for the patched ``pull-hidden``.
Issue 12, session 9 (benchmarks/results/README.md, "Ninth session"; outputs in
benchmarks/results/posture_prior/variants_session9.txt).
"""
import os
import sys
from dataclasses import dataclass
from typing import Any

sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parent))
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one BLAS thread, as the other benchmarks
import bench_generalise as G
import numpy as np
from posture_validation import validate

import lwcpl_cli.locally_weighted as LW
from lwcpl_cli.robots import load_robot

LIBRARY = LW.Observability


def context_variant(scale: float) -> type:
    """An Observability whose penalty also holds the context gains (see the module's docstring)."""

    @dataclass(frozen=True)
    class WithContext(LIBRARY):
        phi_sum: Any = None   # (M, f): Σ_k w_km φ_k
        phi2_sum: Any = None  # (M, f): Σ_k w_km φ_k²

        @classmethod
        def of(cls, psi: Any, projectors: Any, q: Any, weights: Any) -> Any:
            base = LIBRARY.of(psi, projectors, q, weights)
            return cls(base.hidden, base.q_sum, base.q2_sum, base.weight, weights.T @ psi.phi, weights.T @ psi.phi**2)

        def penalty(self, glob: Any, rate: float, head: int, n: int) -> tuple[Any, Any]:
            m, p = self.weight.shape[0], glob.shape[0]
            f = (p - head) // n
            if f <= n + 1:  # no context features: the library's penalty
                return LIBRARY.penalty(self, glob, rate, head, n)
            w = np.maximum(self.weight, 1e-300)
            mean = self.phi_sum / w[:, None]
            var = np.maximum(self.phi2_sum / w[:, None] - mean**2, 0.0)
            diag = np.zeros((m, f))
            diag[:, :n] = var[:, :n].mean(axis=1)[:, None]
            diag[:, n : f - 1] = scale * var[:, n : f - 1].mean(axis=1)[:, None]
            mean[:, f - 1] = 1.0
            second = LW.HIDDEN_ANCHOR * np.einsum("ma,mb->mab", mean, mean) + diag[:, :, None] * np.eye(f)[None]
            out = np.zeros((m, p, p))
            out[:, head:, head:] = np.einsum("mab,mjl->majbl", second, self.hidden).reshape(m, f * n, f * n)
            target = np.broadcast_to(glob, (m, p)).copy()  # the context gains: the global model's
            target[:, head : head + n * n] = (-rate * np.eye(n)).T.reshape(-1)
            offset = head + (f - 1) * n + np.arange(n)
            gains = glob[head : head + n * n].reshape(n, n).T
            target[:, offset] = glob[offset][None, :] + (self.q_sum / w[:, None]) @ (gains + rate * np.eye(n)).T
            return out, target

    return WithContext


def sharpen_variant(power: float) -> None:
    """Patch the library's penalty to use H_m^power as the hidden share."""

    def penalty(self: Any, glob: Any, rate: float, head: int, n: int) -> tuple[Any, Any]:
        w = np.maximum(self.weight, 1e-300)
        share = self.hidden / w[:, None, None]
        lam, vec = np.linalg.eigh(0.5 * (share + share.transpose(0, 2, 1)))
        sharp = np.einsum("mij,mj,mkj->mik", vec, np.clip(lam, 0.0, None) ** power, vec) * w[:, None, None]
        return library_penalty(LIBRARY(sharp, self.q_sum, self.q2_sum, self.weight), glob, rate, head, n)

    library_penalty = LIBRARY.penalty
    LW.Observability.penalty = penalty


if __name__ == "__main__":
    idea, _, value = sys.argv[1].partition("=")
    if idea == "context":
        LW.Observability = context_variant(float(value or 1.0))
    elif idea == "sharpen":
        sharpen_variant(float(value or 2.0))
    else:
        sys.exit(f"unknown idea {idea!r}: context[=SCALE] or sharpen[=POWER]")
    if sys.argv[2] == "sample":
        robot = load_robot("iiwa")
        G.part_sample(robot, G.sample_constraints(robot, None), ["pull-hidden"], True)
    else:
        print(validate(int(sys.argv[2]), *sys.argv[3:5], label=f" {sys.argv[1]}"))
