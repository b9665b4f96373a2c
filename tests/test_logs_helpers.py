"""Shared helpers of the log/ingest tests: a synthetic wiping demonstration on the iiwa.

The tool point approaches a plane, circles on it (in contact, f_z = 10 N) and retreats;
joint angles come from damped least-squares IK on the tool position, so the demonstration
is what a robot would log. Imported by test_logs*.py / test_ingest*.py / test_info*.py.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from lwcpl_cli.logs.model import JointLog

REAL_LOGS = Path(__file__).resolve().parents[2] / "shared" / "real_logs"
TRAKSTAR = Path(__file__).resolve().parents[2] / "shared" / "real_data" / "trakstar"
CENTRE = np.array([0.55, 0.0, 0.35])
RADIUS = 0.06
Q0 = np.array([0.0, 0.6, 0.0, -1.3, 0.0, 1.2, 0.0])


@cache
def iiwa():  # type: ignore[no-untyped-def]
    from lwcpl_cli.robots import load_robot

    return load_robot("iiwa")


def tool_path(rate: float = 100.0, laps: float = 2.0, approach_s: float = 1.0, lap_s: float = 4.0) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Tool positions (K, 3) and the in-contact mask (K,)."""
    n_a, n_c = int(approach_s * rate), int(laps * lap_s * rate)
    start = CENTRE + [RADIUS, 0.0, 0.0]
    s = 0.5 - 0.5 * np.cos(np.linspace(0, np.pi, n_a))
    down = start + np.outer(1 - s, [0.0, 0.0, 0.05])
    th = np.linspace(0, 2 * np.pi * laps, n_c, endpoint=False)
    circ = CENTRE + RADIUS * np.column_stack([np.cos(th), np.sin(th), np.zeros_like(th)])
    up = start + np.outer(s, [0.0, 0.0, 0.05])
    p = np.concatenate([down, circ, up])
    contact = np.concatenate([np.zeros(n_a, bool), np.ones(n_c, bool), np.zeros(n_a, bool)])
    return p, contact


def ik(targets: NDArray[np.float64], q0: NDArray[np.float64] = Q0, iters: int = 3) -> NDArray[np.float64]:
    """Joint angles (K, 7) whose tool point follows ``targets`` (K, 3)."""
    from lwcpl_cli.kinematics import tool_states

    robot = iiwa()
    q = q0.copy()
    for _ in range(30):  # converge on the first target
        st = tool_states(robot, q[None])
        q = q + _dls(st.jacobian[0, :3], targets[0] - st.position[0], q, q0)
    out = np.empty((targets.shape[0], 7))
    for i, target in enumerate(targets):
        for _ in range(iters):
            st = tool_states(robot, q[None])
            q = q + _dls(st.jacobian[0, :3], target - st.position[0], q, q0)
        out[i] = q
    return out


def _dls(j: NDArray[np.float64], err: NDArray[np.float64], q: NDArray[np.float64], q0: NDArray[np.float64]) -> NDArray[np.float64]:
    jp = j.T @ np.linalg.inv(j @ j.T + 1e-6 * np.eye(3))
    return jp @ err + 0.1 * (np.eye(7) - jp @ j) @ (q0 - q)


@cache
def _demo_q(rate: float) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    p, contact = tool_path(rate)
    return ik(p), contact


def demo_log(rate: float = 100.0, wrench: bool = True, noise: float = 0.0, seed: int = 0, t0_ns: int = 1_700_000_000_000_000_000) -> JointLog:
    """The synthetic demonstration as a JointLog (copy; safe to modify)."""
    q, contact = _demo_q(rate)
    rng = np.random.default_rng(seed)
    k = q.shape[0]
    t = t0_ns + np.round(np.arange(k) * 1e9 / rate).astype(np.int64)
    pos = q + rng.normal(scale=noise, size=q.shape) if noise else q.copy()
    names = tuple(f"lbr_iiwa_joint_{i}" for i in range(1, 8))
    w = None
    if wrench:
        w = np.zeros((k, 6))
        w[:, 2] = np.where(contact, 10.0, 0.0) + rng.normal(scale=0.2, size=k)
    return JointLog(names, t, pos, velocity=None, header_ns=t - 3_000_000, wrench_t_ns=t.copy() if wrench else None, wrench=w)
