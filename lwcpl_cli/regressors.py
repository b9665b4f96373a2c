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
- wiping-radius / wiping-tilt-radius: Ψ_κ of eq. 36 with two more columns, [c⊥, c(1 − r/‖c‖), −c/‖c‖, −c r/‖c‖]
  (weights ω, k, β, γ): the circle wiped has the learnt radius r_eff = r + (β + γ r)/k (issue 12)
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cache
from typing import cast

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


@dataclass(frozen=True)
class FactoredPsi:
    """Ψ = [H, φᵀ ⊗ B] kept in its factors: the Kronecker block is never formed.

    ``head`` H (K, n, h) holds the columns before the block (wiping: J⁺Ψ_κ, h = 2; linear:
    none), ``phi`` φ (K, f) the features and ``basis`` B (K, n, n) the matrix they multiply,
    None for the identity (Ψ_γ = φᵀ ⊗ I). Column h + a·n + j of Ψ is φ_a B[:, j]. The policy's
    normal equations and π̃ need only small products of the factors (B b, BᵀB, HᵀB), which
    is where the fit's time went when Ψ was dense (issue 13).
    """

    head: Array
    phi: Array
    basis: Array | None
    # ∂H/∂r (K, n, h), the head's derivative in the circle's context radius r (H is affine in r); None where
    # the regressors do not take r (the linear families)
    head_dr: Array | None = None

    @property
    def shape(self) -> tuple[int, int, int]:
        """The dense Ψ's shape (K, n, P)."""
        k, n, h = self.head.shape
        return k, n, h + self.phi.shape[1] * n

    def dense(self) -> Array:
        """Ψ itself, shape (K, n, P)."""
        k, n, _ = self.head.shape
        if self.basis is None:
            block = np.einsum("kp,ij->kipj", self.phi, _eye(n)).reshape(k, n, -1)
        else:
            block = (self.basis[:, :, None, :] * self.phi[:, None, :, None]).reshape(k, n, -1)
        return np.concatenate([self.head, block], axis=2) if self.head.shape[2] else block

    def take(self, rows: NDArray[np.bool_]) -> FactoredPsi:
        """The factors of the samples ``rows`` (a (K,) mask)."""
        return FactoredPsi(self.head[rows], self.phi[rows], None if self.basis is None else self.basis[rows],
                           None if self.head_dr is None else self.head_dr[rows])

    def project(self, p: Array | None) -> FactoredPsi:
        """P_k Ψ_k for projectors P (K, n, n), or Ψ itself when ``p`` is None: P (φᵀ ⊗ B) = φᵀ ⊗ (P B)."""
        if p is None:
            return self
        basis = p if self.basis is None else np.matmul(p, self.basis)
        return FactoredPsi(np.matmul(p, self.head), self.phi, basis,
                           None if self.head_dr is None else np.matmul(p, self.head_dr))

    def apply(self, b: Array) -> Array:
        """Ψ_k b_k for one parameter vector per sample ``b`` (K, P), shape (K, n):
        H b_H + B Θ φ with Θ (n, f) the block's parameters."""
        k, n, h = self.head.shape
        v = np.einsum("kf,kfn->kn", self.phi, b[:, h:].reshape(k, self.phi.shape[1], n))
        if self.basis is not None:
            v = np.einsum("kij,kj->ki", self.basis, v)
        if h:
            v += np.einsum("kih,kh->ki", self.head, b[:, :h])
        return cast(Array, v)

    def transpose_apply(self, y: Array) -> Array:
        """Ψ_kᵀ y_k for one vector per sample ``y`` (K, n), shape (K, P): [Hᵀy, φ ⊗ Bᵀy] in Ψ's column order."""
        k, n, h = self.head.shape
        bty = y if self.basis is None else np.einsum("kij,ki->kj", self.basis, y)
        block = np.einsum("ka,kj->kaj", self.phi, bty).reshape(k, -1)
        return np.concatenate([np.einsum("kih,ki->kh", self.head, y), block], axis=1) if h else block


def linear_factors(f: PolicyFeatures) -> FactoredPsi:
    """Ψ = [xᵀ c_ρᵀ 1] ⊗ I_n in factors, P = n(n+3)."""
    k, n = f.q.shape
    phi = np.concatenate([f.q, circle_in_tool_plane(f.states, f.centre), np.ones((k, 1))], axis=1)
    return FactoredPsi(np.zeros((k, n, 0)), phi, None)


def linear_no_circle_factors(f: PolicyFeatures) -> FactoredPsi:
    """Ψ = [xᵀ 1] ⊗ I_n in factors, P = n(n+1): no circle context."""
    k, n = f.q.shape
    return FactoredPsi(np.zeros((k, n, 0)), np.concatenate([f.q, np.ones((k, 1))], axis=1), None)


