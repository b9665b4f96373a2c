"""Per-step tool kinematics with reusable pinocchio scratch data, and the start-pose IK.

:func:`lwcpl_cli.kinematics.tool_states` is batched and allocates per call; the control loop
needs one configuration at a time at 240 Hz, so this keeps one ``data`` per loop.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from lwcpl_cli.errors import SimulationError
from lwcpl_cli.geometry import perpendicular_axes
from lwcpl_cli.robots import Robot

Array = NDArray[np.float64]


class ToolModel:
    """Tool point t_T (3,), axes R (3, 3) and Jacobian J̄_T (6, n) of one configuration."""

    def __init__(self, robot: Robot) -> None:
        import pinocchio as pin

        self._pin, self.robot = pin, robot
        self._data = robot.new_data()

    def state(self, q: Array) -> tuple[Array, Array, Array]:
        """(t_T, R, J̄_T) at ``q`` (n,), world axes, J̄_T LOCAL_WORLD_ALIGNED [v; ω]."""
        pin, r = self._pin, self.robot
        jac = pin.computeFrameJacobian(r.model, self._data, q, r.tool_frame_id, pin.LOCAL_WORLD_ALIGNED)
        m = self._data.oMf[r.tool_frame_id]
        return m.translation.copy(), m.rotation.copy(), jac


def solve_start_pose(
    robot: Robot,
    position: Array,
    z_axis: Array,
    q_seed: Array,
    *,
    iterations: int = 400,
    tolerance: float = 1e-6,
) -> Array:
    """A configuration with the tool at ``position`` and tool z along ``z_axis``.

    Damped Gauss-Newton on the 5-D task [t_T − position; z_T × z_axis]; the free rotation
    about z_T is used to stay near ``q_seed`` (null-space pull). Raises SimulationError when
    the pose is out of reach.
    """
    tool, q = ToolModel(robot), np.array(q_seed, dtype=float)
    lo, hi = robot.lower + 0.05, robot.upper - 0.05
    for i in range(iterations):
        t, rot, jac = tool.state(q)
        err, jt = _pose_task(t, rot, jac, position, z_axis)
        if np.linalg.norm(err) < tolerance:
            return q
        jinv = jt.T @ np.linalg.inv(jt @ jt.T + 1e-6 * np.eye(len(err)))
        pull = 0.2 if i < iterations // 2 else 0.0  # posture first, then exact convergence
        dq = -jinv @ err + pull * (np.eye(len(q)) - jinv @ jt) @ (q_seed - q)
        q = np.clip(q + np.clip(dq, -0.2, 0.2), lo, hi)
    raise SimulationError(
        f"the start pose {np.round(position, 3).tolist()} m with tool z {np.round(z_axis, 3).tolist()} is out of "
        f"the robot's reach (pose error {np.linalg.norm(err):.3g}); move the surface (--apex) or change its normal"
    )


def _pose_task(t: Array, rot: Array, jac: Array, position: Array, z_axis: Array) -> tuple[Array, Array]:
    import pinocchio as pin  # lazy like ToolModel's: importing it takes 0.14 s

    z = rot[:, 2]
    # ż_T = ω × z_T = −[z_T]× ω, so d(z_T × a)/dt = −[a]× ż_T
    dz = -pin.skew(z) @ jac[3:]
    rows = np.vstack([jac[:3], -pin.skew(z_axis) @ dz])
    # keep two components of z_T × a (the third is dependent): project on axes ⊥ a
    basis = np.vstack(perpendicular_axes(z_axis))
    err = np.r_[t - position, basis @ np.cross(z, z_axis)]
    return err, np.vstack([rows[:3], basis @ rows[3:]])
