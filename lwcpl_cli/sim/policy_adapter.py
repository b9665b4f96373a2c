"""Null-space policies π̃(q) for the loop: the learned one, and a hand-written stand-in.

Both follow the interface of :class:`lwcpl_cli.locally_weighted.LocallyWeightedPolicy`:
``predict(q (K, n), context) -> u (K, n)`` with ``context`` a circle (centre (3,) world m,
radius m). :func:`check_policy_robot` refuses a policy learned on another robot or tool.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from lwcpl_cli.errors import ArtifactError
from lwcpl_cli.kinematics import ToolStates
from lwcpl_cli.robots import Robot
from lwcpl_cli.sim.tool import ToolModel

Array = NDArray[np.float64]


class NullSpacePolicy(Protocol):
    def predict(self, q: Array, context: Any = None, *, states: ToolStates | None = None) -> Array: ...


@dataclass(frozen=True)
class CircleContext:
    """The circle to wipe, as the wiping regressors take it: centre (3,) world m, radius m."""

    centre: Array
    radius: float


def make_context(centre: Array, radius: float) -> Any:
    """The core library's ``WipingContext`` when it is importable, else :class:`CircleContext`."""
    try:
        from lwcpl_cli.locally_weighted import WipingContext
    except ImportError:
        return CircleContext(np.asarray(centre, float), float(radius))
    return WipingContext(centre=np.asarray(centre, float), radius=float(radius))


def circle_coordinates(t: Array, rot: Array, centre: Array) -> Array:
    """c_ρ: the circle centre in the tool's x/y axes relative to the tool point, shape (2,)."""
    d = centre - t
    return np.array([rot[:, 0] @ d, rot[:, 1] @ d])


class CirclePolicy:
    """A hand-written wiping policy: π = J_ρ⁺ κ + N_ρ γ (eqs. 30-31, 36).

    κ = ω c⊥_ρ + k c_ρ (1 − r/‖c_ρ‖) turns the tool about the circle centre at ``omega``
    rad/s and pulls it onto the circle with gain ``k`` (1/s); γ = k_q (q_home − q) keeps a
    comfortable posture in the remaining null space.
    """

    def __init__(self, robot: Robot, q_home: Array, *, omega: float = 2 * np.pi / 4, k: float = 2.0, k_q: float = 0.5) -> None:
        self.robot = robot
        self.regressors = "wiping"
        self._tool, self.q_home = ToolModel(robot), np.asarray(q_home, float)
        self.omega, self.k, self.k_q = omega, k, k_q

    def predict(self, q: Array, context: Any = None, *, states: ToolStates | None = None) -> Array:
        """π̃ for every row of ``q`` (K, n); zeros where no context is given (``states`` unused)."""
        q2 = np.atleast_2d(q)
        if context is None:
            return np.zeros_like(q2)
        return np.array([self._one(qi, np.asarray(context.centre, float), float(context.radius)) for qi in q2])

    def _one(self, q: Array, centre: Array, radius: float) -> Array:
        t, rot, jac = self._tool.state(q)
        c = circle_coordinates(t, rot, centre)
        dist = max(float(np.linalg.norm(c)), 1e-6)
        kappa = self.omega * np.array([-c[1], c[0]]) + self.k * c * (1.0 - radius / dist)
        j_rho = rot[:, :2].T @ jac[:3]
        j_inv = np.linalg.pinv(j_rho)
        gamma = self.k_q * (self.q_home - q)
        return j_inv @ kappa + gamma - j_inv @ (j_rho @ gamma)


@dataclass(frozen=True)
class PolicyDefaults:
    """Where a policy was demonstrated: mean circle centre (3,) m, mean radius m, a joint
    configuration (n,) inside its receptive fields (their mean centre)."""

    centre: Array | None
    radius: float | None
    q_seed: Array | None


def policy_defaults(policy: Any) -> PolicyDefaults:
    """The demonstrated circle and posture of a fitted LocallyWeightedPolicy (None where it records none)."""
    circles = policy.demo_circles_
    centre = np.mean([np.asarray(c.centre, float) for c in circles.values()], axis=0) if circles else None
    radius = float(np.mean([c.radius for c in circles.values()])) if circles else None
    q_seed = np.asarray(policy.fields_.centres, float).mean(axis=0)
    return PolicyDefaults(centre, radius, q_seed)


_ROBOT_KEYS = ("robot", "urdf_sha256", "tip_frame", "joint_names")


def check_policy_robot(policy: Any, robot: Robot, where: str = "the policy") -> None:
    """Refuse a policy whose robot, URDF, tip frame, tool offset or joints differ from ``robot``."""
    got, want = policy.robot.describe(), robot.describe()
    for key in _ROBOT_KEYS:
        if key in got and list_or(got[key]) != list_or(want[key]):
            raise ArtifactError(
                f"{where} was learned for {key} {got[key]!r}, but the simulator has {want[key]!r}; "
                "simulate a policy learned on the pybullet_data KUKA iiwa"
            )
    offset = np.asarray(got["tool_offset"], float)
    if offset.shape != (3,) or not np.allclose(offset, robot.tool_offset, atol=1e-6):
        raise ArtifactError(
            f"{where} was learned with tool offset {offset.tolist()} m, the simulator's tool is at "
            f"{robot.tool_offset.tolist()} m; re-fit with --tool-offset {robot.tool_offset[2]}"
        )


def list_or(value: Any) -> Any:
    return list(value) if isinstance(value, list | tuple) else value
