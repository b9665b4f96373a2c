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
from lwcpl_cli.kinematics import ToolStates, tool_states
from lwcpl_cli.regressors import PolicyFeatures, wiping_psi
from lwcpl_cli.robots import IDENTITY_KEYS, Robot

Array = NDArray[np.float64]


class NullSpacePolicy(Protocol):
    def predict(self, q: Array, context: Any = None, *, states: ToolStates | None = None) -> Array: ...


class CirclePolicy:
    """A hand-written wiping policy: π = J_ρ⁺ κ + N_ρ γ (eqs. 30-31, 36).

    κ = ω c⊥_ρ + k c_ρ (1 − r/‖c_ρ‖) turns the tool about the circle centre at ``omega``
    rad/s and pulls it onto the circle with gain ``k`` (1/s); γ = k_q (q_home − q) keeps a
    comfortable posture in the remaining null space. That is the ``wiping`` regressors Ψ of
    eq. 34 times hand-picked parameters (:meth:`theta`), so it is computed by them.
    """

    def __init__(self, robot: Robot, q_home: Array, *, omega: float = 2 * np.pi / 4, k: float = 2.0, k_q: float = 0.5) -> None:
        self.robot = robot
        self.regressors = "wiping"
        self.q_home = np.asarray(q_home, float)
        self.omega, self.k, self.k_q = omega, k, k_q

    def theta(self) -> Array:
        """θ with Ψ θ = π: [ω, k] for Ψ_κ, then Θ (n + 1, n) flattened for Ψ_γ = φᵀ ⊗ N_ρ,
        φ = [q; 1], chosen so that Θᵀ φ = k_q (q_home − q)."""
        n = self.q_home.size
        gamma = np.vstack([-self.k_q * np.eye(n), self.k_q * self.q_home])
        return np.r_[self.omega, self.k, gamma.ravel()]

    def predict(self, q: Array, context: Any = None, *, states: ToolStates | None = None) -> Array:
        """π̃ for every row of ``q`` (K, n); zeros where no context is given."""
        q2 = np.atleast_2d(np.asarray(q, float))
        if context is None:
            return np.zeros_like(q2)
        k = q2.shape[0]
        f = PolicyFeatures(
            q2, states if states is not None else tool_states(self.robot, q2),
            np.broadcast_to(np.asarray(context.centre, float), (k, 3)), np.full(k, float(context.radius)),
        )
        return wiping_psi(f) @ self.theta()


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


def check_policy_robot(policy: Any, robot: Robot, where: str = "the policy") -> None:
    """Refuse a policy whose robot, URDF, tip frame, tool offset or joints differ from ``robot``."""
    got, want = policy.robot.describe(), robot.describe()
    for key in IDENTITY_KEYS:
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
