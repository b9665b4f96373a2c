import warnings
import numpy as np
import pytest

from lwcpl_cli.constraints import estimate_constraint
from lwcpl_cli.errors import NotFittedError, UsageError
from lwcpl_cli.metrics import truth_metrics
from lwcpl_cli.regressors import per_sample_circles
from lwcpl_cli.locally_weighted import LocallyWeightedPolicy, ReceptiveFields, fit_receptive_fields, solve_local_models


def _stack(robot, demos):
    ests = [estimate_constraint(robot, d.q, d.u) for d in demos]
    cat = np.concatenate
    return dict(
        q=cat([d.q for d in demos]),
        ns=cat([e.ns_u for e in ests]),
        N=cat([e.N for e in ests]),
        u=cat([d.u for d in demos]),
        **dict(zip(("centre", "radius"), per_sample_circles([d.centre for d in demos], [d.radius for d in demos],
                                                             [len(d.q) for d in demos]), strict=True)),
    )


@pytest.fixture(scope="module")
def train(robot, truth_demos):
    return _stack(robot, truth_demos[:-1])


def _fit(robot, train, **kw):
    kw.setdefault("regressors", "wiping")  # the truth of tests/_truth.py is the literal eq. 36 policy
    y = train["u"] if kw.get("method") == "dpl" else train["ns"]
    return LocallyWeightedPolicy(robot, **kw).fit(train["q"], y, train["N"], centre=train["centre"], radius=train["radius"])


def _held_out_metrics(policy, demo):
    pi_hat = policy.predict(demo.q, centre=demo.centre, radius=demo.radius)
    return truth_metrics(demo.pi, demo.ns, demo.N, pi_hat)


def test_lwcpl_wiping_recovers_policy_on_held_out_orientation_and_beats_lwccl(robot, train, truth_demos):
    test = truth_demos[-1]
    fields = fit_receptive_fields(train["q"], seed=0)  # the same field placement for both methods
    lwcpl = _held_out_metrics(_fit(robot, train, method="lwcpl", fields=fields), test)
    lwccl = _held_out_metrics(_fit(robot, train, method="lwccl", fields=fields), test)
    dpl = _held_out_metrics(_fit(robot, train, method="dpl", fields=fields), test)
    assert lwcpl["nUPE"] < 0.01
    assert lwcpl["nUPE"] < lwccl["nUPE"]
    assert lwcpl["nCPE"] < lwccl["nCPE"]
    assert dpl["nUPE"] > 10 * lwcpl["nUPE"]  # direct learning does not generalise across constraints


def test_wiping_regressors_beat_linear(robot, train, truth_demos):
    test = truth_demos[-1]
    wiping = _held_out_metrics(_fit(robot, train, regressors="wiping"), test)
    linear = _held_out_metrics(_fit(robot, train, regressors="linear"), test)
    assert wiping["nUPE"] < linear["nUPE"]


def test_fields_cover_every_sample(train):
    fields = fit_receptive_fields(train["q"], min_weight=0.7, seed=3)
    assert fields.coverage(train["q"]) >= 0.7
    assert fields.n_models >= 25


def test_max_models_caps_growth_and_warns(robot, train):
    with pytest.warns(UserWarning, match="coverage of .* < --min-weight 0.7 with --max-models 5"):
        p = _fit(robot, train, max_models=5, initial_models=5)
    assert p.n_models_ <= 5


def test_same_seed_same_policy(robot, train):
    a, b = _fit(robot, train, seed=4), _fit(robot, train, seed=4)
    np.testing.assert_array_equal(a.params_, b.params_)
    np.testing.assert_array_equal(a.fields_.centres, b.fields_.centres)


