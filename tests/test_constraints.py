import numpy as np
import pytest

from lwcpl_cli import findings as fd
from lwcpl_cli.constraints import estimate_constraint, null_space_projectors, split_with, task_matrix, task_vector
from lwcpl_cli.errors import EstimationError, UsageError
from lwcpl_cli.findings import codes, has
from lwcpl_cli.kinematics import tool_states
from lwcpl_cli.regressors import constraint_regressors


@pytest.fixture(scope="module")
def demo(truth_demos):
    return truth_demos[0]


def test_closed_form_recovers_true_null_space(robot, truth_demos):
    for d in truth_demos:
        est = estimate_constraint(robot, d.q, d.u)
        assert est.rank == 3 and est.diagnosis.s_auto == 3
        assert est.warnings == []
        assert np.abs(est.N - d.N).max() < 1e-9
        assert np.abs(est.ns_u - d.ns).max() < 1e-9
        assert np.abs(est.ts_u - d.ts).max() < 1e-9


def test_projector_is_symmetric_idempotent_and_splits_u(robot, demo):
    est = estimate_constraint(robot, demo.q, demo.u)
    n = est.N
    np.testing.assert_allclose(n, np.swapaxes(n, 1, 2), atol=1e-12)
    np.testing.assert_allclose(n @ n, n, atol=1e-12)
    np.testing.assert_allclose(est.ns_u + est.ts_u, demo.u, atol=1e-14)
    # ts ⊥ ns and Ã ns = 0 at every sample
    assert np.abs(np.einsum("ki,ki->k", est.ns_u, est.ts_u)).max() < 1e-12
    assert np.abs(np.einsum("ksn,kn->ks", est.A, est.ns_u)).max() < 1e-12


def test_estimated_task_matches_truth_up_to_mixing(robot, demo):
    est = estimate_constraint(robot, demo.q, demo.u)
    # Ã u = b̃ holds for the data (W̃ H = 0), and Ã spans the rows of the true A
    np.testing.assert_allclose(np.einsum("ksn,kn->ks", est.A, demo.u), est.b, atol=1e-12)
    mix, *_ = np.linalg.lstsq(est.A.reshape(-1, 7)[:3].T, demo.A[0].T, rcond=None)
    assert np.linalg.matrix_rank(mix) == 3


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_projector_invariant_to_mixing_and_scaling_of_w(robot, demo, seed):
    est = estimate_constraint(robot, demo.q, demo.u)
    phi_a, phi_b = constraint_regressors(tool_states(robot, demo.q), demo.q)
    mix = np.random.default_rng(seed).normal(size=(3, 3)) * np.array([1e-3, 1.0, 1e3])
    assert abs(np.linalg.det(mix)) > 1e-6
    mixed = split_with(mix @ est.W, phi_a, phi_b, demo.u, est.diagnosis)
    np.testing.assert_allclose(mixed.N, est.N, atol=1e-9)


def test_gram_method_agrees_less_accurately(robot, demo):
    est = estimate_constraint(robot, demo.q, demo.u, method="gram")
    assert np.abs(est.N - demo.N).max() < 1e-5
    with pytest.raises(UsageError, match="unknown SVD method 'qr'; expected one of svd, gram"):
        estimate_constraint(robot, demo.q, demo.u, method="qr")


def test_quadratic_phi_b_still_recovers_n(robot, demo):
    est = estimate_constraint(robot, demo.q, demo.u, phi_b="flat+quadratic", rank=3)
    assert len(est.singular_values) == 19 + 28
    assert np.abs(est.N - demo.N).max() < 1e-6


def test_data_not_rich_enough_is_diagnosed(robot, demo):
    # only the converged end of each trajectory: e ≈ 0, so b ≈ 0 and Φ_b obeys extra relations
    k = demo.q.shape[0] // 3
    tail = np.concatenate([np.arange(i * k + 120, (i + 1) * k) for i in range(3)])
    est = estimate_constraint(robot, demo.q[tail], demo.u[tail])
    assert est.diagnosis.s_auto > 3
    assert any("not rich enough" in w for w in est.warnings)


def test_wrong_regressors_are_diagnosed(robot, demo):
    # a sphere-like task the flat regressors cannot express: scale u by a state-dependent factor
    u = demo.u * (1.0 + 0.5 * np.sin(3 * demo.q[:, :1]))
    est = estimate_constraint(robot, demo.q, u, rank=3)
    assert est.warnings, "expected a warning about the spectrum"
    assert np.abs(est.N - demo.N).max() > 1e-3


