"""u = q̇ of one log: Savitzky–Golay smoothing and differentiation per gap-free piece, and the
choice between the log's own velocities and the derivative of its positions.

``auto`` takes the log's velocities when they agree with the derivative (‖u_log − q̇‖ / ‖q̇‖
≤ ``VELOCITY_AGREEMENT``: same unit and sign, no lag) and their estimated white noise after
smoothing is no higher than the derivative's. Agreement alone cannot tell which of two close
signals is the better one: a driver's noisy velocities beside clean encoders, or clean
velocities beside a sparse, noisy position stream. The noise of a signal x is estimated per
joint from its 4th differences within pieces, σ = 1.4826 · median|Δ⁴x| / √70 (blind to
smooth motion), times the gain ‖h‖ of the filter applied to it. Arrays: q, u, v (K, n) on the
resampling grid at ``rate`` Hz; ``pieces`` the (start, stop) rows of each gap-free piece.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.signal import savgol_coeffs, savgol_filter

from lwcpl_cli.errors import UsageError
from lwcpl_cli.ingest.crop import odd_window

F64 = NDArray[np.float64]
Pieces = list[tuple[int, int]]
VELOCITIES = ("auto", "positions", "log")
VELOCITY_AGREEMENT = 0.1  # log velocities are used when ‖u_log − q̇‖ / ‖q̇‖ is at most this


def smooth(q: F64, rate_hz: float, window_s: float, polyorder: int) -> tuple[F64, F64]:
    """Savitzky–Golay smoothed q and its derivative u = q̇, each (K, n); window in s."""
    wl = odd_window(window_s * rate_hz, q.shape[0])
    if wl <= polyorder:
        return q.copy(), np.gradient(q, 1.0 / rate_hz, axis=0)
    qs = savgol_filter(q, wl, polyorder, axis=0, mode="interp")
    u = savgol_filter(q, wl, polyorder, deriv=1, delta=1.0 / rate_hz, axis=0, mode="interp")
    return qs, u


@dataclass
class VelocityChoice:
    """Where u came from ("log" or "positions"), how well the two agreed, their noise, and why."""

    source: str = "positions"
    agreement: float | None = None
    noise: tuple[float, float] | None = None  # (log velocities, derivative of q), rad/s
    warnings: list[str] = field(default_factory=list)


def choose_velocity(
    mode: str, v: F64 | None, u_pos: F64, q: F64, pieces: Pieces, rate: float, window_s: float, polyorder: int, *, missing: str = "",
) -> tuple[F64, VelocityChoice]:
    """u and how it was chosen. v: the log's velocities at every sample, or None (``missing``
    says why); u_pos: the derivative of the positions q. Raises UsageError for ``log``
    without velocities."""
    if mode == "positions":
        return u_pos, VelocityChoice()
    if v is None:
        if mode == "log":
            raise UsageError(f"--velocity log: {missing or 'the log has no velocities'}; use --velocity positions")
        return u_pos, VelocityChoice(warnings=[f"{missing}: velocities differentiated from the positions"] if missing else [])
    u_log = np.empty_like(u_pos)
    for a, b in pieces:  # smoothed like q, never across a gap
        u_log[a:b] = smooth(v[a:b], rate, window_s, polyorder)[0]
    scale = float(np.linalg.norm(u_pos))
    agreement = float(np.linalg.norm(u_log - u_pos) / scale) if scale > 0 else math.inf
    choice = VelocityChoice("positions", agreement, velocity_noise(v, q, pieces, rate, window_s, polyorder))
    differ = f"the log's velocities differ from the derivative of the positions by {100 * agreement:.1f} % (RMS"
    if mode == "log":
        choice.source = "log"
        if agreement > VELOCITY_AGREEMENT:
            choice.warnings.append(f"--velocity log: {differ}): used as asked")
        return u_log, choice
    if choice.noise is None:  # set above whenever the log has velocities
        raise RuntimeError("choose_velocity compared no noise levels")
    if agreement <= VELOCITY_AGREEMENT and choice.noise[0] <= choice.noise[1]:
        choice.source = "log"
        return u_log, choice
    if agreement > VELOCITY_AGREEMENT:
        choice.warnings.append(
            f"{differ}, more than {100 * VELOCITY_AGREEMENT:g} %): differentiated the positions instead (--velocity log to use them anyway)"
        )
    return u_pos, choice


def velocity_noise(v: F64, q: F64, pieces: Pieces, rate: float, window_s: float, polyorder: int) -> tuple[float, float]:
    """Estimated white-noise RMS (rad/s, summed over joints) of the smoothed log velocities and
    of the Savitzky–Golay derivative of the positions."""
    wl = odd_window(window_s * rate, min(b - a for a, b in pieces))
    if wl <= polyorder:
        gain_v, gain_d = 1.0, float(np.sqrt(2.0)) * rate / 2.0  # no smoothing; central difference
    else:
        gain_v = float(np.linalg.norm(savgol_coeffs(wl, polyorder)))
        gain_d = float(np.linalg.norm(savgol_coeffs(wl, polyorder, deriv=1, delta=1.0 / rate)))
    return gain_v * noise_rms(v, pieces), gain_d * noise_rms(q, pieces)


def noise_rms(x: F64, pieces: Pieces, most: int = 200_000) -> float:
    """White-noise σ of x summed over columns (root of the sum of squares), from 4th differences."""
    d = np.concatenate([np.diff(x[a : min(b, a + most)], 4, axis=0) for a, b in pieces if b - a > 4])
    sigma = 1.4826 * np.median(np.abs(d), axis=0) / np.sqrt(70.0)
    return float(np.sqrt(np.sum(sigma**2)))