def test_gemm_normal_equations_match_per_model_lstsq():
    rng = np.random.default_rng(0)
    r = rng.normal(size=(300, 4, 6))
    y = rng.normal(size=(300, 4))
    w = rng.uniform(0, 1, size=(300, 3))
    params = solve_local_models(r, y, w, ridge=0.0, chunk=64)
    for m in range(3):
        sw = np.sqrt(w[:, m])
        ref = np.linalg.lstsq((r * sw[:, None, None]).reshape(-1, 6), (y * sw[:, None]).reshape(-1), rcond=None)[0]
        np.testing.assert_allclose(params[m], ref, rtol=1e-9, atol=1e-12)


def test_weights_are_gaussian():
    f = ReceptiveFields(np.zeros((1, 2)), np.array([[1.0, 2.0]]))
    np.testing.assert_allclose(f.weights(np.array([[1.0, 2.0]])), [[np.exp(-1.0)]])


def test_predict_before_fit(robot):
    with pytest.raises(NotFittedError, match="not fitted yet"):
        LocallyWeightedPolicy(robot).predict(np.zeros((1, 7)), centre=np.zeros(3), radius=0.05)


@pytest.mark.parametrize(
    ("kw", "msg"),
    [
        ({"method": "gpr"}, "unknown method 'gpr'; expected one of lwcpl, lwccl, dpl"),
        ({"regressors": "rbf"}, "^unknown policy regressors 'rbf'; expected one of linear, wiping, wiping-tilt, linear-no-circle, wiping-radius, wiping-tilt-radius$"),
        ({"min_weight": 1.5}, r"^min_weight must be in \(0, 1\)"),
    ],
)
def test_parameters_are_checked_by_fit(robot, train, kw, msg):
    with pytest.raises(UsageError, match=msg):
        _fit(robot, train, **kw)


def test_lwcpl_needs_projectors(robot, train):
    with pytest.raises(UsageError, match="method lwcpl needs the null-space projectors"):
        LocallyWeightedPolicy(robot).fit(train["q"], train["ns"], None, centre=train["centre"], radius=train["radius"])


def test_far_from_every_field_uses_the_nearest_model(robot, train):
    p = _fit(robot, train)
    far = train["q"][:1] + 50.0  # every weight underflows to zero
    assert p.fields_.weights(far).max() == 0.0
    nearest = int(np.argmin(p.fields_.distances(far)))
    only = LocallyWeightedPolicy(robot, regressors="wiping")
    only.fields_ = ReceptiveFields(p.fields_.centres[nearest : nearest + 1], p.fields_.widths[nearest : nearest + 1])
    only.params_, only.global_params_ = p.params_[nearest : nearest + 1], None
    c, r = train["centre"][:1], train["radius"][:1]
    np.testing.assert_allclose(p.predict(far, centre=c, radius=r), only.predict(far, centre=c, radius=r))


def test_support_is_the_largest_weight_and_far_weight_is_three_widths():
    from lwcpl_cli.locally_weighted import FAR_WEIGHT

    fields = ReceptiveFields(np.array([[0.0, 0.0], [10.0, 0.0]]), np.array([[1.0, 2.0], [1.0, 2.0]]))
    q = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 2.0 * 3.0349], [5.0, 40.0]])
    s = fields.support(q)
    assert s[:2] == pytest.approx([1.0, 1.0])
    assert s[2] == pytest.approx(FAR_WEIGHT, rel=1e-3)  # 3.03 widths along the wide dimension
    assert s[3] < 1e-80 and s.shape == (4,)
    assert fields.coverage(q) == s.min()


