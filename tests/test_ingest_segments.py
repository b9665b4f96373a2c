"""`--split`: one long log with circles on two differently tilted planes → two demonstrations."""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path

import numpy as np
from test_logs_helpers import ik, iiwa
from typer.testing import CliRunner

from lwcpl_cli.cli.app import app
from lwcpl_cli.ingest.log_ingest import IngestOptions, ingest_logs
from lwcpl_cli.ingest.segment import contact_runs, split_segments
from lwcpl_cli.logs.model import JointLog
from lwcpl_cli.logs.writers import write_log

RATE = 100.0


def _circle(centre: np.ndarray, normal: np.ndarray, laps: float, lap_s: float = 4.0) -> np.ndarray:
    e1 = np.cross(normal, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(normal, e1)
    th = np.linspace(0, 2 * np.pi * laps, int(laps * lap_s * RATE), endpoint=False)
    return centre + 0.05 * (np.cos(th)[:, None] * e1 + np.sin(th)[:, None] * e2)


def _move(a: np.ndarray, b: np.ndarray, s: float) -> np.ndarray:
    x = 0.5 - 0.5 * np.cos(np.linspace(0, np.pi, int(s * RATE)))
    return a + np.outer(x, b - a)


@cache
def two_surfaces() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    na = np.array([0.0, 0.0, 1.0])
    nb = np.array([0.0, np.sin(np.deg2rad(25)), np.cos(np.deg2rad(25))])
    ca, cb = np.array([0.55, -0.1, 0.35]), np.array([0.55, 0.12, 0.38])
    a, b = _circle(ca, na, 1.5), _circle(cb, nb, 1.5)
    parts = [_move(a[0] + 0.04 * na, a[0], 1.0), a, _move(a[-1], a[-1] + 0.04 * na, 0.8),
             _move(a[-1] + 0.04 * na, b[0] + 0.04 * nb, 1.5), _move(b[0] + 0.04 * nb, b[0], 0.8), b,
             _move(b[-1], b[-1] + 0.04 * nb, 1.0)]
    contact = np.concatenate([np.full(len(p), i in (1, 5)) for i, p in enumerate(parts)])
    return ik(np.concatenate(parts)), contact, na, nb


def test_contact_runs() -> None:
    m = np.array([1, 1, 0, 1, 1, 1, 0, 0, 0, 1], dtype=bool)
    assert contact_runs(m, bridge=1, min_len=2) == [(0, 6)]
    assert contact_runs(m, bridge=0, min_len=2) == [(0, 2), (3, 6)]


def test_windowed_svd_splits_a_contact_run_where_the_plane_turns() -> None:
    th = np.linspace(0, 6 * np.pi, 1200)
    flat = np.column_stack([0.05 * np.cos(th[:600]), 0.05 * np.sin(th[:600]), np.zeros(600)])
    tilt = np.deg2rad(30)
    rot = np.array([[1, 0, 0], [0, np.cos(tilt), -np.sin(tilt)], [0, np.sin(tilt), np.cos(tilt)]])
    tilted = np.column_stack([0.05 * np.cos(th[600:]), 0.05 * np.sin(th[600:]), np.zeros(600)]) @ rot.T
    segs = split_segments(np.vstack([flat, tilted]), np.ones(1200, bool), np.ones(1200), 100.0, min_segment_s=2.0)
    assert len(segs) == 2
    assert segs[0].start < 50 and 450 < segs[0].stop <= 650 and 550 <= segs[1].start < 750 and segs[1].stop > 1150


def test_split_gives_one_demonstration_per_surface(tmp_path: Path) -> None:
    q, contact, na, nb = two_surfaces()
    k = q.shape[0]
    t = 1_700_000_000_000_000_000 + np.arange(k, dtype=np.int64) * 10_000_000
    w = np.zeros((k, 6))
    w[:, 2] = np.where(contact, 10.0, 0.0)
    log = JointLog(tuple(f"lbr_iiwa_joint_{i}" for i in range(1, 8)), t, q, wrench_t_ns=t, wrench=w)
    path = write_log(tmp_path / "two.mcap", log)
    ds, report = ingest_logs([path], iiwa(), IngestOptions(split=True))
    assert [d.name for d in ds.demos] == ["two_01", "two_02"]
    for d, n in zip(ds.demos, (na, nb), strict=True):
        assert d.circle is not None and abs(abs(d.circle.normal @ n) - 1) < 1e-4
        assert abs(d.circle.radius - 0.05) < 1e-4 and abs(d.circle.laps - 1.5) < 0.05
    assert report.demos[1].crop_start_s > report.demos[0].crop_end_s
    r = CliRunner().invoke(app, ["ingest", str(path), "-o", str(tmp_path / "ds.h5"), "--split", "--json"])
    assert r.exit_code == 0, r.output
    assert len(json.loads(r.stdout)["demos"]) == 2
