"""The paper's flat-surface model (eq. 25) fitted directly: A(x) from the unit normal n alone.

e(x) = [n·(t_T − p); n·x_T; n·y_T] gives A(x) = [nᵀ∂t_T/∂q; nᵀ∂x_T/∂q; nᵀ∂y_T/∂q]: two free
parameters, where the closed form's relaxation (eqs. 8-13) leaves W̃ 48 and noise in the
task directions uses that freedom. For a fixed n the task b is linear in its parameters,
so they come out by linear least squares (variable projection) and only n is searched:

- ``full``: b = W_b Φ_b(x), the paper's Φ_b (any set of :mod:`lwcpl_cli.regressors`). The
  residual is then a quadratic form in n, and n is the eigenvector of its smallest
  eigenvalue: closed form, no search.
- ``restricted``: eq. 25's own task, b = −K e + c with one gain and one offset per row (K
  diagonal; c absorbs a held tilt and the surface offset n·p): row r of b regressed on
  [e_r(n), 1]. Nested in ``full`` (n·t_T is a combination of t_T's columns) but with 6
  parameters instead of 30:
  it resists noise that the full family fits; it is biased when the demonstrator's target
  depends on the pose. n is found by Levenberg-Marquardt on the sphere from
  several starts (the full family's n, the closed form's, the mean tool axis, the ingest
  circle's plane, and the best points of a coarse grid).

Everything is computed from R of H = QR (w × w), not from the K samples: for any
combination c of H's columns ‖H c‖ = ‖R c‖, so each evaluation costs O(w²) whatever K.

The W of a fit is laid out as the closed form's W̃ (rows [e_r ⊗ n, β_r], so that
W H_k = A(x_k) u_k − b(x_k)), and the split of :func:`lwcpl_cli.constraints.split_with`
applies unchanged.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import cast

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

FAMILIES = ("restricted", "full")
#: columns of H: Φ_A u is [∂t_T/∂q u; ∂x_T/∂q u; ∂y_T/∂q u] (3 blocks of 3), then −Φ_b
#: whose first 10 columns are [t_T; x_T; y_T; 1]
_W_A = 9
_GRID = 96


@dataclass
class SurfaceFit:
    """One family's fit of eq. 25 to one demonstration (or part of one)."""

    family: str
    normal: Array  # (3,), unit; sign fixed: its largest entry is positive
    coef: Array  # (3, p) b parameters: restricted p = 2 (b_r = coef_r · [e_r, 1]); full p = w_b
    residual: float  # RMS of the row-weighted residual A u − b over the samples fitted
    W: Array  # (3, w) in the closed form's layout (W H_k = A u_k − b_k)
    halves_deg: float | None = None  # angle between the normals of two interleaved halves
    halves_dN: float | None = None  # largest |Ñ_a − Ñ_b| of those halves at probe samples
    held_out: float | None = None  # two-fold held-out residual (row-weighted sum of squares)
    rival: float | None = None  # unexplained share of the best other normal (> RIVAL_DEG away) over this one's
    rival_normal: Array | None = None  # that other normal (restricted family; None when there is none)
    halves_normals: tuple[Array, Array] | None = None  # the two interleaved halves' normals


@dataclass
class SurfaceEstimate:
    """The surface model of one demonstration: the family kept and why, and both fits."""

    fit: SurfaceFit
    fits: dict[str, SurfaceFit]
    offset: float  # d̂ = median n̂·t_T over the samples fitted (the tool point's plane), m
    contrast: float  # √(cost at n̂ / median cost over directions): ≪ 1 when one normal explains the motion
    reason: str
    inlier: NDArray[np.bool_]  # (K,)
    notes: list[str] = field(default_factory=list)

    @property
    def normal(self) -> Array:
        return self.fit.normal

    @property
    def family(self) -> str:
        return self.fit.family


# --- the geometry of one fit, on R ---------------------------------------------------------


def row_weights(r: Array) -> Array:
    """1/‖Φ_A,r u‖ for the three task rows (m/s for the distance row, rad/s for the tilt rows),
    so that each row's residual is relative to its own motion."""
    norms = np.array([np.linalg.norm(r[:, 3 * i : 3 * i + 3]) for i in range(3)])
    return 1.0 / np.maximum(norms, 1e-300)