def test_fitting_on_undetermined_constraints_warns(robot):
    from lwcpl_cli.workflow.steps import estimate_dataset, fit_policy
    from lwcpl_cli.synth.protocol import ProtocolConfig, observe, simulate_protocol

    truth = simulate_protocol(robot, ProtocolConfig(orientations=4, configs=8), seed=5)
    noisy = observe(truth, 0.02, seed=5, noise_parts="task")
    cs = estimate_dataset(noisy, robot=robot, model="closed-form")
    assert all(d.estimate.diagnosis.undetermined for d in cs.demos)
    # the surface model determines the same data (2 % task noise): no warning
    surface = estimate_dataset(noisy, robot=robot, model="surface")
    assert not any(d.estimate.diagnosis.undetermined for d in surface.demos)
    assert max(float(np.abs(d.estimate.N - truth.demos[d.name].N).max()) for d in surface.demos) < 1e-2
    with pytest.warns(UserWarning, match=r"4 of 4 training demonstrations have a constraint their data do not determine \(orient_00"):
        fit_policy(cs, robot=robot, regressors="wiping", max_models=200)
    clean = estimate_dataset(observe(truth, 0.0, seed=5), robot=robot)
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        fit_policy(clean, robot=robot, regressors="wiping", max_models=200)


def test_fit_leaves_out_undetermined_demonstrations(robot):
    """Mixed data: two demonstrations whose closed-form constraint is determined, two that are
    not. fit skips the two (and says so) unless --undetermined learn; the skipped are neither
    trained on nor held out."""
    from lwcpl_cli.workflow.steps import estimate_dataset, fit_policy
    from lwcpl_cli.synth.protocol import ProtocolConfig, observe, simulate_protocol

    truth = simulate_protocol(robot, ProtocolConfig(orientations=4, configs=8), seed=5)
    clean = estimate_dataset(observe(truth, 0.0, seed=5), robot=robot, model="closed-form")
    noisy = estimate_dataset(observe(truth, 0.02, seed=5, noise_parts="task"), robot=robot, model="closed-form")
    clean.demos[2:] = noisy.demos[2:]  # orient_02 and orient_03 undetermined
    assert [d.estimate.diagnosis.undetermined for d in clean.demos] == [False, False, True, True]
    with pytest.warns(UserWarning, match=r"leaving out 2 of 4 training demonstrations whose constraint their data do not "
                                         r"determine \(orient_02, orient_03"):
        res = fit_policy(clean, robot=robot, regressors="wiping", max_models=200)
    assert res.train == ["orient_00", "orient_01"] and res.held_out == []
    assert res.policy.n_samples_ == sum(int(d.estimate.inlier.sum()) for d in clean.demos[:2])
    with pytest.warns(UserWarning, match=r"2 of 4 training demonstrations have a constraint their data do not determine"):
        kept = fit_policy(clean, robot=robot, regressors="wiping", max_models=200, undetermined="learn")
    assert kept.train == ["orient_00", "orient_01", "orient_02", "orient_03"]
    with pytest.raises(UsageError, match=r"^undetermined must be one of skip, learn, got 'drop'$"):
        fit_policy(clean, robot=robot, undetermined="drop")


