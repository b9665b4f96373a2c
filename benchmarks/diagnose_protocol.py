"""Why three of the paper's figures are not reached by `lwcpl benchmark`: the measurements.

    python benchmarks/diagnose_protocol.py [--trials 5] [--seed 0]

Prints, on the benchmark's own protocol (lwcpl_cli.synth.protocol, same trial seeds):

1. where the true policy's energy lies: E‖A⁺Aπ‖² / σ²_π, the share no single sample
   observes (it is projected away by the constraint) — what the linear local models have
   to infer from other orientations;
2. LWCCL with our solver (relative ridge 1e-8) against the reference toolbox's
   (mhoward3210/ccl learn_lwccl.m: eigen-pseudo-inverse, eigenvalues ≤ 1e-6 dropped), with
   LWCPL beside it, on the Nc = 8 trials — whether the solver explains the paper's LWCCL
   figures; and linear LWCPL against the ridge of its local models (2b);
3. the closed form under task-space noise: median max‖Ñ − N‖ over the 12 demonstrations of
   Fig. 3's trials at 0–2 % noise, and ‖W̃_A‖ of the rows it picks (a true constraint row
   has ‖W_A‖ = 1/√(1 + Kp²) = 0.196; a row with ‖W_A‖ ≈ 0 is a relation among the
   noise-free Φ_b alone), beside the mixed LS-TLS estimate (W_b by least squares, W_A by
   the SVD of the residual: the maximum-likelihood choice when Φ_b is exact) and the closed
   form on column-equilibrated H, so that the failure is seen to be the data's, not one
   estimator's;
4. the same closed form on human-demonstrator data (lwcpl_cli.synth.human, the
   sample_logs mode: 15-17 s of contact with alignment corrections throughout), on the
   contact samples 0.5 s clear of touch-down and lift-off, at the same task noise.

5. the ground-truth-free checks of every estimate (split-half ΔÑ > 0.1, or a row of W̃ with
   no Φ_A part) against the truth: on the Fig. 3 protocol at 0–20 % task noise, and on
   sample_logs ingested with and without the Savitzky–Golay smoothing.

Nothing here is timed; it takes about half a minute.
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np

from lwcpl_cli import locally_weighted as policy_module
from lwcpl_cli.bench import trials as T
from lwcpl_cli.constraints import diagnose_rank, estimate_constraint, left_singular_vectors, split_with
from lwcpl_cli.kinematics import tool_states
from lwcpl_cli.metrics import truth_metrics
from lwcpl_cli.regressors import constraint_regressors, h_transpose
from lwcpl_cli.synth.human import HumanConfig, simulate_human
from lwcpl_cli.synth.protocol import ProtocolConfig, add_noise, observe, simulate_protocol

TASK_NOISE = (0.0, 0.0001, 0.0003, 0.001, 0.003, 0.01, 0.02)


def eig_pinv_solve(gram: np.ndarray, rhs: np.ndarray, ridge: float) -> np.ndarray:
    """learn_lwccl.m's solver: pseudo-inverse from the eigenvalues > 1e-6 of each Gram matrix."""
    out = np.empty_like(rhs)
    for i in range(gram.shape[0]):
        ev, v = np.linalg.eigh(gram[i])
        keep = ev > 1e-6
        out[i] = v[:, keep] @ ((v[:, keep].T @ rhs[i]) / ev[keep])
    return out


def row_space_share(robot, trials: int, seed: int) -> None:
    print("1. share of σ²_π in the constraint's row space (Nc = 8 trials)")
    shares = []
    for trial in range(trials):
        truth = simulate_protocol(robot, ProtocolConfig(orientations=8), T.trial_seed(seed, trial, 8))
        pi = np.concatenate([d.pi for d in truth.demos.values()])
        n = np.concatenate([d.N for d in truth.demos.values()])
        row = pi - np.einsum("kij,kj->ki", n, pi)
        shares.append(np.einsum("ki,ki->k", row, row).mean() / np.var(pi, axis=0).sum())
    print(f"   E‖A⁺Aπ‖²/σ²_π: median {np.median(shares):.2f} (min {min(shares):.2f}, max {max(shares):.2f})\n")