def wiping_factors(f: PolicyFeatures) -> FactoredPsi:
    """Ψ = [J_ρ⁺ Ψ_κ, N_ρ Ψ_γ] (eqs. 34-37) in factors, P = 2 + n(n+1)."""
    return _plane_factors(f, kappa_psi)


def wiping_tilt_factors(f: PolicyFeatures) -> FactoredPsi:
    """Ψ = [J_τ⁺ [Ψ_κ; 0], N_τ Ψ_γ] in factors (see :func:`wiping_tilt_psi`)."""
    return _tilt_factors(f, kappa_psi)


def wiping_radius_factors(f: PolicyFeatures) -> FactoredPsi:
    """``wiping`` with Ψ_κ of :func:`kappa_radius_psi` in factors, P = 4 + n(n+1)."""
    return _plane_factors(f, kappa_radius_psi)


def wiping_tilt_radius_factors(f: PolicyFeatures) -> FactoredPsi:
    """``wiping-tilt`` with Ψ_κ of :func:`kappa_radius_psi` in factors, P = 4 + n(n+1)."""
    return _tilt_factors(f, kappa_radius_psi)


def _plane_factors(f: PolicyFeatures, kappa: Callable[[Array, Array], Array]) -> FactoredPsi:
    """[J_ρ⁺ Ψ_κ, N_ρ Ψ_γ] for the circle regressors ``kappa`` (c_ρ, r) -> (K, 2, h)."""
    n = f.q.shape[1]
    j_rho = tool_plane_jacobian(f.states)
    j_pinv = damped_pinv(j_rho)
    n_rho = np.eye(n) - j_pinv @ j_rho
    c_rho = circle_in_tool_plane(f.states, f.centre)
    return FactoredPsi(j_pinv @ kappa(c_rho, f.radius), _posture_phi(f.q), n_rho, j_pinv @ _kappa_dr(kappa, c_rho))


def _tilt_factors(f: PolicyFeatures, kappa: Callable[[Array, Array], Array]) -> FactoredPsi:
    """[J_τ⁺ [Ψ_κ; 0], N_τ Ψ_γ] for the circle regressors ``kappa`` (c_ρ, r) -> (K, 2, h)."""
    n = f.q.shape[1]
    j_tau = tilt_holding_jacobian(f.states)
    j_pinv = damped_pinv(j_tau)
    n_tau = np.eye(n) - j_pinv @ j_tau
    c_rho = circle_in_tool_plane(f.states, f.centre)
    psi_k = j_pinv[:, :, :2] @ kappa(c_rho, f.radius)
    return FactoredPsi(psi_k, _posture_phi(f.q), n_tau, j_pinv[:, :, :2] @ _kappa_dr(kappa, c_rho))


def _kappa_dr(kappa: Callable[[Array, Array], Array], c_rho: Array) -> Array:
    """∂Ψ_κ/∂r (K, 2, h): Ψ_κ is affine in the context radius r, so its value at r = 1 less its value at r = 0."""
    k = c_rho.shape[0]
    return kappa(c_rho, np.ones(k)) - kappa(c_rho, np.zeros(k))


def _posture_phi(q: Array) -> Array:
    """φ = [q; 1] of Ψ_γ = φᵀ ⊗ I_n, shape (K, n + 1)."""
    return np.concatenate([q, np.ones((q.shape[0], 1))], axis=1)


def linear_psi(f: PolicyFeatures) -> Array:
    """Ψ = [xᵀ c_ρᵀ 1] ⊗ I_n, shape (K, n, n(n+3))."""
    return linear_factors(f).dense()


def linear_no_circle_psi(f: PolicyFeatures) -> Array:
    """Ψ = [xᵀ 1] ⊗ I_n, shape (K, n, n(n+1)): the linear regressors without a circle centre."""
    return linear_no_circle_factors(f).dense()


def kappa_psi(c_rho: Array, radius: Array) -> Array:
    """Ψ_κ of eq. 36: [c⊥_ρ, c_ρ (1 − r/‖c_ρ‖)], shape (K, 2, 2)."""
    x, y = c_rho[:, 0], c_rho[:, 1]
    norm = np.maximum(np.sqrt(x * x + y * y), 1e-9)  # np.linalg.norm's sum, without its overhead
    out = np.empty((c_rho.shape[0], 2, 2))
    out[:, 0, 0], out[:, 1, 0] = -y, x
    out[:, :, 1] = c_rho * (1.0 - radius / norm)[:, None]
    return out


