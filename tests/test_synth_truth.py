"""Ground truth of the synthetic generator: internal consistency and file round trip."""

from __future__ import annotations

import numpy as np
import pytest

from lwcpl_cli.artifacts.hdf5 import provenance
from lwcpl_cli.artifacts.truth import read_truth, write_truth
from lwcpl_cli.synth.truth import derive_truth
from lwcpl_cli.errors import ArtifactError, OutputExists, UsageError
from lwcpl_cli.kinematics import tool_states
from lwcpl_cli.robots import load_robot
from lwcpl_cli.synth.ground_truth_policy import PolicyParams, gamma
from lwcpl_cli.synth.protocol import ProtocolConfig, observe, protocol_dataset, simulate_protocol
from lwcpl_cli.synth.surface import task_error


@pytest.fixture(scope="module")
def robot():
    return load_robot("iiwa")


@pytest.fixture(scope="module")
def truth(robot):
    return simulate_protocol(robot, ProtocolConfig(orientations=4, configs=8, points=60), seed=5)


def _mv(m, v):
    return np.einsum("kij,kj->ki", m, v)


def test_truth_is_consistent(truth):
    for d in truth.demos.values():
        np.testing.assert_allclose(_mv(d.A, d.ts), d.b, atol=1e-12)
        np.testing.assert_allclose(_mv(d.A, d.ns), 0.0, atol=1e-12)
        np.testing.assert_allclose(d.N @ d.N, d.N, atol=1e-12)
        np.testing.assert_allclose(d.N, np.swapaxes(d.N, 1, 2), atol=1e-14)
        np.testing.assert_allclose(d.u, d.ts + d.ns, atol=1e-14)
        np.testing.assert_allclose(_mv(d.N, d.pi), d.ns, atol=1e-12)


def test_task_is_minus_kp_e(robot, truth):
    for d in truth.demos.values():
        e = task_error(tool_states(robot, d.q), d.surface_normal, d.surface_point)
        np.testing.assert_allclose(d.b, -5.0 * e, atol=1e-12)


def test_constraint_matrix_matches_finite_differences(robot, truth):
    d = next(iter(truth.demos.values()))
    q, h = d.q[10], 1e-6
    cols = []
    for j in range(q.size):
        dq = np.zeros_like(q)
        dq[j] = h
        plus = task_error(tool_states(robot, (q + dq)[None]), d.surface_normal, d.surface_point)[0]
        minus = task_error(tool_states(robot, (q - dq)[None]), d.surface_normal, d.surface_point)[0]
        cols.append((plus - minus) / (2 * h))
    np.testing.assert_allclose(np.stack(cols, axis=1), d.A[10], atol=1e-7)


def test_closed_form_recovers_true_projectors(robot, truth):
    """Cross-check against the core: its closed form gives our N from our u."""
    from lwcpl_cli.constraints import estimate_constraint

    for d in truth.demos.values():
        est = estimate_constraint(robot, d.q, d.u)
        assert est.rank == 3
        np.testing.assert_allclose(est.N, d.N, atol=1e-8)


def test_policy_is_not_linear_in_q(robot, truth):
    """γ bends (tanh, joint limits) and π is not a linear function of [q, c_ρ, 1]."""
    rng = np.random.default_rng(0)
    q1, q2 = (np.asarray(PolicyParams().home) + rng.uniform(-0.4, 0.4, size=(2, 7)))
    g = lambda q: gamma(q[None], robot.lower, robot.upper, PolicyParams())[0]  # noqa: E731
    assert np.linalg.norm(g((q1 + q2) / 2) - (g(q1) + g(q2)) / 2) > 1e-3
    d = next(iter(truth.demos.values()))
    x = np.concatenate([d.q, np.ones((d.n_samples, 1))], axis=1)
    coef, *_ = np.linalg.lstsq(x, d.pi, rcond=None)
    assert np.sum((d.pi - x @ coef) ** 2) / np.sum((d.pi - d.pi.mean(0)) ** 2) > 1e-3