class RestrictedProblem:
    """The restricted family on R: row r of b is β_r e_r(n) + c_r, so row r's residual is
    A_r(n)u projected off span{e_r(n), 1}. The constant column is projected out once; what is
    left per row is y_r = G_r n and a_r = B_r n with G_r, B_r (w, 3): each evaluation is a
    few small matrix-vector products, batched over any leading axes of n."""

    def __init__(self, r: Array, weights: Array) -> None:
        c = r[:, _W_A + 9]
        self.c_norm = float(np.linalg.norm(c))
        self.c_hat = c / max(self.c_norm, 1e-300)
        blocks = np.stack([r[:, 3 * i : 3 * i + 3] for i in range(3)])  # (3, w, 3) A_r(n)u = G_r n
        regs = np.stack([r[:, _W_A + 3 * i : _W_A + 3 * i + 3] for i in range(3)])  # e_r(n) (as −Φ_b)
        self.g, self.b = blocks, regs
        self.gp = blocks - self.c_hat[None, :, None] * np.einsum("w,rwi->ri", self.c_hat, blocks)[:, None, :]
        self.bp = regs - self.c_hat[None, :, None] * np.einsum("w,rwi->ri", self.c_hat, regs)[:, None, :]
        self.weights = weights

    def _parts(self, n: Array) -> tuple[Array, Array, Array]:
        if n.ndim == 1:  # the hot path of the polish: plain matrix-vector products
            y, a = self.gp @ n, self.bp @ n
        else:
            y, a = np.moveaxis(self.gp @ n.T, -1, 0), np.moveaxis(self.bp @ n.T, -1, 0)
        beta = (a * y).sum(axis=-1) / np.maximum((a * a).sum(axis=-1), 1e-300)
        return y, a, beta

    def residual(self, n: Array) -> Array:
        """Weighted residuals at unit normals n (..., 3) -> (..., 3, w)."""
        y, a, beta = self._parts(n)
        return (y - beta[..., None] * a) * self.weights[:, None]

    def cost(self, n: Array) -> Array:
        return np.sum(self.residual(n) ** 2, axis=(-2, -1))

    def unexplained(self, n: Array) -> Array:
        """Σ_r FVU_r at normals n (..., 3) -> (...): each row's residual over its own variation
        (A_r(n)u with the constant projected out), 1 − R² of the row's P-controller fit.

        Free of the row weights and of how much the normal's rows move: a normal that turns
        the task rows into directions the demonstration hardly moves in (rotation about the
        surface normal, in-plane translation) has a small least-squares cost but explains
        little of its rows' motion. Task noise in u makes the true normal's cost the noise
        energy, which such a normal does not see; that is why the least-squares minimum can
        be ~90° off at 20 % protocol noise while the true basin is still a local minimum."""
        y, a, beta = self._parts(n)
        res = y - beta[..., None] * a
        total = (y * y).sum(axis=-1)
        # a row with no variation at all explains nothing and leaves nothing unexplained: 0,
        # as at the truth on noise-free data (1e-300: no division by zero)
        return np.sum((res * res).sum(axis=-1) / np.maximum(total, 1e-300), axis=-1)

    def coefficients(self, n: Array) -> Array:
        """(3, 2): b_r = coef_r · [e_r(n), 1] with e = [n·t_T, n·x_T, n·y_T]."""
        _, _, beta = self._parts(n)
        y = np.einsum("rwi,i->rw", self.g, n)
        a = np.einsum("rwi,i->rw", self.b, n)
        const = (y - beta[:, None] * a) @ self.c_hat / max(self.c_norm, 1e-300)
        return -np.stack([beta, const], axis=1)  # R holds −Φ_b


def family_contrast(r: Array, weights: Array, family: str, n: Array) -> float:
    """√(cost at n / median cost over the hemisphere): ≪ 1 when the normal n explains the
    motion far better than a typical direction; ≈ 1 for free motion. The restricted family's
    cost here is the unexplained share (:meth:`RestrictedProblem.unexplained`, as its fit
    chooses): its least-squares cost at the true normal is the task noise's energy, which at
    20 % protocol noise reaches 0.6 of a typical direction's (measured) and passed for free
    motion; free motion's unexplained share is that of every direction (contrast ≥ 0.996)."""
    grid = fibonacci_hemisphere()
    if family == "full":
        m = full_form(r, weights)
        at, over_grid = float(n @ m @ n), np.einsum("gi,ij,gj->g", grid, m, grid)
    else:
        problem = RestrictedProblem(r, weights)
        at, over_grid = float(problem.unexplained(n)), problem.unexplained(grid)
    return float(np.sqrt(max(at, 0.0) / max(float(np.median(over_grid)), 1e-300)))


