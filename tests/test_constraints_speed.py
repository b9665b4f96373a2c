"""The closed form's speed work (issue 13) computes what the plain formulas compute, bit for bit.

Each fast path is checked against the direct computation it replaced: the workspaces and the
component-major Φ_A against the dense regressors, the partitioned median against np.median,
the sort-free trimming against a sort of every residual.
"""

import numpy as np
import pytest

from lwcpl_cli import constraints as C
from lwcpl_cli.constraints import estimate_constraint
from lwcpl_cli.kinematics import tool_point_jacobian, tool_states
from lwcpl_cli.regressors import constraint_regressors


@pytest.fixture(scope="module")
def demo(truth_demos):
    return truth_demos[0]


def _noisy(demo, seed, scale=0.02, outliers=12):
    rng = np.random.default_rng(seed)
    u = demo.u + scale * rng.normal(size=demo.u.shape)
    bad = rng.choice(len(u), outliers, replace=False)
    u[bad] += rng.normal(size=(outliers, u.shape[1]))  # transients the trimming has to drop
    return u


@pytest.mark.parametrize("kw", [{}, {"method": "gram"}, {"trim": 0.0}, {"phi_b": "flat+quadratic", "rank": 3}])
def test_own_regressors_give_the_same_bits_as_the_dense_ones(robot, truth_demos, kw):
    for i, d in enumerate(truth_demos[:3]):
        u = _noisy(d, i)
        dense = constraint_regressors(tool_states(robot, d.q), d.q, kw.get("phi_b", "flat"))
        given = estimate_constraint(robot, d.q, u, regressors=dense, **kw)
        own = estimate_constraint(robot, d.q, u, **kw)
        for attr in ("W", "A", "b", "N", "ns_u", "ts_u", "inlier", "singular_values"):
            assert np.array_equal(getattr(own, attr), getattr(given, attr)), attr
        assert (own.diagnosis.halves_dN, own.diagnosis.w_a_min) == (given.diagnosis.halves_dN, given.diagnosis.w_a_min)


def test_own_phi_a_is_component_major_and_equals_the_dense_one(robot, demo):
    phi_a, phi_b = C._own_regressors(robot, demo.q, "flat", None)
    dense_a, dense_b = constraint_regressors(tool_states(robot, demo.q), demo.q)
    assert np.array_equal(phi_a, dense_a) and np.array_equal(phi_b, dense_b)
    k, n = demo.q.shape
    assert phi_a.strides == (8 * n, 8 * n * k, 8)  # each component one run of K·n doubles
    assert np.array_equal(C.task_matrix(np.eye(19)[:3], phi_a), C.task_matrix(np.eye(19)[:3], dense_a))


def test_an_estimate_keeps_its_arrays_when_the_workspace_is_reused(robot, truth_demos):
    first = estimate_constraint(robot, truth_demos[0].q, truth_demos[0].u)
    kept = {a: getattr(first, a).copy() for a in ("A", "b", "N", "ns_u", "ts_u")}
    for d in truth_demos[1:3]:  # other samples through the same workspaces, a longer one too
        estimate_constraint(robot, np.concatenate([d.q, d.q]), np.concatenate([d.u, d.u]))
    for a, v in kept.items():
        assert np.array_equal(getattr(first, a), v), a


def test_a_workspace_too_large_to_keep_is_a_fresh_array():
    big = C._workspace("test", (C.WORKSPACE_MAX + 1,))
    assert big.base is None and big.shape == (C.WORKSPACE_MAX + 1,)
    small, again = C._workspace("test", (4, 5)), C._workspace("test", (2, 10))
    assert np.shares_memory(small, again)


@pytest.mark.parametrize("s", [1, 2, 3, 4])
def test_projectors_leave_nothing_in_their_workspaces(s):
    rng = np.random.default_rng(s)
    first = C.null_space_projectors(rng.normal(size=(500, s, 7)))
    kept = first.copy()
    second = C.null_space_projectors(rng.normal(size=(500, s, 7)))
    assert np.array_equal(first, kept) and not np.shares_memory(first, second)


