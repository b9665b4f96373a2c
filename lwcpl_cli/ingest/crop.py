"""Crop a demonstration to its in-contact moving part.

With a wrench: in contact while the normal force f_z (tool pressing on the surface, f_z > 0)
exceeds a threshold (default a quarter of its 95th percentile, at least ``min_force`` N).
Without: moving (tool speed above a fraction of its typical speed) and near the plane fitted
robustly to the moving samples (within 3 robust σ of it, at least ``min_plane_tol`` m).
Either way short interruptions are bridged (``bridge_s``) and the slow ends of a run are
trimmed. :func:`crop_by_force` / :func:`crop_by_motion` keep the longest run;
:func:`contact_crops` keeps every run of a stream cut into gap-free segments (bridging never
crosses a segment boundary). Points p are (K, 3) tool positions in metres, sampled
uniformly within a segment.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import median_filter
from scipy.signal import savgol_filter

from lwcpl_cli.ingest.circle import plane_from_points
from lwcpl_cli.ingest.errors import NoContact

F64 = NDArray[np.float64]
BoolA = NDArray[np.bool_]


@dataclass
class Crop:
    """Samples ``start:stop`` kept; how they were chosen."""

    start: int
    stop: int
    method: str  # "force", "motion" or "none"
    threshold: float = 0.0  # N for force, m/s for motion
    plane_tol: float = 0.0  # m, motion only

    @property
    def n_samples(self) -> int:
        return self.stop - self.start


def speed(points: F64, rate_hz: float, window_s: float = 0.15) -> F64:
    """Tool speed ‖ṗ‖ (K,) in m/s by a Savitzky–Golay derivative."""
    wl = odd_window(window_s * rate_hz, points.shape[0])
    if wl < 5:
        return np.linalg.norm(np.gradient(points, 1.0 / rate_hz, axis=0), axis=1)
    return np.linalg.norm(savgol_filter(points, wl, 3, deriv=1, delta=1.0 / rate_hz, axis=0), axis=1)


def odd_window(samples: float, n: int) -> int:
    """An odd window length near ``samples``, at most ``n`` (odd)."""
    wl = max(int(round(samples)) | 1, 1)
    return min(wl, n if n % 2 else n - 1)


def spikes(points: F64, rate_hz: float, window_s: float = 1.0, k: float = 8.0, floor: float = 0.01) -> BoolA:
    """Glitches: samples farther than max(k · robust σ, floor) m from a running median, (K,)."""
    size = odd_window(window_s * rate_hz, points.shape[0])
    dev = np.linalg.norm(points - median_filter(points, size=(size, 1), mode="nearest"), axis=1)
    sigma = 1.4826 * np.median(dev)
    return np.asarray(dev > max(k * sigma, floor))


def bridged_runs(mask: BoolA, bridge: int) -> list[tuple[int, int]]:
    """(start, stop) of every True run of ``mask``, in order, after bridging False gaps of at
    most ``bridge`` samples."""
    edges = np.flatnonzero(np.diff(np.concatenate([[False], mask, [False]]).astype(np.int8)))
    starts, stops = edges[0::2], edges[1::2]
    if starts.size == 0:
        return []
    split = starts[1:] - stops[:-1] > bridge  # a gap too long to bridge ends a run
    firsts = starts[np.concatenate([[True], split])]
    lasts = stops[np.concatenate([split, [True]])]
    return list(zip(firsts.tolist(), lasts.tolist(), strict=True))


def longest_run(mask: BoolA, bridge: int) -> tuple[int, int] | None:
    """(start, stop) of the longest bridged True run (the first of equals); None when all False."""
    runs = bridged_runs(mask, bridge)
    return max(runs, key=lambda r: r[1] - r[0]) if runs else None


def trim_slow(start: int, stop: int, spd: F64, fraction: float) -> tuple[int, int]:
    """``start:stop`` without its slow ends: samples slower than ``fraction`` of the median speed."""
    inside = spd[start:stop]
    fast = np.flatnonzero(inside > fraction * np.median(inside))
    if fast.size == 0:
        return start, stop
    return start + int(fast[0]), start + int(fast[-1]) + 1


def force_contact(fz: F64, *, threshold: float | None = None, min_force: float = 0.5) -> tuple[BoolA, float]:
    """In-contact mask (f_z above the threshold) and the threshold, N (auto when None)."""
    fz = np.asarray(fz, dtype=np.float64)
    thr = threshold if threshold is not None else max(min_force, 0.25 * float(np.percentile(fz, 95)))
    mask = fz > thr
    if mask.sum() < 3:
        raise NoContact(
            f"no contact: the normal force f_z never exceeds {thr:.2f} N (max {fz.max():.2f} N); "
            "check the wrench topic (f_z > 0 when pressing, in tool axes), set --contact-force, or keep every sample with --no-crop"
        )
    return mask, thr


def motion_contact(points: F64, spd: F64, *, moving: float = 0.25, min_plane_tol: float = 0.002) -> tuple[BoolA, float, float]:
    """Mask of samples that move and stay near the plane fitted to them; speed threshold m/s, plane tolerance m."""
    typical = float(np.percentile(spd, 75))
    if typical <= 0:
        raise NoContact("no motion: the tool never moves; keep every sample with --no-crop")
    vthr = moving * typical
    mask = spd > vthr
    tol = min_plane_tol
    for _ in range(3):  # refit the plane on the samples it keeps
        if mask.sum() < 3:
            break
        c, n, _ = plane_from_points(points[mask])
        h = (points - c) @ n
        tol = max(3.0 * 1.4826 * float(np.median(np.abs(h[mask]))), min_plane_tol)
        mask = (spd > vthr) & (np.abs(h) < tol)
    if mask.sum() < 3:
        raise NoContact("no in-contact motion found: the tool never moves near a common plane; keep every sample with --no-crop")
    return mask, vthr, tol


def crop_by_force(fz: F64, spd: F64, rate_hz: float, *, threshold: float | None = None, min_force: float = 0.5, bridge_s: float = 0.2) -> Crop:
    """Crop to the longest run with f_z above ``threshold`` N (auto when None)."""
    mask, thr = force_contact(fz, threshold=threshold, min_force=min_force)
    run = longest_run(mask, int(bridge_s * rate_hz))
    if run is None:  # force_contact raises when nothing is in contact
        raise NoContact("no sample has a contact force above the threshold")
    start, stop = trim_slow(*run, spd, 0.2)
    return Crop(start, stop, "force", thr)


def crop_by_motion(points: F64, spd: F64, rate_hz: float, *, moving: float = 0.25, min_plane_tol: float = 0.002, bridge_s: float = 0.5) -> Crop:
    """Crop to the longest run that moves and stays near the fitted plane."""
    mask, vthr, tol = motion_contact(points, spd, moving=moving, min_plane_tol=min_plane_tol)
    run = longest_run(mask, int(bridge_s * rate_hz))
    if run is None:
        raise NoContact("no part of the path moves near its fitted plane")
    start, stop = trim_slow(*run, spd, 0.2)
    return Crop(start, stop, "motion", vthr, tol)


def contact_crops(
    mask: BoolA, spd: F64, bounds: list[tuple[int, int]], bridge: int, min_len: int, template: Crop,
) -> list[Crop]:
    """Every bridged True run of ``mask`` inside each segment ``bounds[i] = (a, b)``, slow ends
    trimmed, at least ``min_len`` samples after trimming; in time order, ``template``'s method."""
    out = []
    for a, b in bounds:  # segments, not samples
        for s, e in bridged_runs(mask[a:b], bridge):
            start, stop = trim_slow(a + s, a + e, spd, 0.2)
            if stop - start >= min_len:
                out.append(Crop(start, stop, template.method, template.threshold, template.plane_tol))
    return out