def full_form(r: Array, weights: Array) -> Array:
    """The full family's residual as nᵀ M n: M (3, 3)."""
    q, _ = np.linalg.qr(r[:, _W_A:])
    m = np.zeros((3, 3))
    for i in range(3):
        g = r[:, 3 * i : 3 * i + 3]
        g = g - q @ (q.T @ g)
        m += weights[i] ** 2 * g.T @ g
    return m


def _canonical(n: Array) -> Array:
    n = n / np.linalg.norm(n)
    return n if n[np.argmax(np.abs(n))] > 0 else -n


def fibonacci_hemisphere(count: int = _GRID) -> Array:
    """``count`` nearly uniform unit vectors with z ≥ 0 (n and −n give the same A up to sign), (count, 3)."""
    i = np.arange(count) + 0.5
    z = 1.0 - i / count
    phi = np.pi * (1.0 + 5**0.5) * i
    rho = np.sqrt(1.0 - z**2)
    return np.stack([rho * np.cos(phi), rho * np.sin(phi), z], axis=1)


def _cross(a: Array, b: Array) -> Array:
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _tangent(n: Array) -> tuple[Array, Array]:
    """Two unit vectors spanning the plane orthogonal to the unit vector n."""
    e1 = _cross(n, np.eye(3)[int(np.argmin(np.abs(n)))])
    e1 /= np.sqrt(e1 @ e1)
    return e1, _cross(n, e1)


def _polish(problem: RestrictedProblem, n0: Array, iterations: int = 60) -> tuple[Array, float]:
    """Levenberg-Marquardt on the sphere from n0: each step in the tangent plane of the current
    n, the Jacobian by forward differences in one batched evaluation (a MINPACK call per
    start costs 30× more in Python overhead for this 2-parameter problem)."""
    n = np.asarray(n0, float) / np.linalg.norm(n0)
    res = problem.residual(n).ravel()
    cost, lam, h = float(res @ res), 1e-3, 1e-7
    for _ in range(iterations):
        e1, e2 = _tangent(n)
        probe = n + h * np.stack([e1, e2])
        jac = (problem.residual(probe / np.linalg.norm(probe, axis=1, keepdims=True)).reshape(2, -1) - res) / h
        grad, hess = jac @ res, jac @ jac.T
        while True:
            step = np.linalg.solve(hess + lam * np.diag(np.diag(hess) + 1e-300), -grad)
            trial = n + step[0] * e1 + step[1] * e2
            trial /= np.linalg.norm(trial)
            res_t = problem.residual(trial).ravel()
            cost_t = float(res_t @ res_t)
            if cost_t <= cost or lam > 1e12:
                break
            lam *= 10.0
        if cost_t > cost:
            break
        converged = np.linalg.norm(step) < 1e-14 or cost - cost_t <= 1e-15 * cost
        n, res, cost, lam = trial, res_t, cost_t, max(lam / 10.0, 1e-12)
        if converged:
            break
    return n, cost


def fit_full(r: Array, weights: Array) -> Array:
    """The full family's normal: the eigenvector of nᵀ M n's smallest eigenvalue."""
    _, vec = np.linalg.eigh(full_form(r, weights))
    return _canonical(vec[:, 0])


def fit_restricted(r: Array, weights: Array, starts: Sequence[Array], grid: int = 3,
                   rival: list[float] | None = None, rival_normal: list[Array] | None = None) -> Array:
    """The restricted family's normal from the given starts and the best ``grid`` points of a
    coarse grid on the hemisphere (0: the starts alone).

    Every start is polished by least squares (Levenberg-Marquardt); among the minima reached,
    the one whose rows' P-controllers explain most of their own motion is kept
    (:meth:`RestrictedProblem.unexplained`), not the one of least cost: under task noise the
    least-squares minimum can be a normal ~90° off that sees none of the noise (measured: the
    Fig. 3 protocol at 20 %, 100 trials × 11 training orientations, normals > 5° off 157 of
    1100 by least cost, 13 by this choice). The polish keeps least squares' precision.

    A start within ``SAME_DEG`` of a normal already reached is not polished again, and a grid
    point only when its cost is within ``_GRID_MARGIN`` of the least so far (another basin that
    could be deeper): on clear data one polish, on ambiguous data every basin. ``rival``, when
    given, receives the unexplained share of the best minimum more than ``RIVAL_DEG`` from the
    result over the result's (inf when there is none): near 1, the data do not tell two
    normals apart; ``rival_normal`` receives that minimum's normal (nothing when there is none).
    """
    problem = RestrictedProblem(r, weights)
    least = np.inf
    reached: list[Array] = []

    def polish(c: Array) -> None:
        nonlocal least
        c = c / np.linalg.norm(c)
        if any(angle_deg(c, m) < SAME_DEG for m in reached):
            return
        n, value = _polish(problem, c)
        reached.append(n)
        least = min(least, value)

    for s in starts:
        polish(np.asarray(s, float))
    if grid:
        points = fibonacci_hemisphere()
        cost = problem.cost(points)
        for i in np.argsort(cost)[:grid]:
            if not reached or cost[i] <= _GRID_MARGIN * least:
                polish(points[i])
    if not reached:  # the grid always polishes its best point: a bug if not
        raise RuntimeError("the surface fit polished no start point")
    share = [float(problem.unexplained(n)) for n in reached]
    i_best = int(np.argmin(share))
    best = reached[i_best]
    others = [(v, m) for m, v in zip(reached, share, strict=True) if angle_deg(m, best) > RIVAL_DEG]
    if rival is not None:
        rival.append(min(v for v, _ in others) / max(share[i_best], 1e-300) if others else np.inf)
    if rival_normal is not None and others:
        rival_normal.append(_canonical(min(others, key=lambda o: o[0])[1]))
    return _canonical(best)