def test_projectors_of_singular_a_stay_bounded():
    a = np.zeros((2, 3, 7))
    a[1, 0, 0] = 1.0
    n = null_space_projectors(a)
    np.testing.assert_allclose(n[0], np.eye(7))
    assert abs(n[1, 0, 0]) < 1e-9 and np.isfinite(n).all()
    np.testing.assert_allclose(n[1, 1:, 1:], np.eye(6))


def test_too_few_samples(robot, demo):
    with pytest.raises(EstimationError, match="demonstration: 10 samples, fewer than the 19 regressors"):
        estimate_constraint(robot, demo.q[:10], demo.u[:10])


def test_all_zero_actions(robot, demo):
    with pytest.raises(EstimationError, match="every action u is zero; the robot did not move"):
        estimate_constraint(robot, demo.q, np.zeros_like(demo.u))


def test_nans(robot, demo):
    u = demo.u.copy()
    u[5, 2] = np.nan
    with pytest.raises(EstimationError, match="1 samples hold NaN or infinite values"):
        estimate_constraint(robot, demo.q, u)


def test_rank_out_of_range(robot, demo):
    # the library names its parameter; the CLI shows it as the flag (cli.common.cli_message)
    with pytest.raises(UsageError, match="^rank must be between 1 and 6") as exc:
        estimate_constraint(robot, demo.q, demo.u, rank=7)
    assert exc.value.params == ("rank",)


@pytest.mark.parametrize("trim", [-0.1, 0.5, float("nan")])
def test_trim_is_checked_by_the_library(robot, demo, trim):
    with pytest.raises(UsageError, match=r"^trim must be in \[0, 0.5\)") as exc:
        estimate_constraint(robot, demo.q, demo.u, trim=trim)
    assert exc.value.params == ("trim",)


def test_task_outliers_are_trimmed(robot, demo):
    # a lift-off: the last 8 samples follow another task (pulled off the surface at 5 cm/s)
    u = demo.u.copy()
    lift = np.arange(len(u) - 8, len(u))
    st = tool_states(robot, demo.q[lift])
    u[lift] += np.einsum("kin,ki->kn", np.linalg.pinv(st.jacobian[:, :3, :]).transpose(0, 2, 1), np.tile(0.05 * demo.normal, (8, 1)))
    plain = estimate_constraint(robot, demo.q, u, trim=0.0)
    robust = estimate_constraint(robot, demo.q, u)
    assert np.abs(plain.N - demo.N).max() > 1e-3
    assert set(np.flatnonzero(~robust.inlier)) == set(lift)
    assert np.abs(robust.N - demo.N).max() < 1e-9


def test_clean_data_trims_nothing(robot, truth_demos):
    assert all(estimate_constraint(robot, d.q, d.u).trimmed == 0 for d in truth_demos)


def test_halves_agree_and_every_row_involves_the_actions_on_clean_data(robot, truth_demos):
    for d in truth_demos:
        diag = estimate_constraint(robot, d.q, d.u).diagnosis
        assert diag.halves_dN is not None and diag.halves_dN < 1e-8
        assert diag.w_a_min is not None and diag.w_a_min > 0.1  # 1/√(1 + Kp²) = 0.196 for the flat task


def test_task_noise_that_breaks_n_is_flagged_without_ground_truth(robot):
    # the benchmark protocol's data under 2 % task-space noise: the closed form loses Ñ
    # (benchmarks/results/README.md); the estimate must say so from the data alone
    from lwcpl_cli.synth.protocol import ProtocolConfig, observe, simulate_protocol

    truth = simulate_protocol(robot, ProtocolConfig(orientations=4, configs=8), seed=5)
    ds = observe(truth, 0.02, seed=5, noise_parts="task")
    for name, t in truth.demos.items():
        d = ds.demo(name)
        est = estimate_constraint(robot, d.q, d.u)
        assert np.abs(est.N - t.N).max() > 0.1, name  # genuinely broken
        assert est.diagnosis.undetermined, name
        assert has(est.warnings, fd.HALVES_DISAGREE, fd.WEAK_ROW), name


