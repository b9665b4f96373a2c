"""A simple sponge contact model: the wrench the tool exerts on a flat surface.

Convention (the one ``ingest`` and ``simulate`` use): what the tool exerts on the surface,
about the tool point, in tool axes; f_z > 0 when pressing (z_T points into the surface).
The sponge is a linear spring of stiffness ``stiffness`` (N/m) along the normal, compressed
by the depth of the tool point below the surface; friction μ f_z along the tool's sliding
direction; a tilt of the tool against the surface (n·x_T, n·y_T ≠ 0) loads one edge of
the sponge more than the other, a torque ``lever`` · f_z per radian that the tool exerts
against the surface (the surface's reaction turns the tool back into alignment, so the
F/T alignment task of eq. 38 drives m_x, m_y to zero).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class SpongeModel:
    """stiffness N/m, friction coefficient μ, lever m/rad, slip speed m/s that smooths friction."""

    stiffness: float = 2000.0
    friction: float = 0.3
    lever: float = 0.02
    slip_speed: float = 0.005


def contact_wrench(
    position: NDArray[np.float64],
    rotation: NDArray[np.float64],
    velocity: NDArray[np.float64],
    normal: NDArray[np.float64],
    point: NDArray[np.float64],
    model: SpongeModel = SpongeModel(),
) -> NDArray[np.float64]:
    """[f_x f_y f_z m_x m_y m_z] in tool axes, shape (K, 6), N and N·m.

    position, velocity : tool point, shape (K, 3), world; rotation : (K, 3, 3) columns x_T y_T z_T;
    normal, point : the surface, shape (3,) or (K, 3).
    """
    n = np.broadcast_to(normal, position.shape)
    depth = -np.sum((position - point) * n, axis=1)
    fz = model.stiffness * np.maximum(depth, 0.0)
    v_tool = np.einsum("kia,ki->ka", rotation, velocity)  # velocity in tool axes
    v_xy = v_tool[:, :2]
    slip = v_xy / np.sqrt(np.sum(v_xy**2, axis=1, keepdims=True) + model.slip_speed**2)
    n_tool = np.einsum("kia,ki->ka", rotation, n)  # ≈ (tilt_x, tilt_y, −1)
    out = np.zeros((position.shape[0], 6))
    out[:, :2] = model.friction * fz[:, None] * slip
    out[:, 2] = fz
    out[:, 3] = -model.lever * fz * n_tool[:, 1]
    out[:, 4] = model.lever * fz * n_tool[:, 0]
    return out
