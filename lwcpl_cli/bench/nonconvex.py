"""Lin et al.'s non-convex constraint estimator [14], for the comparison of Section II-B.

Each constraint row is a unit vector w_j ∈ R^{w_A} in hyperspherical angles θ_j
(w_A − 1 angles), a_j(x) = w_jᵀ Φ_A(x) with the same Φ_A as the closed form (eq. 27). Rows
are fitted one after another to null-space data ns_u (Lin et al. assume access to it):
row j minimises Σ_k ‖P_j(x_k) ns_u,k‖², P_j the projector onto the span of rows 1..j,
which with the earlier rows fixed is Σ_k (ã_jᵀ ns_u,k)² / ‖ã_j‖², ã_j = a_j with the
earlier rows' span removed — scipy.optimize.least_squares (MINPACK Levenberg–Marquardt).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares

Array = NDArray[np.float64]


def unit_from_angles(theta: Array) -> Array:
    """Hyperspherical angles (d − 1,) -> unit vector (d,)."""
    sines = np.concatenate([[1.0], np.cumprod(np.sin(theta))])
    cosines = np.concatenate([np.cos(theta), [1.0]])
    return sines * cosines


def _orthogonal_part(rows: Array, a: Array) -> Array:
    """a (K, n) with the span of ``rows`` (K, j, n) removed, per sample."""
    if rows.shape[1] == 0:
        return a
    q, _ = np.linalg.qr(np.swapaxes(rows, 1, 2))  # (K, n, j) orthonormal basis
    return a - np.einsum("kij,kj->ki", q, np.einsum("kij,ki->kj", q, a))


def _residuals(theta: Array, phi_a: Array, ns: Array, rows: Array) -> Array:
    a = np.einsum("i,kin->kn", unit_from_angles(theta), phi_a)
    a = _orthogonal_part(rows, a)
    return np.einsum("kn,kn->k", a, ns) / np.maximum(np.linalg.norm(a, axis=1), 1e-12)


@dataclass
class NonConvexFit:
    W: Array  # (s, w_A) unit rows
    A: Array  # (K, s, n)
    seconds: float
    cost: float
    nfev: int


def fit_nonconvex(phi_a: Array, ns: Array, s: int, rng: np.random.Generator, *, tol: float = 1e-15) -> NonConvexFit:
    """Fit s rows to null-space data ns (K, n) with regressors Φ_A (K, w_A, n), from a random start."""
    t0 = time.perf_counter()
    k, w_a, _ = phi_a.shape
    rows = np.zeros((k, 0, phi_a.shape[2]))
    ws, cost, nfev = [], 0.0, 0
    for _ in range(s):
        start = rng.uniform(0.0, np.pi, size=w_a - 1)
        sol = least_squares(_residuals, start, args=(phi_a, ns, rows), method="lm", xtol=tol, ftol=tol, gtol=tol, max_nfev=4000)
        w = unit_from_angles(sol.x)
        ws.append(w)
        rows = np.concatenate([rows, np.einsum("i,kin->kn", w, phi_a)[:, None]], axis=1)
        cost += float(sol.cost)
        nfev += int(sol.nfev)
    return NonConvexFit(np.array(ws), rows, time.perf_counter() - t0, cost, nfev)


def projector_error(n_hat: Array, n_true: Array) -> float:
    """max_k ‖Ñ_k − N_k‖_F."""
    return float(np.sqrt(np.einsum("kij,kij->k", n_hat - n_true, n_hat - n_true)).max())
