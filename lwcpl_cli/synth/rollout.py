"""Constrained motion u = A⁺b + Nπ (eq. 2) evaluated and integrated, batched over rows.

Every row of a batch is one robot on its own surface (normal, point) with its own circle
(centre, radius), so all trajectories of a trial integrate together: one pinocchio pass per
time step for the whole batch.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from lwcpl_cli.kinematics import ToolStates, tool_states
from lwcpl_cli.robots import Robot
from lwcpl_cli.synth.ground_truth_policy import PolicyParams, true_policy
from lwcpl_cli.synth.surface import split, task_error, task_jacobian

KP = 5.0  # task gain of b = −Kp e (eq. 25)


@dataclass(frozen=True)
class Contexts:
    """Per-row surface and circle: normal, point, centre shape (M, 3); radius shape (M,)."""

    normal: NDArray[np.float64]
    point: NDArray[np.float64]
    centre: NDArray[np.float64]
    radius: NDArray[np.float64]


@dataclass(frozen=True)
class Parts:
    """Everything the truth records at one batch of states; shapes (M, ...)."""

    states: ToolStates
    e: NDArray[np.float64]
    A: NDArray[np.float64]
    b: NDArray[np.float64]
    pi: NDArray[np.float64]
    ts: NDArray[np.float64]
    ns: NDArray[np.float64]
    N: NDArray[np.float64]

    @property
    def u(self) -> NDArray[np.float64]:
        return self.ts + self.ns


def decompose(
    robot: Robot,
    q: NDArray[np.float64],
    ctx: Contexts,
    params: PolicyParams,
    *,
    target: NDArray[np.float64] | float = 0.0,
    speed: NDArray[np.float64] | float = 1.0,
    kp: float = KP,
) -> Parts:
    """Task, policy and split at joint positions q (M, n); ``target`` e* (M, 3) gives b = −Kp (e − e*)."""
    states = tool_states(robot, q)
    e = task_error(states, ctx.normal, ctx.point)
    a = task_jacobian(states, ctx.normal)
    b = -kp * (e - target)
    pi = true_policy(states, q, ctx.centre, ctx.radius, robot.lower, robot.upper, params, speed)
    ts, ns, nproj = split(a, b, pi)
    return Parts(states, e, a, b, pi, ts, ns, nproj)


def stack_parts(parts: list[Parts]) -> dict[str, NDArray[np.float64]]:
    """Time-major list of batches -> arrays of shape (M, T, ...)."""
    keys = ("e", "A", "b", "pi", "ts", "ns", "N")
    out = {key: np.stack([getattr(p, key) for p in parts], axis=1) for key in keys}
    out["position"] = np.stack([p.states.position for p in parts], axis=1)
    out["rotation"] = np.stack([p.states.rotation for p in parts], axis=1)
    return out


def rollout_euler(
    robot: Robot, q0: NDArray[np.float64], ctx: Contexts, params: PolicyParams, steps: int, dt: float
) -> tuple[NDArray[np.float64], dict[str, NDArray[np.float64]]]:
    """Integrate q̇ = u(q) with explicit Euler (the paper's protocol, 50 Hz).

    Returns q shape (M, steps, n) and the stacked :class:`Parts` at those states. Each
    sample (q_k, u_k) is exactly consistent whatever the integration error.
    """
    q = np.array(q0, dtype=float)
    qs, parts = [], []
    for _ in range(steps):
        p = decompose(robot, q, ctx, params)
        qs.append(q)
        parts.append(p)
        q = q + dt * p.u
    return np.stack(qs, axis=1), stack_parts(parts)