@pytest.mark.parametrize("identity", [False, True])
@pytest.mark.parametrize("h", [0, 2])
def test_factored_normal_equations_match_the_dense_ones(identity, h):
    """R in factors [H, φᵀ ⊗ B] gives the normal equations of its dense form (and so the
    per-model least squares above), with B = I (linear regressors, DPL) or not."""
    from lwcpl_cli.locally_weighted import normal_equations
    from lwcpl_cli.regressors import FactoredPsi

    rng = np.random.default_rng(2)
    k, n, f = 301, 3, 4
    r = FactoredPsi(rng.normal(size=(k, n, h)), rng.normal(size=(k, f)), None if identity else rng.normal(size=(k, n, n)))
    y = rng.normal(size=(k, n))
    w = rng.uniform(0, 1, size=(k, 5))
    gram, rhs = normal_equations(r, y, w, chunk=64)
    dense = r.dense()
    assert gram.shape == (5, h + f * n, h + f * n)
    np.testing.assert_allclose(gram, np.einsum("km,kip,kiq->mpq", w, dense, dense), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(rhs, np.einsum("km,kip,ki->mp", w, dense, y), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("identity", [False, True])
@pytest.mark.parametrize("h", [0, 2])
def test_transpose_apply_is_the_dense_transpose(identity, h):
    """Ψ_kᵀ y_k from the factors equals the dense Ψ's, and ``take`` / ``project`` carry ∂H/∂r along."""
    from lwcpl_cli.regressors import FactoredPsi

    rng = np.random.default_rng(8)
    k, n, f = 57, 3, 4
    r = FactoredPsi(rng.normal(size=(k, n, h)), rng.normal(size=(k, f)), None if identity else rng.normal(size=(k, n, n)),
                    rng.normal(size=(k, n, h)))
    y = rng.normal(size=(k, n))
    np.testing.assert_allclose(r.transpose_apply(y), np.einsum("kip,ki->kp", r.dense(), y), rtol=1e-12, atol=1e-12)
    p = rng.normal(size=(k, n, n))
    np.testing.assert_allclose(r.project(p).head_dr, p @ r.head_dr, rtol=1e-12)
    rows = rng.uniform(size=k) < 0.5
    np.testing.assert_array_equal(r.take(rows).head_dr, r.head_dr[rows])


@pytest.mark.parametrize("family", ["wiping", "wiping-tilt", "wiping-radius", "wiping-tilt-radius"])
def test_the_heads_radius_derivative_is_its_difference_quotient(robot, family):
    """Ψ's head is affine in the context radius r: ∂H/∂r is H(r + 1 cm) − H(r) over 1 cm; the linear
    families do not take r."""
    from conftest import posture_features

    from lwcpl_cli.regressors import psi_factors

    f = posture_features(robot, 4, 50)
    at = psi_factors(family)(f)
    moved = psi_factors(family)(type(f)(q=f.q, states=f.states, centre=f.centre, radius=f.radius + 0.01))
    np.testing.assert_allclose(at.head_dr, (moved.head - at.head) / 0.01, rtol=1e-7, atol=1e-9)
    assert psi_factors("linear")(f).head_dr is None

def test_weights_and_distances_in_chunks_match_the_definition():
    """More rows than one chunk (the one-BLAS-thread path) and a single row (predict's path)."""
    rng = np.random.default_rng(3)
    f = ReceptiveFields(rng.normal(size=(9, 4)), rng.uniform(0.5, 2.0, size=(9, 4)))
    q = rng.normal(size=(2500, 4))
    d2 = (((q[:, None, :] - f.centres[None]) / f.widths[None]) ** 2).sum(axis=2)
    np.testing.assert_allclose(f.distances(q), d2, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(f.weights(q), np.exp(-0.5 * d2), rtol=1e-12, atol=1e-300)
    np.testing.assert_allclose(f.weights(q[7]), np.exp(-0.5 * d2[7:8]), rtol=1e-12)


def test_nearest_centres_and_lloyd_steps_match_direct_computation():
    """The chunked nearest-centre search (a ragged last chunk included) against brute-force
    distances, and the Lloyd steps against scipy's kmeans2 from the same centres."""
    import warnings as _w

    from scipy.cluster.vq import kmeans2

    from lwcpl_cli.locally_weighted import _lloyd, _nearest

    rng = np.random.default_rng(4)
    z = rng.normal(size=(1000, 7))
    c = rng.normal(size=(13, 7))
    d2_all = ((z[:, None, :] - c[None]) ** 2).sum(axis=2)
    labels, d2 = _nearest(z, c, chunk=64)
    np.testing.assert_array_equal(labels, d2_all.argmin(axis=1))
    np.testing.assert_allclose(d2, d2_all.min(axis=1), rtol=1e-12)
    assert _nearest(z, c, chunk=64, distances=False)[1] is None
    centres, d2 = _lloyd(z, c, iterations=3)
    with _w.catch_warnings():
        _w.simplefilter("ignore")
        ref, _ = kmeans2(z, c, iter=3, minit="matrix")
    np.testing.assert_allclose(centres, ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(d2, ((z[:, None, :] - ref[None]) ** 2).sum(axis=2).min(axis=1), rtol=1e-9)
