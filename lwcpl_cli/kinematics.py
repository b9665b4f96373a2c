"""Batched tool kinematics over K joint configurations (pinocchio, LOCAL_WORLD_ALIGNED).

Notation (paper eqs. 25-31): t_T tool origin, x_T, y_T, z_T tool axes (columns of R),
J̄_T the 6×q geometric Jacobian [v; ω] at the tool point in world axes,
∂t_T/∂q = J_v and ∂a/∂q = ω × a for each tool axis a.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from lwcpl_cli.errors import UsageError
from lwcpl_cli.robots import Robot


@dataclass(frozen=True)
class ToolStates:
    """Tool poses and Jacobians, all arrays batched over the first axis.

    Attributes
    ----------
    position : shape (K, 3), metres, world frame
    rotation : shape (K, 3, 3), columns x_T, y_T, z_T
    jacobian : shape (K, 6, n), [linear; angular] at the tool point, world axes
    """

    position: NDArray[np.float64]
    rotation: NDArray[np.float64]
    jacobian: NDArray[np.float64]

    @property
    def x_axis(self) -> NDArray[np.float64]:
        return self.rotation[:, :, 0]

    @property
    def y_axis(self) -> NDArray[np.float64]:
        return self.rotation[:, :, 1]

    @property
    def z_axis(self) -> NDArray[np.float64]:
        return self.rotation[:, :, 2]

    def axis_jacobian(self, axis: int) -> NDArray[np.float64]:
        """∂a/∂q for tool axis ``axis`` (0=x, 1=y, 2=z), shape (K, 3, n)."""
        a = self.rotation[:, :, axis]
        omega = self.jacobian[:, 3:, :]
        # column j is ω_j × a
        return np.cross(omega, a[:, :, None], axis=1)


def tool_states(robot: Robot, q: NDArray[np.float64]) -> ToolStates:
    """Forward kinematics and the tool Jacobian for every row of ``q`` (shape (K, n))."""
    import pinocchio as pin

    q = np.ascontiguousarray(np.atleast_2d(q), dtype=float)
    k, n = q.shape
    if n != robot.nq:
        raise UsageError(f"expected q with {robot.nq} columns, got {n}")
    model, data, fid = robot.model, robot.new_data(), robot.tool_frame_id
    pose = np.empty((k, 4, 4))
    jac = np.empty((k, 6, n))
    frame = pin.LOCAL_WORLD_ALIGNED
    oMf = data.oMf  # type: ignore[attr-defined]
    for i in range(k):  # pinocchio has no batched API; each call is ~1 µs of C++
        jac[i] = pin.computeFrameJacobian(model, data, q[i], fid, frame)
        pose[i] = oMf[fid].homogeneous  # one copy instead of two (translation, rotation)
    return ToolStates(np.ascontiguousarray(pose[:, :3, 3]), np.ascontiguousarray(pose[:, :3, :3]), jac)


def tool_point_jacobian(states: ToolStates) -> NDArray[np.float64]:
    """Φ_A of eq. 27: [∂t_T/∂q; ∂x_T/∂q; ∂y_T/∂q], shape (K, 9, n)."""
    return np.concatenate(
        [states.jacobian[:, :3, :], states.axis_jacobian(0), states.axis_jacobian(1)], axis=1
    )