def kappa_radius_psi(c_rho: Array, radius: Array) -> Array:
    """Ψ_κ of eq. 36 with the radius learnt: [c⊥_ρ, c_ρ (1 − r/‖c_ρ‖), −c_ρ/‖c_ρ‖, −c_ρ r/‖c_ρ‖], shape (K, 2, 4).

    With weights (ω, k, β, γ), Ψ_κ b = ω c⊥ + k c (1 − r_eff/‖c‖): circles of radius
    r_eff = r₀ + α r, r₀ = β/k, α = 1 + γ/k (:func:`learnt_radius`). A demonstrated circle's
    radius already holds the constraint's offset from the radius the demonstrator was asked
    for, so how the context radius enters is left to the data. The extra weights are zero for
    data that follow eq. 36, and a ridge on them pulls towards eq. 36 (β = γ = 0), not towards
    r_eff = 0 as the weights (k r₀, k α) of [c⊥, c, −c/‖c‖, −c r/‖c‖] (the same span) would.
    """
    out = np.empty((c_rho.shape[0], 2, 4))
    out[:, :, :2] = kappa_psi(c_rho, radius)
    x, y = c_rho[:, 0], c_rho[:, 1]
    unit = c_rho / np.maximum(np.sqrt(x * x + y * y), 1e-9)[:, None]
    out[:, :, 2] = -unit
    out[:, :, 3] = -unit * np.asarray(radius, dtype=float)[:, None]
    return out


def learnt_radius(params: Array) -> tuple[Array, Array]:
    """(r₀, α) of r_eff = r₀ + α r from the circle weights (ω, k, β, γ) of the radius regressors,
    ``params`` shape (..., P) with those four first; shapes (...)."""
    k = params[..., 1]
    return params[..., 2] / k, 1.0 + params[..., 3] / k


def wiping_psi(f: PolicyFeatures) -> Array:
    """Ψ = [J_ρ⁺ Ψ_κ, N_ρ Ψ_γ] (eqs. 34-37), shape (K, n, 2 + n(n+1))."""
    return wiping_factors(f).dense()


def tilt_holding_jacobian(states: ToolStates) -> Array:
    """J_τ = [J_ρ; x_Tᵀ J_ω; y_Tᵀ J_ω]: tool-plane translation and tilt rates, shape (K, 4, n)."""
    tilt = np.einsum("kia,kin->kan", states.rotation[:, :, :2], states.jacobian[:, 3:, :])
    return np.concatenate([tool_plane_jacobian(states), tilt], axis=1)


def wiping_tilt_psi(f: PolicyFeatures) -> Array:
    """Ψ = [J_τ⁺ [Ψ_κ; 0], N_τ Ψ_γ]: eq. 34 with the wiping done at constant tool tilt.

    The literal J_ρ⁺ moves the tool point mostly by tilting the wrist, which a surface then
    projects away; a person wiping keeps the tool flat. Same parameter count as ``wiping``.
    """
    return wiping_tilt_factors(f).dense()


def wiping_radius_psi(f: PolicyFeatures) -> Array:
    """``wiping`` with the radius learnt (:func:`kappa_radius_psi`), shape (K, n, 4 + n(n+1))."""
    return wiping_radius_factors(f).dense()


def wiping_tilt_radius_psi(f: PolicyFeatures) -> Array:
    """``wiping-tilt`` with the radius learnt (:func:`kappa_radius_psi`), shape (K, n, 4 + n(n+1))."""
    return wiping_tilt_radius_factors(f).dense()


PSI: dict[str, Callable[[PolicyFeatures], Array]] = {
    "linear": linear_psi,
    "wiping": wiping_psi,
    "wiping-tilt": wiping_tilt_psi,
    "linear-no-circle": linear_no_circle_psi,
    "wiping-radius": wiping_radius_psi,
    "wiping-tilt-radius": wiping_tilt_radius_psi,
}
#: regressors that use no circle context (centre, radius)
CIRCLE_FREE = frozenset({"linear-no-circle"})
#: the same regressors in factors (:class:`FactoredPsi`), as the policy fits and predicts with them
PSI_FACTORS: dict[str, Callable[[PolicyFeatures], FactoredPsi]] = {
    "linear": linear_factors,
    "wiping": wiping_factors,
    "wiping-tilt": wiping_tilt_factors,
    "linear-no-circle": linear_no_circle_factors,
    "wiping-radius": wiping_radius_factors,
    "wiping-tilt-radius": wiping_tilt_radius_factors,
}
#: regressors whose circle term learns the radius (:func:`kappa_radius_psi`): 4 circle weights, not 2
RADIUS_LEARNT = frozenset({"wiping-radius", "wiping-tilt-radius"})
#: how many of Ψ's first columns are the circle term's (the factors' head) for the regressors that have one
CIRCLE_COLUMNS = {"wiping": 2, "wiping-tilt": 2, "wiping-radius": 4, "wiping-tilt-radius": 4}


def check_psi(name: str) -> Callable[[PolicyFeatures], Array]:
    if name not in PSI:
        raise UsageError(f"unknown policy regressors {name!r}; expected one of {', '.join(PSI)}")
    return PSI[name]


def psi_factors(name: str) -> Callable[[PolicyFeatures], FactoredPsi]:
    """The named regressors' builder in factors (UsageError for an unknown name, as :func:`check_psi`)."""
    check_psi(name)
    return PSI_FACTORS[name]