def lwccl_solvers(robot, trials: int, seed: int, settings: T.TrialSettings) -> None:
    print("2. held-out nUPE (units 1), Nc = 8: our solver vs the reference toolbox's, LWCPL beside")
    solve = policy_module._solve_normal_equations
    cells: dict[tuple[str, str, str], list[float]] = {}
    for trial in range(trials):
        s = T.trial_seed(seed, trial, 8)
        truth = simulate_protocol(robot, ProtocolConfig(orientations=8), s)
        ds = observe(truth, 0.0, s)
        train_names, test_names = T.split_orientations(list(truth.demos), np.random.default_rng(s))
        train, test = T.training_data(robot, ds, train_names), T.held_out_truth(truth, test_names)
        fields = policy_module.fit_receptive_fields(train.q, min_weight=settings.min_weight,
                                                    max_models=settings.max_models, seed=s)
        states, test_states = tool_states(robot, train.q), tool_states(robot, test["q"])
        for solver, fn in (("ridge 1e-8", solve), ("eig-pinv 1e-6", eig_pinv_solve)):
            policy_module._solve_normal_equations = fn
            try:
                for reg in ("linear", "wiping"):
                    for method in ("lwcpl", "lwccl"):
                        pol = policy_module.LocallyWeightedPolicy(robot, method=method, regressors=reg, fields=fields)
                        with warnings.catch_warnings():
                            warnings.simplefilter("ignore")
                            pol.fit(train.q, train.ns, train.N if method == "lwcpl" else None,
                                    centre=train.centre, radius=train.radius, states=states)
                        pi_hat = pol.predict(test["q"], centre=test["centre"], radius=test["radius"], states=test_states)
                        m = truth_metrics(test["pi"], test["ns"], test["N"], pi_hat)
                        cells.setdefault((reg, method, solver), []).append(m["nUPE"])
            finally:
                policy_module._solve_normal_equations = solve
    for (reg, method, solver), v in sorted(cells.items()):
        print(f"   {reg:7s} {method:6s} {solver:14s} mean {np.mean(v):8.3f}  median {np.median(v):8.3f}")
    print()


def ridge_sweep(robot, trials: int, seed: int, settings: T.TrialSettings) -> None:
    print("2b. linear LWCPL held-out nUPE (units 1), Nc = 8, against the relative ridge of the local models")
    ridges = (1e-8, 1e-5, 1e-3, 1e-2, 1e-1, 1.0)
    cells: dict[float, list[float]] = {r: [] for r in ridges}
    for trial in range(trials):
        s = T.trial_seed(seed, trial, 8)
        truth = simulate_protocol(robot, ProtocolConfig(orientations=8), s)
        train_names, test_names = T.split_orientations(list(truth.demos), np.random.default_rng(s))
        train, test = T.training_data(robot, observe(truth, 0.0, s), train_names), T.held_out_truth(truth, test_names)
        fields = policy_module.fit_receptive_fields(train.q, min_weight=settings.min_weight,
                                                    max_models=settings.max_models, seed=s)
        states, test_states = tool_states(robot, train.q), tool_states(robot, test["q"])
        for r in ridges:
            pol = policy_module.LocallyWeightedPolicy(robot, regressors="linear", fields=fields, ridge=r)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                pol.fit(train.q, train.ns, train.N, centre=train.centre, radius=train.radius, states=states)
            pi_hat = pol.predict(test["q"], centre=test["centre"], radius=test["radius"], states=test_states)
            cells[r].append(truth_metrics(test["pi"], test["ns"], test["N"], pi_hat)["nUPE"])
    for r, v in cells.items():
        print(f"   ridge {r:7.0e}  mean {np.mean(v):7.3f}  median {np.median(v):7.3f}")
    print()


