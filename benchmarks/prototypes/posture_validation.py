"""The library's posture prior on the benchmark protocol's validation seeds (never seed 0, the benchmark's own).

    python benchmarks/prototypes/posture_validation.py SEED [METHOD [REGRESSORS [HIDDEN_ANCHOR]]]   # e.g. 1 lwccl

30 trials at Nc = 8 of ``TrialSettings(seed=SEED)``'s protocol (bench_generalise's data and split); each
trial's training orientations fit the policy with the library's ``posture_prior="pull-hidden"`` (every other
setting the default), scored on its held-out orientation: nUPE mean and median, nCPE mean (10⁻²). HIDDEN_ANCHOR
sets the library's offset tie-break (``locally_weighted.HIDDEN_ANCHOR``, 1e-4) for its sensitivity; 1 is the offset
held with full weight through the global model's prediction (a mend measured and not kept).
Issue 12, session 8 (benchmarks/results/README.md, "Eighth session"; outputs in
benchmarks/results/posture_prior/validation_session8.txt).
"""
import os
import sys
import time

sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[1]))
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one BLAS thread, as the other benchmarks
import bench_generalise as G
import numpy as np

from lwcpl_cli.metrics import truth_metrics
from lwcpl_cli.robots import load_robot

def validate(seed: int, method: str = "lwcpl", reg: str = "wiping", label: str = "") -> str:
    """The 30 trials' figures of seed ``seed`` with the library as it is (or as a caller patched it), one line."""
    robot = load_robot("iiwa")
    G.TRIAL_SEED[0] = seed
    res = []
    t0 = time.process_time()
    for t in range(30):
        d = G.protocol_trial(robot, t)
        tr, te = d["train"], d["test"]
        fields = G._fields({}, tr.q, d["seed"])
        pol = G._policy(robot, method, reg, {"posture_prior": "pull-hidden"}, fields, d["seed"], tr, d["states"])
        m = truth_metrics(te["pi"], te["ns"], te["N"], pol.predict(te["q"], centre=te["centre"], radius=te["radius"]))
        res.append((100 * m["nUPE"], 100 * m["nCPE"]))
    r = np.array(res)
    return (f"seed {seed} {method} {reg}{label}: nUPE mean {r[:, 0].mean():.2f} median {np.median(r[:, 0]):.2f} "
            f"nCPE {r[:, 1].mean():.3f}  cpu {time.process_time() - t0:.1f}s")


if __name__ == "__main__":
    if len(sys.argv) > 4:
        import lwcpl_cli.locally_weighted as LW

        LW.HIDDEN_ANCHOR = float(sys.argv[4])  # read by Observability.penalty at every fit
    print(validate(int(sys.argv[1]), *sys.argv[2:4], label=f" anchor {sys.argv[4]}" if len(sys.argv) > 4 else ""))
