"""Split one long log into constant-constraint segments (windowed SVD of the tool path).

In contact (f_z above the threshold when there is a wrench, else moving), the tool path is
cut into windows of ``window_s`` (hop half a window); each window's plane is the SVD of its
centred points (normal n_w, offset d_w = n_w · centroid). Consecutive windows belong to the
same constraint while their normals differ by less than ``max_angle_deg`` and their offsets
by less than ``max_offset`` m; every run of such windows at least ``min_segment_s`` long
is one segment (one demonstration).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from lwcpl_cli.ingest.circle import plane_from_points
from lwcpl_cli.ingest.crop import Crop, bridged_runs, trim_slow

F64 = NDArray[np.float64]


def contact_runs(mask: NDArray[np.bool_], bridge: int, min_len: int) -> list[tuple[int, int]]:
    """All True runs (after bridging gaps up to ``bridge``) of at least ``min_len`` samples."""
    return [(s, e) for s, e in bridged_runs(mask, bridge) if e - s >= min_len]


def window_planes(points: F64, window: int) -> tuple[NDArray[np.intp], F64, F64]:
    """Window starts (W,), unit normals (W, 3) (sign-aligned to the first), offsets (W,)."""
    hop = max(window // 2, 1)
    starts = np.arange(0, max(points.shape[0] - window, 0) + 1, hop)
    normals = np.empty((starts.size, 3))
    offsets = np.empty(starts.size)
    for i, s in enumerate(starts):  # windows, not samples
        c, n, _ = plane_from_points(points[s : s + window])
        n = n if i == 0 or n @ normals[i - 1] >= 0 else -n
        normals[i], offsets[i] = n, n @ c
    return starts, normals, offsets


def split_segments(
    points: F64, contact: NDArray[np.bool_], spd: F64, rate_hz: float, *,
    window_s: float = 2.0, max_angle_deg: float = 10.0, max_offset: float = 0.01, min_segment_s: float = 3.0, bridge_s: float = 0.2,
) -> list[Crop]:
    """Constant-constraint segments of the in-contact part, in time order."""
    window, min_len = max(int(window_s * rate_hz), 3), int(min_segment_s * rate_hz)
    crops = []
    for a, b in contact_runs(contact, int(bridge_s * rate_hz), min_len):
        for s, e in _split_run(points[a:b], window, np.cos(np.deg2rad(max_angle_deg)), max_offset):
            if e - s >= min_len:
                start, stop = trim_slow(a + s, a + e, spd, 0.2)
                crops.append(Crop(start, stop, "segment"))
    return crops


def _split_run(points: F64, window: int, min_cos: float, max_offset: float) -> list[tuple[int, int]]:
    """Sample ranges of maximal runs of windows whose planes agree (overlaps cut in half)."""
    if points.shape[0] < 2 * window:
        return [(0, points.shape[0])]
    starts, normals, offsets = window_planes(points, window)
    same = (np.sum(normals[1:] * normals[:-1], axis=1) >= min_cos) & (np.abs(np.diff(offsets)) < max_offset)
    breaks = np.flatnonzero(~same) + 1  # first window of each new run
    firsts = np.concatenate([[0], breaks])
    lasts = np.concatenate([breaks - 1, [starts.size - 1]])
    ranges = [[int(starts[a]), int(starts[b]) + window] for a, b in zip(firsts, lasts, strict=True)]
    ranges[-1][1] = points.shape[0]
    for left, right in zip(ranges[:-1], ranges[1:], strict=False):
        if left[1] > right[0]:  # neighbouring runs share half a window: split it
            left[1] = right[0] = (left[1] + right[0]) // 2
    return [(a, b) for a, b in ranges if b > a]
