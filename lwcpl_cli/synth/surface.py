"""Flat surfaces and the flat-surface alignment task of eq. 25, computed with numpy only.

Notation (paper eqs. 1-5, 25-28): n unit surface normal (out of the surface), p a point on
it; e(q) = [n·(t_T − p), n·x_T, n·y_T]; A = ∂e/∂q = [nᵀ ∂t_T/∂q; nᵀ ∂x_T/∂q; nᵀ ∂y_T/∂q]
(3×n); b = −Kp (e − e*) with e* the target error (zero on the surface; a press depth or a
deliberate misalignment in human mode); N = I − A⁺A; ts = A⁺b. Nothing here uses the core's
regressors, so tests can cross-check them against this independent computation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from lwcpl_cli.geometry import normal_from_roll_pitch, perpendicular_axes
from lwcpl_cli.kinematics import ToolStates


@dataclass(frozen=True)
class Surface:
    """A flat surface: unit ``normal`` (3,), ``point`` (3,) on it, metres, world frame."""

    normal: NDArray[np.float64]
    point: NDArray[np.float64]
    roll: float = 0.0
    pitch: float = 0.0

    def in_plane_axes(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Two unit vectors spanning the surface plane (world x and y tilted with it)."""
        return perpendicular_axes(self.normal)


def random_surfaces(
    rng: np.random.Generator, count: int, through: NDArray[np.float64], max_tilt: float
) -> list[Surface]:
    """``count`` surfaces through point ``through`` (3,), roll and pitch uniform in ±``max_tilt`` rad."""
    angles = rng.uniform(-max_tilt, max_tilt, size=(count, 2))
    return [
        Surface(normal_from_roll_pitch(r, p), np.asarray(through, dtype=float).copy(), float(r), float(p))
        for r, p in angles
    ]


def task_error(states: ToolStates, normal: NDArray[np.float64], point: NDArray[np.float64]) -> NDArray[np.float64]:
    """e of eq. 25 for every sample, shape (K, 3); normal and point shape (3,) or (K, 3)."""
    n = np.broadcast_to(normal, states.position.shape)
    dist = np.sum((states.position - point) * n, axis=1)
    return np.stack([dist, np.sum(states.x_axis * n, axis=1), np.sum(states.y_axis * n, axis=1)], axis=1)


def task_jacobian(states: ToolStates, normal: NDArray[np.float64]) -> NDArray[np.float64]:
    """A = ∂e/∂q, shape (K, 3, n): n projected onto ∂t_T/∂q and ∂a/∂q = ω × a."""
    n = np.broadcast_to(normal, states.position.shape)
    jv, jw = states.jacobian[:, :3, :], states.jacobian[:, 3:, :]
    # n·(ω_j × a) = ω_j·(a × n)
    rows = [
        np.einsum("ki,kij->kj", n, jv),
        np.einsum("ki,kij->kj", np.cross(states.x_axis, n), jw),
        np.einsum("ki,kij->kj", np.cross(states.y_axis, n), jw),
    ]
    return np.stack(rows, axis=1)


def pinv_rows(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """Right pseudo-inverse Aᵀ(AAᵀ)⁻¹ of full-row-rank matrices, a shape (K, s, n) -> (K, n, s)."""
    at = np.swapaxes(a, 1, 2)
    return at @ np.linalg.inv(a @ at)


def split(
    a: NDArray[np.float64], b: NDArray[np.float64], pi: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """ts = A⁺b, ns = Nπ and N = I − A⁺A; a (K, s, n), b (K, s), pi (K, n)."""
    a_pinv = pinv_rows(a)
    ts = np.einsum("kij,kj->ki", a_pinv, b)
    nproj = np.eye(a.shape[2])[None] - a_pinv @ a
    nproj = 0.5 * (nproj + np.swapaxes(nproj, 1, 2))  # exact symmetry for the tests and users
    ns = np.einsum("kij,kj->ki", nproj, pi)
    return ts, ns, nproj
