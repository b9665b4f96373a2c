"""Regressors of the constraint (Φ_A, Φ_b; eqs. 6-10, 27-28) and of the policy (Ψ; eqs. 18, 34-37).

Notation: K samples, n joints, x = q. Tool frame from :mod:`lwcpl_cli.kinematics`.

- Φ_A(x) = [∂t_T/∂q; ∂x_T/∂q; ∂y_T/∂q], shape (K, 9, n)              (eq. 27)
- Φ_b(x) = [t_T; x_T; y_T; 1], shape (K, 10)                           (eq. 28)
  ``flat+quadratic`` appends the second-order monomials q_i q_j (i ≤ j) (Section VI-B)
- H(x, u) = [Φ_A(x) u; −Φ_b(x)], shape (K, w)                          (eq. 10)
- ρ plane: J_ρ = [x_Tᵀ ∂t_T/∂q; y_Tᵀ ∂t_T/∂q], shape (K, 2, n)         (eq. 31)
- c_ρ = [x_Tᵀ (c − t_T), y_Tᵀ (c − t_T)], the circle centre in the tool plane, (K, 2)
- linear Ψ = [xᵀ c_ρᵀ 1] ⊗ I_n, wiping Ψ = [J_ρ⁺ Ψ_κ, N_ρ Ψ_γ]         (eqs. 34-37)
- linear-no-circle Ψ = [xᵀ 1] ⊗ I_n: no circle context (lines, letters, free motion)
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cache

import numpy as np
from numpy.typing import NDArray

from lwcpl_cli.errors import UsageError
from lwcpl_cli.kinematics import ToolStates, tool_point_jacobian

Array = NDArray[np.float64]


def phi_b_flat(states: ToolStates, q: Array) -> Array:
    """[t_T; x_T; y_T; 1] of eq. 28, shape (K, 10)."""
    ones = np.ones((q.shape[0], 1))
    return np.concatenate([states.position, states.x_axis, states.y_axis, ones], axis=1)


def quadratic_monomials(q: Array) -> Array:
    """q_i q_j for i ≤ j, shape (K, n(n+1)/2)."""
    i, j = np.triu_indices(q.shape[1])
    return q[:, i] * q[:, j]


def phi_b_flat_quadratic(states: ToolStates, q: Array) -> Array:
    return np.concatenate([phi_b_flat(states, q), quadratic_monomials(q)], axis=1)


PHI_B: dict[str, Callable[[ToolStates, Array], Array]] = {
    "flat": phi_b_flat,
    "flat+quadratic": phi_b_flat_quadratic,
}


def check_phi_b(name: str) -> Callable[[ToolStates, Array], Array]:
    if name not in PHI_B:
        raise UsageError(f"unknown Φ_b regressors {name!r}; expected one of {', '.join(PHI_B)}")
    return PHI_B[name]


def h_transpose(phi_a: Array, u: Array, phi_b: Array) -> Array:
    """Hᵀ of eq. 11, shape (K, w): row k is [Φ_A(x_k) u_k, −Φ_b(x_k)], the k-th column of H
    (callers call it ``h_rows``)."""
    return np.concatenate([np.einsum("kan,kn->ka", phi_a, u), -phi_b], axis=1)


def constraint_regressors(states: ToolStates, q: Array, phi_b: str = "flat") -> tuple[Array, Array]:
    """Φ_A (K, 9, n) and Φ_b (K, w_b) for the named Φ_b set."""
    return tool_point_jacobian(states), check_phi_b(phi_b)(states, q)


# --- policy regressors ------------------------------------------------------------------


def tool_plane_jacobian(states: ToolStates) -> Array:
    """J_ρ of eq. 31: tool-point velocity along x_T and y_T, shape (K, 2, n)."""
    jv = states.jacobian[:, :3, :]
    return np.einsum("kia,kin->kan", states.rotation[:, :, :2], jv)


def circle_in_tool_plane(states: ToolStates, centre: Array) -> Array:
    """c_ρ: circle centre (world, (3,) or (K, 3)) in tool x/y coordinates, shape (K, 2)."""
    d = np.broadcast_to(centre, states.position.shape) - states.position
    return np.einsum("kia,ki->ka", states.rotation[:, :, :2], d)


@cache
def _eye(m: int) -> Array:
    eye = np.eye(m)
    eye.flags.writeable = False
    return eye


def damped_pinv(a: Array, damping: float = 1e-6) -> Array:
    """Damped pseudo-inverse aᵀ (a aᵀ + λ² I)⁻¹ of wide matrices, shape (..., m, n) -> (..., n, m).

    One matrix (m, n) or a batch (K, m, n); the controller calls it once per step, so the
    identity is cached (np.diag_indices_from made the single call 3× slower, 31 vs 9 µs).
    """
    at = np.swapaxes(a, -1, -2)
    return np.swapaxes(np.linalg.solve(a @ at + (damping * damping) * _eye(a.shape[-2]), a), -1, -2)


@dataclass(frozen=True)
class PolicyFeatures:
    """What the policy regressors need at each sample: states and circle context."""

    q: Array
    states: ToolStates
    centre: Array  # (K, 3)
    radius: Array  # (K,)


def per_sample_circles(centres: Sequence[Array], radii: Sequence[float], lengths: Sequence[int]) -> tuple[Array, Array]:
    """The circle context of demonstrations stacked one after another: demonstration i's
    centre (3,) and radius repeated over its ``lengths[i]`` samples, shapes (K, 3) and (K,)."""
    counts = np.asarray(lengths, dtype=int)
    centre = np.repeat(np.asarray(centres, dtype=float).reshape(-1, 3), counts, axis=0)
    return centre, np.repeat(np.asarray(radii, dtype=float), counts)


def linear_psi(f: PolicyFeatures) -> Array:
    """Ψ = [xᵀ c_ρᵀ 1] ⊗ I_n, shape (K, n, n(n+3))."""
    k, n = f.q.shape
    phi = np.concatenate([f.q, circle_in_tool_plane(f.states, f.centre), np.ones((k, 1))], axis=1)
    return np.einsum("kp,ij->kipj", phi, np.eye(n)).reshape(k, n, -1)


def linear_no_circle_psi(f: PolicyFeatures) -> Array:
    """Ψ = [xᵀ 1] ⊗ I_n, shape (K, n, n(n+1)): the linear regressors without a circle centre."""
    k, n = f.q.shape
    phi = np.concatenate([f.q, np.ones((k, 1))], axis=1)
    return np.einsum("kp,ij->kipj", phi, np.eye(n)).reshape(k, n, -1)


def kappa_psi(c_rho: Array, radius: Array) -> Array:
    """Ψ_κ of eq. 36: [c⊥_ρ, c_ρ (1 − r/‖c_ρ‖)], shape (K, 2, 2)."""
    norm = np.maximum(np.linalg.norm(c_rho, axis=1), 1e-9)
    perp = np.stack([-c_rho[:, 1], c_rho[:, 0]], axis=1)
    radial = c_rho * (1.0 - radius / norm)[:, None]
    return np.stack([perp, radial], axis=2)


def wiping_psi(f: PolicyFeatures) -> Array:
    """Ψ = [J_ρ⁺ Ψ_κ, N_ρ Ψ_γ] (eqs. 34-37), shape (K, n, 2 + n(n+1))."""
    n = f.q.shape[1]
    j_rho = tool_plane_jacobian(f.states)
    j_pinv = damped_pinv(j_rho)
    n_rho = np.eye(n) - j_pinv @ j_rho
    psi_k = j_pinv @ kappa_psi(circle_in_tool_plane(f.states, f.centre), f.radius)
    return np.concatenate([psi_k, _posture_psi(n_rho, f.q)], axis=2)


def _posture_psi(n_proj: Array, q: Array) -> Array:
    """N Ψ_γ with Ψ_γ = φᵀ ⊗ I_n, φ = [q; 1]: shape (K, n, n(n+1)), for the null-space projector N (K, n, n)."""
    k, n = q.shape
    phi = np.concatenate([q, np.ones((k, 1))], axis=1)
    # N (φᵀ ⊗ I) = φᵀ ⊗ N, built without forming the Kronecker product
    return (n_proj[:, :, None, :] * phi[:, None, :, None]).reshape(k, n, -1)


def tilt_holding_jacobian(states: ToolStates) -> Array:
    """J_τ = [J_ρ; x_Tᵀ J_ω; y_Tᵀ J_ω]: tool-plane translation and tilt rates, shape (K, 4, n)."""
    tilt = np.einsum("kia,kin->kan", states.rotation[:, :, :2], states.jacobian[:, 3:, :])
    return np.concatenate([tool_plane_jacobian(states), tilt], axis=1)


def wiping_tilt_psi(f: PolicyFeatures) -> Array:
    """Ψ = [J_τ⁺ [Ψ_κ; 0], N_τ Ψ_γ]: eq. 34 with the wiping done at constant tool tilt.

    The literal J_ρ⁺ moves the tool point mostly by tilting the wrist, which a surface then
    projects away; a person wiping keeps the tool flat. Same parameter count as ``wiping``.
    """
    n = f.q.shape[1]
    j_tau = tilt_holding_jacobian(f.states)
    j_pinv = damped_pinv(j_tau)
    n_tau = np.eye(n) - j_pinv @ j_tau
    psi_k = j_pinv[:, :, :2] @ kappa_psi(circle_in_tool_plane(f.states, f.centre), f.radius)
    return np.concatenate([psi_k, _posture_psi(n_tau, f.q)], axis=2)


PSI: dict[str, Callable[[PolicyFeatures], Array]] = {
    "linear": linear_psi,
    "wiping": wiping_psi,
    "wiping-tilt": wiping_tilt_psi,
    "linear-no-circle": linear_no_circle_psi,
}
#: regressors that use no circle context (centre, radius)
CIRCLE_FREE = frozenset({"linear-no-circle"})


def check_psi(name: str) -> Callable[[PolicyFeatures], Array]:
    if name not in PSI:
        raise UsageError(f"unknown policy regressors {name!r}; expected one of {', '.join(PSI)}")
    return PSI[name]
