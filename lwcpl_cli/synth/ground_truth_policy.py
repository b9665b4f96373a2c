"""The true unconstrained wiping policy of the synthetic demonstrations (numpy only).

Notation (paper eqs. 29-37): ρ the tool's x_T-y_T plane; J_ρ = [x_Tᵀ; y_Tᵀ] J_v (2×n, eq. 31)
the Jacobian of the tool point's x and y coordinates in tool axes, N_ρ = I − J_ρ⁺J_ρ;
c_ρ = [x_T·(c − t_T), y_T·(c − t_T)] the circle centre c in tool x/y coordinates,
c⊥_ρ = [−c_y, c_x]; κ = ω c⊥_ρ + k c_ρ (1 − r/‖c_ρ‖) (eq. 36: circles of radius r about c);
γ a posture term that saturates (tanh) plus a joint-limit-avoidance gradient
(Chan & Dubey), neither linear in q, so neither regressor family holds the truth exactly.

The wiping motion keeps the tool's tilt: with J_τ = [J_ρ; x_Tᵀ J_ω; y_Tᵀ J_ω] (4×n, the
tool-plane translation and the rotations about x_T and y_T), N_τ = I − J_τ⁺J_τ,

    π = J_τ⁺ [κ; 0; 0] + N_τ γ.

This is the paper's form π = J_ρ⁺ κ + N_ρ γ' (eq. 30): J_ρ π = κ, so π − J_ρ⁺κ lies in
the null space of J_ρ and γ' = π − J_ρ⁺κ is a tertiary "hold the tilt, keep the posture"
policy. The plain J_ρ⁺ κ moves the tool point mostly by tilting the wrist, which the
surface constraint then projects away (J_ρ N J_ρ⁺ ≈ 0.2 on the iiwa): no circles would
reach the surface. A person wiping keeps the tool flat, and so does this policy
(``hold_tilt=True``, the human mode). ``hold_tilt=False`` is the literal eq. 36 policy
π = J_ρ⁺ κ + N_ρ γ (the protocol mode, the benchmark): it lies far from every surface's
null space, so the constraint matters (u ≠ π) as in the paper's experiment, whereas the
tilt-holding π lies almost inside the null space of any surface the tool is aligned with.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np
from numpy.typing import NDArray

from lwcpl_cli.kinematics import ToolStates
from lwcpl_cli.synth.surface import pinv_rows

HOME = (0.0, 0.6, 0.0, -1.4, 0.0, 1.1, 0.0)


@dataclass(frozen=True)
class PolicyParams:
    """Gains of the true policy.

    omega : rad/s, angular speed of the circle (positive: counter-clockwise about z_T)
    k : 1/s, radial gain pulling the tool onto the circle
    posture_gain : 1/s; posture_scale : rad, where tanh saturates
    limit_gain : rad²/s, weight of the joint-limit-avoidance gradient
    home : shape (n,), rad, the comfortable posture γ pulls towards
    """

    omega: float = np.pi
    k: float = 2.0
    posture_gain: float = 0.5
    posture_scale: float = 0.3
    limit_gain: float = 0.01
    home: tuple[float, ...] = field(default=HOME)
    hold_tilt: bool = True

    def describe(self) -> dict[str, object]:
        def value(v: float | bool | tuple[float, ...]) -> object:
            return list(v) if isinstance(v, tuple) else v if isinstance(v, bool) else float(v)

        return {key: value(v) for key, v in asdict(self).items()}


def circle_centre_in_tool(states: ToolStates, centre: NDArray[np.float64]) -> NDArray[np.float64]:
    """c_ρ: the centre (3,) or (K, 3) in tool x/y coordinates, shape (K, 2)."""
    d = np.asarray(centre, dtype=float) - states.position
    return np.stack([np.sum(states.x_axis * d, axis=1), np.sum(states.y_axis * d, axis=1)], axis=1)


def plane_jacobian(states: ToolStates) -> NDArray[np.float64]:
    """J_ρ of eq. 31, shape (K, 2, n)."""
    axes = states.rotation[:, :, :2]  # columns x_T, y_T
    return np.swapaxes(axes, 1, 2) @ states.jacobian[:, :3, :]


def kappa(
    c_rho: NDArray[np.float64],
    radius: float | NDArray[np.float64],
    params: PolicyParams,
    speed: float | NDArray[np.float64] = 1.0,
) -> NDArray[np.float64]:
    """κ of eq. 36 with weights (ω·speed, k), shape (K, 2), m/s in tool axes.

    ``speed`` (scalar or shape (K,)) scales ω: a human demonstrator's varying pace.
    """
    omega = params.omega * np.asarray(speed, dtype=float)
    perp = np.stack([-c_rho[:, 1], c_rho[:, 0]], axis=1)
    dist = np.maximum(np.linalg.norm(c_rho, axis=1), 1e-9)
    radial = (1.0 - np.asarray(radius, dtype=float) / dist)[:, None] * c_rho
    return np.reshape(omega, (-1, 1)) * perp + params.k * radial


def gamma(q: NDArray[np.float64], lower: NDArray[np.float64], upper: NDArray[np.float64], params: PolicyParams) -> NDArray[np.float64]:
    """γ: saturating posture pull plus joint-limit avoidance, q (K, n) -> (K, n) rad/s."""
    home = np.asarray(params.home, dtype=float)
    s = params.posture_scale
    posture = -params.posture_gain * s * np.tanh((q - home) / s)
    span = upper - lower
    # gradient of Σ span² / (4 (u − q)(q − l)): zero mid-range, infinite at the limits
    grad = span**2 * (2.0 * q - upper - lower) / (4.0 * (upper - q) ** 2 * (q - lower) ** 2)
    return posture - params.limit_gain * grad


def true_policy(
    states: ToolStates,
    q: NDArray[np.float64],
    centre: NDArray[np.float64],
    radius: float | NDArray[np.float64],
    lower: NDArray[np.float64],
    upper: NDArray[np.float64],
    params: PolicyParams,
    speed: float | NDArray[np.float64] = 1.0,
) -> NDArray[np.float64]:
    """π = J_τ⁺ [κ; 0; 0] + N_τ γ (or J_ρ⁺ κ + N_ρ γ) for every sample, shape (K, n), rad/s.

    centre shape (3,) or (K, 3), m; radius scalar or (K,), m; q shape (K, n), rad.
    """
    j_tau = tilt_plane_jacobian(states) if params.hold_tilt else plane_jacobian(states)
    j_pinv = pinv_rows(j_tau)
    n_tau = np.eye(q.shape[1])[None] - j_pinv @ j_tau
    k = kappa(circle_centre_in_tool(states, centre), radius, params, speed)
    k_term = np.einsum("kij,kj->ki", j_pinv[:, :, :2], k)
    return k_term + np.einsum("kij,kj->ki", n_tau, gamma(q, lower, upper, params))


def tilt_plane_jacobian(states: ToolStates) -> NDArray[np.float64]:
    """J_τ = [J_ρ; x_Tᵀ J_ω; y_Tᵀ J_ω], shape (K, 4, n)."""
    axes = np.swapaxes(states.rotation[:, :, :2], 1, 2)
    return np.concatenate([plane_jacobian(states), axes @ states.jacobian[:, 3:, :]], axis=1)
