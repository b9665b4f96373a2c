"""The force/torque alignment task of eqs. 38-39 with a policy in its null space.

e_F = [f_c − f_z, −m_x, −m_y]                         (eq. 38)
J_F = S J6,  J6 = diag(Rᵀ, Rᵀ) J̄_T,  S picks [v_z, ω_x, ω_y]   (eq. 39)
b   = Kp e_F + Kd ė_F
u   = J_F⁺ b + (I − J_F⁺ J_F) π̃(q)

Two choices of J_F⁺ (a name→function table, :data:`INVERSES`):

- ``pinv``: the paper's damped pseudo-inverse of J_F (3 × n). Its least-norm solution lets
  an alignment rotation slide the tool point sideways (≈0.36 m/s per rad/s at a wiping
  pose), which couples the torque loop to the motion and limits the torque gain.
- ``right`` (default, it measures best): J6^# Sᵀ with J6^# the damped pseudo-inverse of the
  full 6 × n Jacobian; still a right inverse of J_F (J_F J6^# Sᵀ = I away from
  singularities), but the tool twist it asks for is exactly Sᵀ b, with no slide.

Both are damped (Levenberg: (JJᵀ + λ² I)⁻¹) and joint speeds are clipped by scaling the whole
command so its direction is kept.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from lwcpl_cli.errors import UsageError
from lwcpl_cli.regressors import damped_pinv

Array = NDArray[np.float64]
SELECT = np.array([2, 3, 4])  # rows v_z, ω_x, ω_y of the tool-axes twist [v; ω]


def tool_axes_jacobian(rotation: Array, jacobian: Array) -> Array:
    """J6 = diag(Rᵀ, Rᵀ) J̄_T: the tool twist in tool axes, shape (6, n)."""
    return np.vstack([rotation.T @ jacobian[:3], rotation.T @ jacobian[3:]])


def force_task_jacobian(rotation: Array, jacobian: Array) -> Array:
    """J_F of eq. 39, shape (3, n): rows z_Tᵀ J_v, x_Tᵀ J_ω, y_Tᵀ J_ω."""
    return tool_axes_jacobian(rotation, jacobian)[SELECT]


def force_error(wrench: Array, force_target: float) -> Array:
    """e_F of eq. 38 from the wrench [f; m] (6,) in tool axes, shape (3,)."""
    return np.array([force_target - wrench[2], -wrench[3], -wrench[4]])


def _inverse_pinv(j6: Array, damping: float) -> Array:
    return damped_pinv(j6[SELECT], damping)


def _inverse_right(j6: Array, damping: float) -> Array:
    return damped_pinv(j6, damping)[:, SELECT]


INVERSES: dict[str, Callable[[Array, float], Array]] = {"right": _inverse_right, "pinv": _inverse_pinv}
DEFAULT_INVERSE = "right"
DEFAULT_KP: dict[str, tuple[float, float, float]] = {"right": (0.01, 60.0, 60.0), "pinv": (0.01, 20.0, 20.0)}


def check_inverse(name: str) -> str:
    if name not in INVERSES:
        raise UsageError(f"unknown inverse {name!r}; expected one of {', '.join(INVERSES)}")
    return name


@dataclass(frozen=True)
class ControllerSpec:
    """Gains and limits of the alignment task.

    kp, kd : shape (3,), for [f_z (m/s per N), m_x, m_y (rad/s per Nm)]; kd in the same units × s.
        kp defaults per inverse (:data:`DEFAULT_KP`): the torque gain at which each is
        stable with margin (``right`` measured stable to 80, ``pinv`` oscillates at 60).
    force_target : f_c, N
    inverse : ``right`` or ``pinv``
    damping : λ of the damped inverses
    max_speed : joint-speed limit, rad/s (the whole command is scaled to respect it)
    """

    kp: tuple[float, float, float] | None = None
    kd: tuple[float, float, float] = (0.0, 0.0, 0.0)
    force_target: float = 10.0
    inverse: str = DEFAULT_INVERSE
    damping: float = 0.01
    max_speed: float = 1.5

    def __post_init__(self) -> None:
        check_inverse(self.inverse)
        if self.kp is None:
            object.__setattr__(self, "kp", DEFAULT_KP[self.inverse])
        if not np.isfinite(self.force_target) or self.force_target <= 0:
            raise UsageError(f"expected a positive force target in N, got {self.force_target}")


class AlignmentController:
    """Computes u from the tool state, the measured wrench and a null-space policy value.

    Holds only the previous error (for the D term); call :meth:`reset` between runs.
    """

    def __init__(self, spec: ControllerSpec, dt: float) -> None:
        self.spec, self.dt = spec, dt
        self._kp, self._kd = np.asarray(spec.kp, float), np.asarray(spec.kd, float)
        self._use_kd = bool(np.any(self._kd))
        self._inverse = INVERSES[spec.inverse]
        self._last_error: Array | None = None

    def reset(self) -> None:
        self._last_error = None

    def task(self, wrench: Array) -> Array:
        """b = Kp e_F + Kd ė_F, shape (3,)."""
        e = force_error(wrench, self.spec.force_target)
        b = self._kp * e
        if self._use_kd and self._last_error is not None:
            b = b + self._kd * (e - self._last_error) / self.dt
        self._last_error = e
        return b

    def command(self, rotation: Array, jacobian: Array, wrench: Array, policy: Array | None) -> Array:
        """u = J_F⁺ b + (I − J_F⁺ J_F) π̃, clipped; rotation (3, 3), jacobian (6, n), policy (n,)."""
        j6 = tool_axes_jacobian(rotation, jacobian)
        jf_inv = self._inverse(j6, self.spec.damping)
        u = jf_inv @ self.task(wrench)
        if policy is not None:
            u = u + policy - jf_inv @ (j6[SELECT] @ policy)
        return clip_speed(u, self.spec.max_speed)


def clip_speed(u: Array, limit: float) -> Array:
    """Scale ``u`` so no joint exceeds ``limit`` rad/s (direction kept)."""
    peak = float(np.max(np.abs(u)))
    return u * (limit / peak) if peak > limit else u