@pytest.mark.parametrize("k", [1, 2, 7, 1950, 1951])
def test_median_of_roots_is_numpys_median_of_the_roots(k):
    squares = np.random.default_rng(k).exponential(size=(9, k)) ** 3
    squares[0, : k // 2] = squares[0, 0]  # ties
    assert np.array_equal(C._median_of_roots(squares), np.median(np.sqrt(squares), axis=1))


@pytest.mark.parametrize(("k", "blocks"), [(1950, 8), (300, 8), (17, 8), (64, 8), (1000, 16)])
def test_split_edges_are_array_splits(k, blocks):
    starts = [int(p[0]) for p in np.array_split(np.arange(k), blocks)]
    assert C._split_edges(k, blocks) == [*starts, k]


def _inliers_by_sorting(h_rows, W, max_fraction):
    """The trimming as it was: every residual sorted, the largest n_max above the threshold dropped."""
    keep = np.ones(len(h_rows), dtype=bool)
    n_max = int(max_fraction * len(h_rows))
    r = np.linalg.norm(h_rows @ W.T, axis=1)
    threshold = max(C.TRIM_FACTOR * float(np.median(r)), 1e-9 * float(np.sqrt(np.mean(np.sum(h_rows**2, axis=1)))))
    worst = np.argsort(r)[::-1][:n_max]
    keep[worst[r[worst] > threshold]] = False
    return keep


@pytest.mark.parametrize("n_bad", [0, 5, 40, 300])  # none, a few, and more than trim allows
def test_trimming_drops_the_samples_a_full_sort_drops(n_bad):
    rng = np.random.default_rng(n_bad)
    h = rng.normal(size=(1000, 16)) @ rng.normal(size=(16, 19)) + 1e-3 * rng.normal(size=(1000, 19))  # 3 near-null directions
    W = np.linalg.svd(h, full_matrices=False)[2][-3:]
    h[rng.choice(1000, n_bad, replace=False)] += rng.normal(size=(n_bad, 19))  # samples off the task
    start, residuals = C.robust_start(h, W)
    np.testing.assert_allclose(residuals, np.linalg.norm(h @ start.T, axis=1), rtol=1e-12, atol=1e-14 * np.abs(h).max())
    for trim in (0.01, 0.05, 0.2):
        expected = _inliers_by_sorting(h, start, trim)
        assert np.array_equal(C.task_inliers(h, start, trim, residuals), expected)
        assert np.array_equal(C.task_inliers(h, start, trim), expected)
    assert (~C.task_inliers(h, start, 0.05, residuals)).sum() == min(n_bad, 50)


def test_tool_states_write_the_jacobians_into_a_given_array(robot, demo):
    q = demo.q[:100]
    out = np.empty((6, len(q), robot.nq)).transpose(1, 0, 2)  # component-major, as the closed form's
    st = tool_states(robot, q, jacobian=out)
    assert st.jacobian is out
    ref = tool_states(robot, q)
    assert np.array_equal(out, ref.jacobian) and np.array_equal(st.rotation, ref.rotation)
    phi = np.empty((9, len(q), robot.nq)).transpose(1, 0, 2)
    assert np.array_equal(tool_point_jacobian(st, out=phi), tool_point_jacobian(ref))


@pytest.mark.parametrize("k", [19, 20, 300, 1950])
def test_r_factor_is_numpys_qr(k):
    rng = np.random.default_rng(k)
    h = rng.normal(size=(k, 19)) * np.logspace(-3, 3, 19)
    h[:, -3:] = h[:, :3] @ rng.normal(size=(3, 3))  # an exact null space, as the task's
    rows = rng.random(k) < 0.6
    for x in (h, np.asfortranarray(h), h[rows], h[:, ::-1]):
        before = x.copy()
        assert np.array_equal(C.r_factor(x), np.linalg.qr(before, mode="r"))
        assert np.array_equal(x, before)  # the caller's array untouched


def test_model_closed_form_is_the_closed_form_with_or_without_states(robot, demo):
    from lwcpl_cli.constraint_models import estimate

    u = _noisy(demo, 7)
    ref = estimate_constraint(robot, demo.q, u)
    for states in (None, tool_states(robot, demo.q)):
        est = estimate(robot, demo.q, u, model="closed-form", states=states)
        assert est.model == "closed-form" and est.choice == "--model closed-form"
        for attr in ("W", "A", "N", "ns_u", "inlier"):
            assert np.array_equal(getattr(est, attr), getattr(ref, attr)), attr
    assert estimate(robot, demo.q, u, model="closed-form", rank=0).model == "none"


@pytest.mark.parametrize("model", ["closed-form", "auto"])
def test_q_of_another_width_is_the_same_usage_error_for_every_model(robot, model):
    from lwcpl_cli.constraint_models import estimate
    from lwcpl_cli.errors import UsageError

    with pytest.raises(UsageError, match=r"^expected q with 7 columns, got 6$"):
        estimate(robot, np.zeros((30, 6)), np.ones((30, 6)), model=model)