#: another minimum further than this from the best counts as a rival normal, degrees
RIVAL_DEG = 10.0
#: starts closer than this to a normal already reached are not polished again, degrees
SAME_DEG = 2.0
#: a grid point is polished when its cost is at most this many times the best polished cost
_GRID_MARGIN = 3.0


def coefficients(r: Array, n: Array, family: str, weights: Array) -> Array:
    """The b parameters for normal n: b_r = coef_r · [e_r, 1] with e = [n·t_T, n·x_T, n·y_T]
    (restricted, (3, 2)) or b = coef · Φ_b (full, (3, w_b)); least squares in R."""
    if family == "restricted":
        return RestrictedProblem(r, weights).coefficients(n)
    y = _targets(r, n)
    return cast(Array, -np.linalg.lstsq(r[:, _W_A:], y.T, rcond=None)[0].T)  # R holds −Φ_b


def _targets(r: Array, n: Array) -> Array:
    """A(n) u of the three rows in R coordinates, (..., 3, w)."""
    return np.stack([np.einsum("wi,...i->...w", r[:, 3 * i : 3 * i + 3], n) for i in range(3)], axis=-2)


def structured_w(n: Array, coef: Array, family: str, w: int) -> Array:
    """W (3, w) with W H_k = A(x_k)u_k − b(x_k): rows [e_r ⊗ n, β_r] (β on the −Φ_b columns)."""
    out = np.zeros((3, w))
    for i in range(3):
        out[i, 3 * i : 3 * i + 3] = n
        if family == "restricted":
            out[i, _W_A + 3 * i : _W_A + 3 * i + 3] = coef[i, 0] * n
            out[i, _W_A + 9] = coef[i, 1]
        else:
            out[i, _W_A:] = coef[i]
    return out


def fit_family(r: Array, k: int, family: str, weights: Array, starts: Sequence[Array] = (), grid: int = 3) -> SurfaceFit:
    """One family's fit on R (of the ``k`` samples R was made of)."""
    rival: list[float] = []
    rival_n: list[Array] = []
    n = fit_full(r, weights) if family == "full" else fit_restricted(r, weights, starts, grid, rival, rival_n)
    coef = coefficients(r, n, family, weights)
    W = structured_w(n, coef, family, r.shape[1])
    resid = float(np.linalg.norm((W * weights[:, None]) @ r.T) / np.sqrt(3 * max(k, 1)))
    return SurfaceFit(family, n, coef, resid, W, rival=rival[0] if rival else None,
                      rival_normal=rival_n[0] if rival_n else None)


def angle_deg(a: Array, b: Array) -> float:
    """Angle between two normals, sign-invariant (n and −n are the same surface), degrees."""
    c = abs(float(np.dot(a, b)) / float(np.linalg.norm(a) * np.linalg.norm(b)))
    return float(np.degrees(np.arccos(min(1.0, c))))


def normal_from_w_a(W: Array) -> Array | None:
    """The normal a closed-form W̃ implies: rows of W̃_A are (α, β, γ) ⊗ n mixed; n is the
    top right singular vector of the rows reshaped to (3s, 3). None for rank 0."""
    if W.shape[0] == 0:
        return None
    blocks = W[:, :_W_A].reshape(-1, 3)
    return _canonical(np.linalg.svd(blocks)[2][0])
