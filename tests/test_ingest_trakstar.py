"""Real human circles (Trakstar tracker on a fingertip, 50 Hz): flat and curved surfaces."""

from __future__ import annotations

import numpy as np
import pytest
from test_logs_helpers import TRAKSTAR

from lwcpl_cli.ingest.circle import fit_circle
from lwcpl_cli.ingest.errors import NotCircular
from lwcpl_cli.ingest.points import PointDemo, ingest_points

pytestmark = pytest.mark.skipif(not TRAKSTAR.is_dir(), reason="../shared/real_data/trakstar not present")


def load(name: str) -> PointDemo:
    data = np.loadtxt(TRAKSTAR / name, delimiter=",", skiprows=1)
    return ingest_points(data[:, 0].astype(np.int64), data[:, 1:4], rate_hz=50.0, name=name)


def test_planar_circles() -> None:
    d = load("planer_circle.csv")
    assert d.spikes > 10  # the tracker glitches (jumps of ~0.5 m) are removed
    assert d.crop.n_samples > 2500  # the whole minute is circling in contact
    assert d.planar and d.flatness < 0.22
    assert d.plane_rms < 0.025  # m, over a 0.3 m wide path
    assert len(d.lap_radii) > 30 and 1.0 < d.lap_period_s < 1.6
    cv = d.lap_radii.std() / d.lap_radii.mean()
    assert 0.04 < d.lap_radii.mean() < 0.07 and cv < 0.25  # the same circle lap after lap
    np.testing.assert_allclose(np.diff(d.demo.t), 0.02, atol=1e-9)


def test_curved_surface_is_recognised_as_not_planar() -> None:
    d = load("curve_circle.csv")
    assert not d.planar and d.flatness > 0.3
    with pytest.raises(NotCircular, match="not planar"):
        fit_circle(d.demo.q)
