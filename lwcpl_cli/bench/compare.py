"""Closed form (eq. 13) against Lin et al.'s non-convex estimator on the same surface data."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from lwcpl_cli.bench.nonconvex import fit_nonconvex, projector_error
from lwcpl_cli.constraints import estimate_constraint, null_space_projectors
from lwcpl_cli.kinematics import tool_point_jacobian, tool_states
from lwcpl_cli.robots import load_robot
from lwcpl_cli.synth.protocol import ProtocolConfig, simulate_protocol


def _best_time(fn: Any, repeats: int = 5) -> tuple[float, Any]:
    best, out = np.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def compare_estimators(sizes: tuple[int, ...], *, seed: int = 0, starts: int = 3) -> list[dict[str, Any]]:
    """For each K: time (kinematics excluded) and max ‖Ñ − N‖_F of the closed form (from raw u) and of the
    non-convex fit (from the true ns_u, as Lin et al. assume; and from raw u), ``starts``
    random starts each. One surface, trajectories of the paper's protocol (shared starts)."""
    robot = load_robot("iiwa")
    k_max = max(sizes)
    configs = int(np.ceil(k_max / 150))
    truth = simulate_protocol(robot, ProtocolConfig(orientations=1, configs=configs, layout="shared"), seed)
    d = next(iter(truth.demos.values()))
    rng = np.random.default_rng(seed)
    rows = []
    for k in sizes:
        q, u, ns, n_true = d.q[:k], d.u[:k], d.ns[:k], d.N[:k]
        states = tool_states(robot, q)  # kinematics shared: both estimators timed on the same Φ_A
        # the paper's closed form: one SVD of H (no outlier trimming and no self-checks, which
        # the tool adds by default)
        t_cf, est = _best_time(lambda q=q, u=u, st=states: estimate_constraint(robot, q, u, rank=3, states=st, trim=0.0,
                                                                                 check=False))
        phi_a = tool_point_jacobian(states)
        for data_name, data in (("ns", ns), ("u", u)):
            fits = [fit_nonconvex(phi_a, data, 3, rng) for _ in range(starts)]
            errors = [projector_error(null_space_projectors(f.A), n_true) for f in fits]
            rows.append({
                "K": k, "nonconvex_data": data_name,
                "closed_form_s": t_cf, "closed_form_error": projector_error(est.N, n_true),
                "nonconvex_s": float(np.median([f.seconds for f in fits])),
                "nonconvex_error": float(np.median(errors)),
                "nonconvex_converged": int(sum(e < 1e-6 for e in errors)), "starts": starts,
            })
    return rows
