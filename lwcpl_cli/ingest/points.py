"""Ingest for a point (Cartesian) system: q is the position itself and the Jacobian is I.

Same steps as for a robot, without kinematics: glitch removal (tracker spikes), the
streaming cleaner/resampler, Savitzky–Golay smoothing and u = ṗ, crop by tool speed and
distance to the fitted plane, then the shape of what is left: flatness (how planar), plane
residual, and per-lap radii of the circling motion.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from lwcpl_cli.demos import Demo
from lwcpl_cli.ingest.circle import drifting_lap_radii, flatness, plane_from_points
from lwcpl_cli.ingest.crop import Crop, crop_by_motion, speed, spikes
from lwcpl_cli.ingest.velocity import smooth
from lwcpl_cli.ingest.resample import CleanCounts, StreamResampler

F64 = NDArray[np.float64]
PLANAR_FLATNESS = 0.25  # s3/s2 above this is not a plane (trakstar: flat 0.19, curved 0.36)


@dataclass
class PointDemo:
    """A cleaned, cropped point demonstration and the shape of its path."""

    demo: Demo
    crop: Crop
    clean: CleanCounts
    spikes: int
    flatness: float
    plane_rms: float
    normal: F64
    lap_radii: F64
    lap_period_s: float

    @property
    def planar(self) -> bool:
        return self.flatness <= PLANAR_FLATNESS


def ingest_points(t_ns: NDArray[np.int64], points: F64, *, rate_hz: float = 50.0, smooth_s: float = 0.15, name: str = "points") -> PointDemo:
    """t_ns (K,) and positions (K, 3) in metres → PointDemo."""
    p = np.asarray(points, dtype=np.float64)
    bad = spikes(p, rate_hz)
    rs = StreamResampler(3, int(round(1e9 / rate_hz)), label="positions")
    rs.push(np.asarray(t_ns, dtype=np.int64)[~bad], p[~bad], np.ones((int((~bad).sum()), 3), dtype=bool))
    out = rs.finish()
    q, u = smooth(out.values, rate_hz, smooth_s, 3)
    if rs.first_ns is None:  # finish() raised already when no point was kept
        raise RuntimeError("the position resampler kept no sample")
    t = (out.index * int(round(1e9 / rate_hz)) - rs.first_ns) / 1e9
    crop = crop_by_motion(q, speed(q, rate_hz), rate_hz)
    sl = slice(crop.start, crop.stop)
    centroid, normal, s = plane_from_points(q[sl])
    radii, period = drifting_lap_radii(q[sl], rate_hz)
    demo = Demo(name=name, t=t[sl], q=q[sl], u=u[sl], rate_hz=rate_hz, crop_start=float(t[crop.start]), crop_end=float(t[crop.stop - 1]))
    return PointDemo(demo, crop, rs.counts, int(bad.sum()), flatness(q[sl]), float(s[2] / np.sqrt(crop.n_samples)), normal, radii, period)
