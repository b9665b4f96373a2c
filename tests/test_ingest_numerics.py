"""Circle fit, crop and streaming resampler: seeded cases cross-checked against the truth."""

from __future__ import annotations

import numpy as np
import pytest

from lwcpl_cli.ingest.circle import drifting_lap_radii, fit_circle
from lwcpl_cli.ingest.crop import bridged_runs, crop_by_force, longest_run
from lwcpl_cli.ingest.errors import NoContact, NotCircular
from lwcpl_cli.ingest.resample import StreamResampler
from lwcpl_cli.logs.errors import TimeWentBackwards


def tilted_circle(k: int = 1500, laps: float = 3.0, noise: float = 2e-4, seed: int = 0, radius: float = 0.07):  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(seed)
    n = np.array([0.3, -0.2, 1.0]) / np.linalg.norm([0.3, -0.2, 1.0])
    e1 = np.cross(n, [1.0, 0, 0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    th = np.linspace(0, 2 * np.pi * laps, k)
    c = np.array([0.5, 0.1, 0.3])
    p = c + radius * (np.cos(th)[:, None] * e1 + np.sin(th)[:, None] * e2) + rng.normal(scale=noise, size=(k, 3))
    return p, c, n


def test_fit_circle_recovers_centre_radius_normal_laps() -> None:
    p, c, n = tilted_circle()
    circ = fit_circle(p)
    np.testing.assert_allclose(circ.centre, c, atol=1e-4)
    assert abs(circ.radius - 0.07) < 1e-4
    assert abs(abs(circ.normal @ n) - 1) < 1e-6
    assert abs(circ.laps - 3.0) < 0.01
    assert 2e-4 < circ.rms < 5e-4  # sqrt(3) · noise, roughly


def test_fit_circle_refuses_points_of_the_wrong_shape() -> None:
    from lwcpl_cli.errors import UsageError

    with pytest.raises(UsageError, match=r"shape \(K, 3\)"):
        fit_circle(np.zeros((20, 2)))


def test_normal_follows_the_motion() -> None:
    p, _, _ = tilted_circle(noise=0)
    assert fit_circle(p).normal @ fit_circle(p[::-1]).normal == pytest.approx(-1.0)


def test_partial_arc_is_fitted_when_enough() -> None:
    p, c, _ = tilted_circle(k=400, laps=0.6)
    np.testing.assert_allclose(fit_circle(p).centre, c, atol=1e-3)


@pytest.mark.parametrize(
    ("points", "match"),
    [
        (np.zeros((5, 3)), "at least 10"),
        (np.column_stack([np.linspace(0, 1, 50), np.zeros(50), np.zeros(50)]), "on a line"),
        (tilted_circle(laps=0.3)[0], "covers only 0.30 laps"),
    ],
)
def test_refusals_say_why(points: np.ndarray, match: str) -> None:
    with pytest.raises(NotCircular, match=match):
        fit_circle(points)


def test_non_planar_and_non_circular_paths_are_refused() -> None:
    th = np.linspace(0, 6 * np.pi, 600)
    saddle = np.column_stack([0.05 * np.cos(th), 0.05 * np.sin(th), 0.03 * np.cos(2 * th)])
    with pytest.raises(NotCircular, match="not planar"):
        fit_circle(saddle)
    ellipse = np.column_stack([0.05 * np.cos(th), 0.02 * np.sin(th), np.zeros_like(th)])
    with pytest.raises(NotCircular, match="not circular: RMS radial residual 10.4 mm"):
        fit_circle(ellipse)


def test_longest_run_bridges_short_gaps() -> None:
    m = np.array([0, 1, 1, 0, 1, 1, 1, 0, 0, 0, 1, 1, 1, 1, 1, 0], dtype=bool)
    assert longest_run(m, bridge=1) == (1, 7)
    assert longest_run(m, bridge=3) == (1, 15)
    assert longest_run(np.zeros(4, bool), 2) is None


def test_force_crop_and_its_refusal() -> None:
    fz = np.r_[np.zeros(100), np.full(300, 8.0), np.zeros(100)]
    crop = crop_by_force(fz, np.ones(500), 100.0)
    assert (crop.start, crop.stop, crop.method) == (100, 400, "force")
    with pytest.raises(NoContact, match="f_z > 0 when pressing"):
        crop_by_force(-fz, np.ones(500), 100.0)


def _signal(t_ns: np.ndarray) -> np.ndarray:
    s = t_ns / 1e9
    return np.column_stack([np.sin(s), np.cos(2 * s), s])


def _run(blocks: list[tuple[np.ndarray, np.ndarray, np.ndarray]], period: int = 10_000_000) -> tuple[np.ndarray, np.ndarray, StreamResampler]:
    rs = StreamResampler(3, period)
    for t, v, c in blocks:
        rs.push(t, v, c)
    out = rs.finish()
    return out.index, out.values, rs


def test_resampler_interpolates_onto_the_absolute_grid_independent_of_blocks() -> None:
    t = np.sort(np.random.default_rng(1).uniform(0, 20e9, 3000)).astype(np.int64) + 10**18
    v, c = _signal(t), np.ones((t.size, 3), bool)
    i1, v1, _ = _run([(t, v, c)])
    parts = np.array_split(np.arange(t.size), 37)
    i2, v2, _ = _run([(t[p], v[p], c[p]) for p in parts])
    np.testing.assert_array_equal(i1, i2)
    np.testing.assert_allclose(v1, v2, atol=1e-12)
    np.testing.assert_allclose(v1, _signal(i1 * 10_000_000), atol=2e-3)  # linear interpolation error over gaps up to ~50 ms
    assert np.all(np.diff(i1) == 1)


def test_resampler_merges_subsets_drops_and_counts() -> None:
    t = (np.arange(1000) * 10_000_000 + 10**18).astype(np.int64)
    v, c = _signal(t), np.ones((1000, 3), bool)
    c[::2, 2] = False  # column 2 only every other message
    v[100, 0] = np.nan
    tt, vv, cc = np.r_[t, t[:50]], np.r_[v, v[:50]], np.r_[c, c[:50]]  # 50 duplicates, arriving late
    order = np.argsort(tt, kind="stable")
    idx, out, rs = _run([(tt[order], vv[order], cc[order])])
    assert rs.counts.non_finite == 1 and rs.counts.duplicates == 50
    np.testing.assert_allclose(out, _signal(idx * 10_000_000), atol=1e-4)


def test_small_reordering_is_sorted_and_a_clock_jump_raises() -> None:
    t = (np.arange(500) * 10_000_000 + 10**18).astype(np.int64)
    swapped = t.copy()
    swapped[[10, 11]] = swapped[[11, 10]]
    _, _, rs = _run([(swapped, _signal(swapped), np.ones((500, 3), bool))])
    assert rs.counts.reordered == 1
    jump = t.copy()
    jump[300:] -= 2_000_000_000
    with pytest.raises(TimeWentBackwards, match="backwards by 1.990 s at sample 300"):
        _run([(jump, _signal(jump), np.ones((500, 3), bool))])


def test_resampler_makes_no_grid_point_inside_a_gap_in_any_block_split() -> None:
    from lwcpl_cli.ingest.resample import StreamResampler

    period = 10_000_000
    t = (np.r_[np.arange(0, 100), np.arange(150, 300)] * period + 3_000_000 + 10**18).astype(np.int64)  # 0.5 s without messages
    v, c = _signal(t), np.ones((t.size, 3), bool)
    for parts in (1, 7, 250):
        rs = StreamResampler(3, period, gap_ns=100_000_000)
        for p in np.array_split(np.arange(t.size), parts):
            rs.push(t[p], v[p], c[p])
        out = rs.finish()
        assert out.gaps == [(int(t[99]), int(t[100]))]
        g = out.index * period
        assert not np.any((g > t[99]) & (g < t[100]))  # nothing invented inside
        assert np.count_nonzero(np.diff(out.index) > 1) == 1 and out.index.size == 99 + 149  # every other grid point is kept
        np.testing.assert_allclose(out.values, _signal(g), atol=2e-4)
        assert rs.median_period_ns == pytest.approx(period, rel=1e-3)


def _naive_runs(mask: np.ndarray, bridge: int) -> list[tuple[int, int]]:
    """Independent: walk the samples, extending the open run over gaps of at most ``bridge``."""
    runs: list[list[int]] = []
    for i, on in enumerate(mask):
        if not on:
            continue
        if runs and i - runs[-1][1] <= bridge:
            runs[-1][1] = i + 1
        else:
            runs.append([i, i + 1])
    return [(a, b) for a, b in runs]


@pytest.mark.parametrize("seed", range(20))
def test_bridged_runs_match_a_sample_walk(seed: int) -> None:
    rng = np.random.default_rng(seed)
    mask = rng.random(int(rng.integers(1, 80))) < rng.uniform(0.2, 0.9)
    bridge = int(rng.integers(0, 5))
    runs = _naive_runs(mask, bridge)
    assert bridged_runs(mask, bridge) == runs
    assert longest_run(mask, bridge) == (max(runs, key=lambda r: r[1] - r[0]) if runs else None)


def test_drifting_lap_radii_follow_a_drifting_centre() -> None:
    rate, period = 100.0, 1.25
    t = np.arange(0, 40, 1 / rate)
    drift = np.column_stack([0.02 * t / 40, 0.01 * np.sin(2 * np.pi * t / 40), np.zeros_like(t)])
    a = 2 * np.pi * t / period
    p = drift + 0.06 * np.column_stack([np.cos(a), np.sin(a), np.zeros_like(a)])
    radii, got_period = drifting_lap_radii(p, rate)
    assert got_period == pytest.approx(period, rel=0.03)
    assert radii.size in (31, 32)  # 32 laps in 40 s; the last may end a sample short
    np.testing.assert_allclose(radii[1:-1], 0.06, atol=5e-4)  # the first and last laps see the running mean's edges