def test_noise_is_added_to_both_parts_and_seeded(robot, truth):
    a = observe(truth, 0.1, seed=1)
    b = observe(truth, 0.1, seed=1)
    clean = observe(truth, 0.0, seed=1)
    d = next(iter(truth.demos))
    np.testing.assert_array_equal(a.demo(d).u, b.demo(d).u)
    np.testing.assert_array_equal(clean.demo(d).u, truth.demos[d].u)
    assert 0 < np.abs(a.demo(d).u - clean.demo(d).u).mean() < 0.5 * np.abs(clean.demo(d).u).mean()


def test_protocol_dataset_is_deterministic(robot):
    cfg = ProtocolConfig(orientations=2, configs=2, points=20)
    ds1, t1 = protocol_dataset(robot, cfg, seed=3)
    ds2, t2 = protocol_dataset(robot, cfg, seed=3)
    for d1, d2 in zip(ds1.demos, ds2.demos, strict=True):
        np.testing.assert_array_equal(d1.q, d2.q)
        np.testing.assert_array_equal(d1.u, d2.u)
    assert ds1.demos[0].circle is not None and ds1.demos[0].circle.radius == 0.05


def test_split_layout_needs_one_configuration_per_orientation():
    with pytest.raises(UsageError, match="at least one configuration per orientation"):
        ProtocolConfig(orientations=5, configs=3).assignment()


def test_truth_round_trip(tmp_path, robot, truth):
    path = tmp_path / "truth.h5"
    write_truth(path, truth, provenance=provenance(seed=5))
    stored = read_truth(path)
    # the reader returns only what the file stores; deriving the rest is an explicit step
    assert not hasattr(next(iter(stored.demos.values())), "N")
    back = derive_truth(stored, robot)
    assert derive_truth(stored).demos.keys() == back.demos.keys()  # robot loaded from the file
    assert list(back.demos) == list(truth.demos)
    for name, d in truth.demos.items():
        r = back.demos[name]
        for key in ("t", "q", "u", "pi", "ns", "ts", "N", "A", "b"):
            np.testing.assert_allclose(getattr(r, key), getattr(d, key), atol=1e-13, err_msg=key)
        np.testing.assert_allclose(r.surface_normal, d.surface_normal)
        assert r.circle_radius == d.circle_radius
    want = robot.describe()  # every key of the robot description, the URDF path too
    assert {k: np.asarray(v).tolist() for k, v in back.robot.items()} == want and want["urdf"]
    with pytest.raises(OutputExists, match="--force"):
        write_truth(path, truth)


def test_a_truth_file_without_the_urdf_path_still_reads(tmp_path, robot, truth):
    import h5py

    path = tmp_path / "truth.h5"
    write_truth(path, truth, provenance=provenance(seed=5))
    with h5py.File(path, "r+") as f:  # as lwcpl wrote truth files before it stored the URDF path
        del f.attrs["urdf"]
    back = read_truth(path)
    assert "urdf" not in back.robot and back.robot["urdf_sha256"] == robot.urdf_sha256


def test_truth_interpolates_in_time(truth):
    d = next(iter(truth.demos.values()))
    mid = 0.5 * (d.t[3] + d.t[4])
    at = d.at(np.array([d.t[3], mid]))
    np.testing.assert_allclose(at["pi"][0], d.pi[3])
    np.testing.assert_allclose(at["pi"][1], 0.5 * (d.pi[3] + d.pi[4]))
    ends = d.at(np.array([d.t[0] - 1.0, d.t[-1] + 1.0]))  # held beyond the ends, not extrapolated
    np.testing.assert_array_equal(ends["N"], d.N[[0, -1]])


def test_read_truth_refuses_other_artifacts(tmp_path):
    from lwcpl_cli.artifacts.dataset import write_dataset
    from lwcpl_cli.synth.protocol import ProtocolConfig

    robot = load_robot("iiwa")
    ds, _ = protocol_dataset(robot, ProtocolConfig(orientations=1, configs=1, points=25), seed=0)
    write_dataset(tmp_path / "d.h5", ds, provenance=provenance())
    with pytest.raises(ArtifactError, match="expected lwcpl.truth"):
        read_truth(tmp_path / "d.h5")
