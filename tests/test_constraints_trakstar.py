"""The closed form and its ground-truth-free checks on real human data: a Trakstar tracker on
a fingertip sliding circles on a plane and on a curved surface (../shared/real_data).

A point system: q is the fingertip position, Φ_A = I, and a plane is one constraint row
nᵀṗ = b. The plane normal from a PCA of the positions is the independent reference.
"""

from __future__ import annotations

import numpy as np
import pytest
from test_logs_helpers import TRAKSTAR

from lwcpl_cli import findings as fd
from lwcpl_cli.constraints import diagnose_rank, judge_stability, left_singular_vectors, split_half_disagreement
from lwcpl_cli.ingest.points import PointDemo, ingest_points
from lwcpl_cli.findings import has
from lwcpl_cli.regressors import h_transpose

pytestmark = pytest.mark.skipif(not TRAKSTAR.is_dir(), reason="../shared/real_data/trakstar not present")
FLAGS = (fd.HALVES_DISAGREE, fd.WEAK_ROW)


def load(name: str) -> PointDemo:
    data = np.loadtxt(TRAKSTAR / name, delimiter=",", skiprows=1)
    return ingest_points(data[:, 0].astype(np.int64), data[:, 1:4], rate_hz=50.0, name=name)


def point_constraint(d: PointDemo, phi_b: np.ndarray) -> tuple[np.ndarray, list[str], bool]:
    """The unit normal of the one-row closed-form constraint, the warnings, and whether the
    checks call it undetermined."""
    k = d.demo.q.shape[0]
    phi_a = np.ascontiguousarray(np.broadcast_to(np.eye(3), (k, 3, 3)))
    h = h_transpose(phi_a, d.demo.u, phi_b)
    sv, ut = left_singular_vectors(h)
    w = ut[-1:]
    diag = judge_stability(diagnose_rank(sv, 3, None, 1), split_half_disagreement(h, phi_a, 1),
                           float(np.linalg.svd(w[:, :3], compute_uv=False)[-1]))
    return w[0, :3] / max(np.linalg.norm(w[0, :3]), 1e-300), diag.warnings, diag.undetermined


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(min(1.0, abs(float(a @ b))))))


def test_plane_normal_is_recovered_from_the_fingertip_velocities() -> None:
    d = load("planer_circle.csv")
    n, warnings, undetermined = point_constraint(d, np.ones((d.demo.q.shape[0], 1)))  # nᵀṗ = const
    assert angle_deg(n, d.normal) < 6.0
    assert not undetermined and not has(warnings, *FLAGS)


def test_a_relation_among_the_positions_is_caught() -> None:
    # with Φ_b = [p; 1] the path's own plane, nᵀp = d, is a relation among the regressors
    # that no velocity has to satisfy; the closed form's smallest direction is that relation
    d = load("planer_circle.csv")
    k = d.demo.q.shape[0]
    n, warnings, undetermined = point_constraint(d, np.concatenate([d.demo.q, np.ones((k, 1))], axis=1))
    assert undetermined
    assert angle_deg(n, d.normal) > 30.0
    assert has(warnings, fd.WEAK_ROW) and has(warnings, fd.HALVES_DISAGREE)


def test_a_curved_surface_is_not_one_constant_constraint() -> None:
    d = load("curve_circle.csv")
    _, warnings, undetermined = point_constraint(d, np.ones((d.demo.q.shape[0], 1)))
    assert undetermined and has(warnings, fd.HALVES_DISAGREE)
