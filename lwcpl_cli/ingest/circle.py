"""3-D circle fit of a tool path: plane by SVD, then the circle in that plane by geometric LS.

Notation: points p_i (K, 3) in metres; plane through the centroid c̄ with unit normal n
(the singular vector of least variance); in-plane coordinates (a_i, b_i) on orthonormal
e1, e2; the circle (centre c, radius R) minimises Σ (‖(a_i, b_i) − c‖ − R)² with
``scipy.optimize.least_squares`` started from the algebraic (Kåsa) fit, on at most
``MAX_LS_POINTS`` evenly spaced points; residuals, RMS and laps are summed over all points
in blocks (memory stays bounded on hour-long paths). The normal is oriented by the
right-hand rule of the motion, so ``laps`` is positive.

A path is refused (NotCircular) when it is too short, degenerate (on a line), not planar
(RMS distance to the plane above ``max_plane_rms`` · R), not circular (RMS radial residual
above ``max_radial_rms`` · R), or covers less than ``min_laps``.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import uniform_filter1d
from scipy.optimize import least_squares

from lwcpl_cli.demos import Circle
from lwcpl_cli.errors import UsageError
from lwcpl_cli.ingest.errors import NotCircular

F64 = NDArray[np.float64]
MAX_LS_POINTS = 20_000  # the geometric refinement uses at most this many points
BLOCK = 65_536  # rows per block when summing over a long path


def plane_from_points(points: F64) -> tuple[F64, F64, F64]:
    """(centroid (3,), unit normal (3,), singular values (3,)) of points (K, 3)."""
    centroid, axes, s = principal_axes(points)
    return centroid, axes[2], s


def principal_axes(points: F64) -> tuple[F64, F64, F64]:
    """(centroid (3,), principal axes as rows (3, 3), singular values (3,), descending).

    The SVD of the 3×3 scatter matrix of the centred points: the same axes as the thin
    SVD of the (K, 3) points without its K×3 factor (memory per sample matters on long
    logs); the squared conditioning is harmless for three well-scaled coordinates.
    """
    centroid = points.mean(axis=0)
    scatter = np.zeros((3, 3))
    for rel in _blocks(points, centroid):
        scatter += rel.T @ rel
    _, s2, vt = np.linalg.svd(scatter)
    return centroid, vt, np.sqrt(np.maximum(s2, 0.0))


def _blocks(points: F64, origin: F64, size: int = BLOCK) -> Iterator[F64]:
    """``points - origin`` in blocks of rows (bounded temporaries on long paths)."""
    for i in range(0, points.shape[0], size):
        yield points[i : i + size] - origin


def _kasa(a: F64, b: F64) -> tuple[float, float, float]:
    """Algebraic circle fit: solve a² + b² + D a + E b + F = 0 in least squares."""
    m = np.column_stack([a, b, np.ones_like(a)])
    d, e, f = np.linalg.lstsq(m, -(a * a + b * b), rcond=None)[0]
    ca, cb = -d / 2, -e / 2
    return float(ca), float(cb), float(np.sqrt(max(ca * ca + cb * cb - f, 0.0)))


def _geometric(a: F64, b: F64, start: tuple[float, float, float]) -> tuple[float, float, float]:
    def residual(x: F64) -> F64:
        return np.hypot(a - x[0], b - x[1]) - x[2]

    sol = least_squares(residual, np.asarray(start), method="lm", xtol=1e-12, ftol=1e-12)
    return float(sol.x[0]), float(sol.x[1]), float(abs(sol.x[2]))


def fit_circle(
    points: F64,
    *,
    max_plane_rms: float = 0.1,
    max_radial_rms: float = 0.2,
    min_laps: float = 0.5,
    min_points: int = 10,
    segment: NDArray[np.integer] | None = None,
) -> Circle:
    """Fit a circle to ``points`` (K, 3); raise NotCircular with the reason when it is not one.

    segment : (K,) index of the gap-free piece each point belongs to, or None (one piece);
    laps are summed within pieces, never across the jump between two of them.
    """
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise UsageError(f"expected points of shape (K, 3), got {p.shape}")
    if p.shape[0] < min_points or not np.isfinite(p).all():
        raise NotCircular(f"a circle needs at least {min_points} finite points, got {int(np.isfinite(p).all(axis=1).sum())}")
    centroid, axes, s = principal_axes(p)
    if s[1] <= 1e-6 * max(s[0], 1e-300):
        raise NotCircular("the path lies on a line (or a point): no circle to fit")
    e1, normal = axes[0], axes[2]
    e2 = np.cross(normal, e1)
    rel = p[:: max(1, p.shape[0] // MAX_LS_POINTS)] - centroid  # evenly spaced subset: as accurate, bounded memory
    a, b = rel @ e1, rel @ e2
    ca, cb, radius = _geometric(a, b, _kasa(a, b))
    return _checked(p, centroid, normal, e1, e2, (ca, cb, radius), (max_plane_rms, max_radial_rms, min_laps), segment)


def _checked(
    p: F64, centroid: F64, normal: F64, e1: F64, e2: F64, fit: tuple[float, float, float], limits: tuple[float, float, float],
    segment: NDArray[np.integer] | None = None,
) -> Circle:
    ca, cb, radius = fit
    max_plane_rms, max_radial_rms, min_laps = limits
    sum_h2 = sum_r2 = turn = 0.0
    last: float | None = None
    for i, rel in zip(range(0, p.shape[0], BLOCK), _blocks(p, centroid), strict=True):
        a, b, h = rel @ e1 - ca, rel @ e2 - cb, rel @ normal
        radial = np.hypot(a, b) - radius
        sum_h2, sum_r2 = sum_h2 + float(h @ h), sum_r2 + float(radial @ radial)
        angle = np.arctan2(b, a)
        step = np.diff(angle if last is None else np.concatenate([[last], angle]))
        wrapped = (step + np.pi) % (2 * np.pi) - np.pi  # wrapped steps: the unwrapped turn
        if segment is not None:  # no step across the jump between two pieces
            seg = segment[max(i - 1, 0) : i + rel.shape[0]]
            wrapped = wrapped[np.diff(seg) == 0]
        turn += float(np.sum(wrapped))
        last = float(angle[-1])
    k = p.shape[0]
    plane_rms, radial_rms = float(np.sqrt(sum_h2 / k)), float(np.sqrt(sum_r2 / k))
    if plane_rms > max_plane_rms * radius:
        raise NotCircular(
            f"the path is not planar: RMS distance to the best plane is {1e3 * plane_rms:.1f} mm, "
            f"{100 * plane_rms / radius:.0f} % of the radius {1e3 * radius:.1f} mm (limit {100 * max_plane_rms:.0f} %)"
        )
    if radial_rms > max_radial_rms * radius:
        raise NotCircular(
            f"the path is not circular: RMS radial residual {1e3 * radial_rms:.1f} mm is "
            f"{100 * radial_rms / radius:.0f} % of the radius {1e3 * radius:.1f} mm (limit {100 * max_radial_rms:.0f} %)"
        )
    if turn < 0:  # orient the normal by the motion (right-hand rule)
        normal, turn = -normal, -turn
    laps = turn / (2 * np.pi)
    if laps < min_laps:
        raise NotCircular(f"the path covers only {laps:.2f} laps of its circle (at least {min_laps:g} needed)")
    centre = centroid + ca * e1 + cb * e2
    rms = float(np.sqrt((sum_h2 + sum_r2) / k))
    return Circle(centre=centre, radius=radius, normal=normal, rms=rms, laps=laps)


def _lap_means(r: F64, lap: NDArray[np.int_]) -> F64:
    """Mean of ``r`` over the samples of each complete lap 0 … max(lap) − 1, shape (L,)."""
    count = int(lap.max())
    keep = (lap >= 0) & (lap < count)
    return np.bincount(lap[keep], weights=r[keep], minlength=count) / np.bincount(lap[keep], minlength=count)


def flatness(points: F64) -> float:
    """Smallest over middle singular value of the centred points: 0 on a plane, shape-free."""
    _, _, s = plane_from_points(np.asarray(points, dtype=np.float64))
    return float(s[2] / s[1]) if s[1] > 0 else 0.0


def drifting_lap_radii(points: F64, rate_hz: float, max_period_s: float = 5.0) -> tuple[F64, float]:
    """Radii of the laps of a circling path whose centre drifts, and the lap period in s.

    The lap period is the dominant period of the in-plane motion (FFT) below
    ``max_period_s`` (slower motion is the drift of the centre); the centre is the
    running mean over one period; laps are counted by the unwrapped angle about it.
    Returns (radii (L,), period_s).
    """
    p = np.asarray(points, dtype=np.float64)
    c, axes, _ = principal_axes(p)
    n, e1 = axes[2], axes[0]
    ab = np.column_stack([(p - c) @ e1, (p - c) @ np.cross(n, e1)])
    spec = np.abs(np.fft.rfft(ab - ab.mean(axis=0), axis=0)).sum(axis=1)
    freqs = np.fft.rfftfreq(p.shape[0], 1.0 / rate_hz)
    band = freqs > max(1.0 / max_period_s, 2.0 * rate_hz / p.shape[0])  # the drift is slower
    period = 1.0 / float(freqs[band][spec[band].argmax()])
    w = max(int(round(period * rate_hz)), 1)
    rel = ab - uniform_filter1d(ab, w, axis=0, mode="nearest")
    angle = np.unwrap(np.arctan2(rel[:, 1], rel[:, 0]))
    lap = np.floor(np.abs(angle - angle[0]) / (2 * np.pi)).astype(int)
    return _lap_means(np.linalg.norm(rel, axis=1), lap), period