def closed_form_rows(robot, q: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Ñ of the paper's closed form, of the mixed LS-TLS and of the closed form on H with its
    columns scaled to unit RMS (the usual TLS preconditioning), and ‖W̃_A‖ of the closed form's rows."""
    states = tool_states(robot, q)
    phi_a, phi_b = constraint_regressors(states, q)
    h = h_transpose(phi_a, u, phi_b)
    sv, ut = left_singular_vectors(h)
    w = ut[-3:]
    diag = diagnose_rank(sv, q.shape[1], 3, 3)
    n_tls = split_with(w, phi_a, phi_b, u, diag).N
    w_a_norm = float(np.median(np.linalg.norm(w[:, : phi_a.shape[1]], axis=1)))
    # mixed LS-TLS: Φ_A u off the span of Φ_b, W_A from the SVD of the residual, W_b by LS
    a_cols = h[:, : phi_a.shape[1]]
    coef = np.linalg.lstsq(phi_b, a_cols, rcond=None)[0]
    _, _, vt = np.linalg.svd(a_cols - phi_b @ coef, full_matrices=False)
    w_a = vt[-3:]
    w_mixed = np.concatenate([w_a, w_a @ coef.T], axis=1)
    n_mixed = split_with(w_mixed, phi_a, phi_b, u, diag).N
    scale = 1.0 / np.sqrt(np.mean(h**2, axis=0))
    n_scaled = split_with(left_singular_vectors(h * scale)[1][-3:] * scale, phi_a, phi_b, u, diag).N
    return n_tls, n_mixed, n_scaled, w_a_norm


def task_noise_protocol(robot, trials: int, seed: int) -> None:
    print("3. closed form under task-space noise, Fig. 3 protocol (12 orientations, 150-point trajectories)")
    print("   noise | median max‖Ñ−N‖: closed form, mixed LS-TLS, column-scaled | median ‖W̃_A‖ of the rows picked")
    for level in TASK_NOISE:
        tls, mixed, scaled, norms = [], [], [], []
        for trial in range(trials):
            s = T.trial_seed(seed, trial, 1012)
            truth = simulate_protocol(robot, ProtocolConfig(orientations=12), s)
            ds = observe(truth, level, s, noise_parts="task")
            for name, d in truth.demos.items():
                obs = ds.demo(name)
                n_tls, n_mixed, n_scaled, norm = closed_form_rows(robot, obs.q, obs.u)
                tls.append(np.abs(n_tls - d.N).max())
                mixed.append(np.abs(n_mixed - d.N).max())
                scaled.append(np.abs(n_scaled - d.N).max())
                norms.append(norm)
        print(f"   {100 * level:5.2f} % | {np.median(tls):9.3g} {np.median(mixed):9.3g} {np.median(scaled):9.3g} | {np.median(norms):.3f}")
    print()


def task_noise_human(robot, trials: int, seed: int) -> None:
    print("4. the same closed form on human-demonstrator data (contact, 0.5 s margins), same task noise")
    print("   noise   median max‖Ñ−N‖   90th percentile")
    cfg = HumanConfig(orientations=4)
    runs = [simulate_human(robot, cfg, seed + trial) for trial in range(max(1, trials // 2))]
    for level in TASK_NOISE:
        errs = []
        rng = np.random.default_rng([seed, 0x6E6F6973])
        for demos in runs:
            for demo in demos:
                d = demo.truth
                u = add_noise(d, level, rng, parts="task")
                # contact samples 0.5 s clear of touch-down and lift-off, as ingest crops them
                idx = np.flatnonzero(d.in_contact)
                keep = slice(idx[0] + 50, idx[-1] - 50)
                est = estimate_constraint(robot, d.q[keep], u[keep], trim=0.0)
                errs.append(np.abs(est.N - d.N[keep]).max())
        print(f"   {100 * level:5.2f} %  {np.median(errs):14.3g}  {np.quantile(errs, 0.9):16.3g}")
    print()


def _tally(pairs: list[tuple[bool, bool]]) -> str:
    bad = sum(b for b, _ in pairs)
    caught = sum(b and f for b, f in pairs)
    alarms = sum(f and not b for b, f in pairs)
    return f"{bad} broken (max‖Ñ−N‖ > 0.1), {caught} of them flagged; {len(pairs) - bad} good, {alarms} of them flagged"


def checks_against_truth(robot, trials: int, seed: int) -> None:
    from pathlib import Path

    from lwcpl_cli.artifacts.truth import read_truth
    from lwcpl_cli.synth.truth import derive_truth
    from lwcpl_cli.ingest.log_ingest import IngestOptions, ingest_logs

    print("5. ground-truth-free checks (split-half ΔÑ, Φ_A share of W̃'s rows) against the truth")
    pairs = []
    for trial in range(min(trials, 3)):
        s = T.trial_seed(seed, trial, 1012)
        truth = simulate_protocol(robot, ProtocolConfig(orientations=12), s)
        for level in (0.0, 0.0001, 0.001, 0.02, 0.2):
            ds = observe(truth, level, s, noise_parts="task")
            for name, d in truth.demos.items():
                obs = ds.demo(name)
                est = estimate_constraint(robot, obs.q, obs.u)
                pairs.append((np.abs(est.N - d.N).max() > 0.1, est.diagnosis.undetermined))
    print(f"   protocol, task noise 0-20 %: {_tally(pairs)}")
    logs = Path(__file__).resolve().parents[1] / "sample_logs"
    truth = derive_truth(read_truth(logs / "truth.h5"))
    for smooth in (0.15, 0.0):
        ds, _ = ingest_logs(sorted(logs.glob("*.mcap")), robot, IngestOptions(smooth_s=smooth))
        pairs = []
        for d in ds.demos:
            est = estimate_constraint(robot, d.q, d.u)
            err = np.abs(est.N - truth.demos[d.name].at(d.t)["N"]).max()
            pairs.append((err > 0.1, est.diagnosis.undetermined))
        print(f"   sample_logs, ingest --smooth {smooth:g}: {_tally(pairs)}")
    print()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    robot = T._robot()
    row_space_share(robot, args.trials, args.seed)
    lwccl_solvers(robot, args.trials, args.seed, T.TrialSettings())
    ridge_sweep(robot, args.trials, args.seed, T.TrialSettings())
    task_noise_protocol(robot, args.trials, args.seed)
    task_noise_human(robot, args.trials, args.seed)
    checks_against_truth(robot, args.trials, args.seed)


if __name__ == "__main__":
    main()