def test_a_weak_gap_with_agreeing_halves_is_a_note_not_a_warning():
    from lwcpl_cli.constraints import RankDiagnosis, diagnose_rank, judge_stability

    sv = np.array([10.0, 5.0, 3.0, 2.0, 1.0, 0.5, 0.2, 0.1])  # no ratio ≥ 10 anywhere
    diag = diagnose_rank(sv, 7, 3, None)
    assert codes(diag.warnings) == [fd.NO_CLEAR_GAP, fd.TASK_RANK]
    calm = judge_stability(diag, 0.004, 0.19)
    assert calm.warnings == [] and calm.halves_dN == 0.004
    assert codes(calm.notes) == [fd.HALVES_AGREE]
    assert calm.notes == [f"no clear gap in the singular values of H (largest ratio {diag.gap_ratio:.3g} at s = "
                          f"{diag.s_auto}), but two interleaved halves of the demonstration agree on Ñ to 0.004; s = 3"]
    loud = judge_stability(diag, 0.6, 0.19)  # one line that says both
    assert loud.notes == [] and codes(loud.warnings) == [fd.HALVES_DISAGREE]
    assert (f"no clear gap in the singular values of H (largest ratio {diag.gap_ratio:.3g} at s = {diag.s_auto}; s = 3 "
            "used) and two interleaved halves of the demonstration give null-space projectors that differ by up to 0.6"
            ) in loud.warnings[0]
    weak = judge_stability(RankDiagnosis(sv, 3, 100.0, 3), 0.0, 0.005)
    assert codes(weak.warnings) == [fd.WEAK_ROW]
    assert judge_stability(RankDiagnosis(sv, 3, 100.0, 3), None, 0.19).warnings == []


def test_touch_down_that_hides_a_constraint_row_is_trimmed(robot):
    # human-mode contact samples from the very first one: the touch-down breaks one row of
    # the flat task, the spectrum shows s = 2 with a clear gap, and a fit at s = 2 has no
    # outliers to trim; trimmed at the task's s = 3 the structure comes back
    from lwcpl_cli.synth.human import HumanConfig, simulate_human

    d = simulate_human(robot, HumanConfig(orientations=1), 0)[0].truth
    idx = np.flatnonzero(d.in_contact)
    keep = slice(idx[0], idx[-1])
    untrimmed = estimate_constraint(robot, d.q[keep], d.u[keep], trim=0.0)
    assert untrimmed.diagnosis.s_auto == 2 and np.abs(untrimmed.N - d.N[keep]).max() > 0.1
    est = estimate_constraint(robot, d.q[keep], d.u[keep])
    assert est.rank == 3 and 1 <= est.trimmed <= 5
    assert np.abs(est.N - d.N[keep]).max() < 1e-9
    assert est.warnings == []


def test_too_few_samples_to_split_skip_the_halves_check(robot, demo):
    k = 3 * 19  # enough for the closed form (≥ w), too few for two halves of ≥ 2w
    est = estimate_constraint(robot, demo.q[:k], demo.u[:k], trim=0.0)
    assert est.diagnosis.halves_dN is None and est.diagnosis.w_a_min == pytest.approx(0.196, abs=0.05)
    assert not est.diagnosis.undetermined and np.abs(est.N - demo.N[:k]).max() < 1e-6


def test_task_from_the_rows_of_a_known_plane_is_its_task(robot):
    """W̃ of the plane n·t = n·p (and tool z along n): W̃_A = diag(nᵀ, nᵀ, nᵀ), W̃_b = −[e's rows];
    Ã, b̃ must be synth's independent A = ∂e/∂q and −e."""
    from lwcpl_cli.synth.surface import task_error, task_jacobian

    n = np.array([0.2, -0.3, 0.9]) / np.linalg.norm([0.2, -0.3, 0.9])
    p = np.array([0.5, 0.1, 0.3])
    q = np.random.default_rng(7).uniform(-1, 1, (6, 7))
    st = tool_states(robot, q)
    phi_a, phi_b = constraint_regressors(st, q)
    w_a = np.kron(np.eye(3), n[None])  # (3, 9)
    w_b = np.zeros((3, 10))
    w_b[0, :3], w_b[0, 9], w_b[1, 3:6], w_b[2, 6:9] = -n, n @ p, -n, -n
    W = np.hstack([w_a, w_b])
    np.testing.assert_allclose(task_matrix(W, phi_a), task_jacobian(st, n), atol=1e-12)
    np.testing.assert_allclose(task_vector(W, phi_b), -task_error(st, n, p), atol=1e-12)
