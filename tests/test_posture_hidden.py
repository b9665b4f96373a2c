"""Issue 12: ``posture_prior="pull-hidden"``: each local model keeps the restricted pull model's gains,
through the global model's prediction at its mean posture, in the output directions its own data hide.

Checked against independent computations: the restricted model by brute-force least squares on the
samples, the observability statistics and the penalty by their definitions, the local solve by a dense
least-squares problem with the penalty written out, the behaviour on a direction one group alone
observes, and a rest posture far from q = 0 in directions one field's data hide entirely.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import posture_features, random_projectors

from lwcpl_cli.errors import UsageError
from lwcpl_cli.locally_weighted import (
    HIDDEN_ANCHOR,
    LocallyWeightedPolicy,
    Observability,
    ReceptiveFields,
    normal_equations,
    restricted_pull_model,
    slope_columns,
)
from lwcpl_cli.regressors import CIRCLE_COLUMNS, PolicyFeatures, psi_factors

N = 7
FAMILIES = ("linear-no-circle", "linear", "wiping", "wiping-tilt", "wiping-radius", "wiping-tilt-radius")


@pytest.fixture(scope="module")
def features(robot) -> PolicyFeatures:
    return posture_features(robot, 14, 400)


def _restricted_design(dense: np.ndarray, mask: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """The columns of the restricted model (every free column, then −Σ of the gains' diagonal)."""
    diagonal = np.flatnonzero(mask)[:: n + 1]
    return np.concatenate([dense[:, :, ~mask], -dense[:, :, diagonal].sum(axis=2, keepdims=True)], axis=2), diagonal


@pytest.mark.parametrize("family", FAMILIES)
def test_restricted_model_is_the_brute_force_restricted_least_squares(features, family: str) -> None:
    """A truth in the restricted family is recovered whole; on data outside it the model is the
    restricted least squares solved on the samples; a push (g < 0) gives gains of zero and the free
    columns' own least squares."""
    rng = np.random.default_rng(15)
    psi = psi_factors(family)(features)
    k, n, p = psi.shape
    mask = slope_columns(family, n)
    proj = random_projectors(rng, k, 4)
    r = psi.project(proj)
    dense = r.dense()
    b = rng.normal(0, 1, p)
    b[mask] = 0.0
    b[np.flatnonzero(mask)[:: n + 1]] = -0.37
    y = np.einsum("kip,p->ki", dense, b)
    gram, rhs = normal_equations(r, y, np.ones((k, 1)))
    # the restricted solve carries the global model's relative ridge (1e-8 of the mean diagonal), which
    # moves the worst-conditioned columns (the radius families' β, γ) by up to 6e-5 relative
    np.testing.assert_allclose(restricted_pull_model(gram[0], rhs[0], family, n), b, rtol=1e-4, atol=1e-5)
    x, diagonal = _restricted_design(dense, mask, n)
    for sign in (1.0, -1.0):  # a pull, then a push
        truth = sign * 0.3 * features.q - features.q.mean(axis=0) * sign * 0.3
        y = np.einsum("kij,kj->ki", proj, -truth + rng.normal(0, 0.02, (k, n)))
        gram, rhs = normal_equations(r, y, np.ones((k, 1)))
        got = restricted_pull_model(gram[0], rhs[0], family, n)
        sol = np.linalg.lstsq(x.reshape(k * n, -1), y.reshape(-1), rcond=None)[0]
        if sol[-1] < 0:  # the push: no gains at all, the free columns refitted
            sol = np.r_[np.linalg.lstsq(dense[:, :, ~mask].reshape(k * n, -1), y.reshape(-1), rcond=None)[0], 0.0]
        want = np.zeros(p)
        want[~mask], want[diagonal] = sol[:-1], -sol[-1]
        assert (sol[-1] > 0) == (sign > 0)
        # the restricted solve carries the global model's relative ridge (1e-8 of the mean diagonal)
        np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-6 * np.abs(want).max())


@pytest.mark.parametrize("family", ["wiping", "linear"])
def test_observability_by_its_definition(features, family: str) -> None:
    """hidden = Σ w Bᵀ(I − PᵀP)B; the penalty's quadratic form about its target is
    v_m tr(ΔGᵀ hidden_m ΔG) + ε ‖ΔG q̄ + Δc‖²_hidden, ΔG (output × input) read from the gain columns
    head + a·n + j and Δc from the constant feature's (the last: after the linear family's circle context);
    the target's map goes through the global model's posture prediction at q̄; a group's statistics
    subtract; what the basis itself removes is not hidden, so direct learning (P = I) hides nothing."""
    rng = np.random.default_rng(16)
    psi = psi_factors(family)(features)
    k, n, p = psi.shape
    proj = random_projectors(rng, k, 4)
    weights = rng.uniform(0.0, 1.0, (k, 3))
    seen = Observability.of(psi, proj, features.q, weights)
    b_k = psi.basis if psi.basis is not None else np.broadcast_to(np.eye(n), (k, n, n))
    lost = np.einsum("kji,jl,klh->kih", b_k, np.eye(n), b_k) - np.einsum("kji,kjl->kil", proj @ b_k, proj @ b_k)
    np.testing.assert_allclose(seen.hidden, np.einsum("km,kij->mij", weights, lost), rtol=1e-10, atol=1e-10)
    head = CIRCLE_COLUMNS.get(family, 0)
    glob, rate = rng.normal(0, 1, p), 0.37
    pen, target = seen.penalty(glob, rate, head, n)
    b = rng.normal(0, 1, p)
    gains = np.s_[head : head + n * n]
    last = (p - head) // n - 1  # the constant feature
    offset = np.s_[head + last * n : head + (last + 1) * n]
    g_glob, c_glob = glob[gains].reshape(n, n).T, glob[offset]  # output × input
    for m in range(3):
        w = weights[:, m]
        mean = w @ features.q / w.sum()
        v = float(np.mean(w @ (features.q - mean) ** 2 / w.sum()))
        hide = np.einsum("k,kij->ij", w, lost)  # Σ_k w_km (what sample k hides)
        # the target map goes through the global model's posture prediction at the model's mean posture
        c_t = target[m, offset]
        np.testing.assert_allclose(-rate * mean + c_t, g_glob @ mean + c_glob, rtol=1e-12)
        np.testing.assert_allclose(target[m, gains].reshape(n, n).T, -rate * np.eye(n), rtol=0, atol=0)
        # the quadratic form: a spread v about the mean posture, in the hidden directions
        dg = b[gains].reshape(n, n).T + rate * np.eye(n)
        dc = b[offset] - c_t
        at_mean = dg @ mean + dc
        want = v * np.trace(dg.T @ hide @ dg) + HIDDEN_ANCHOR * at_mean @ hide @ at_mean
        d = b - target[m]
        np.testing.assert_allclose(d @ pen[m] @ d, want, rtol=1e-9)
        rest = np.setdiff1d(np.arange(p), np.r_[np.arange(head, head + n * n), np.arange(p)[offset]])
        assert np.abs(pen[m][rest]).max() == 0 and np.abs(pen[m][:, rest]).max() == 0
    half = np.arange(k) < k // 2
    rest = seen.minus(Observability.of(psi.take(half), proj[half], features.q[half], weights[half]))
    alone = Observability.of(psi.take(~half), proj[~half], features.q[~half], weights[~half])
    for a, e in zip((rest.hidden, rest.q_sum, rest.q2_sum, rest.weight),
                    (alone.hidden, alone.q_sum, alone.q2_sum, alone.weight), strict=True):
        np.testing.assert_allclose(a, e, rtol=1e-9, atol=1e-9)
    whole = np.broadcast_to(np.eye(n), (k, n, n))  # P = I: what the basis removes is not hidden
    assert np.abs(Observability.of(psi, whole, features.q, weights).hidden).max() < 1e-12


@pytest.mark.filterwarnings("ignore:receptive fields reach")
@pytest.mark.parametrize("ridge_target", ["global", "zero"])
def test_local_models_are_the_dense_penalised_least_squares(robot, features, ridge_target: str) -> None:
    """Each local model minimises Σ_k w_km ‖y_k − P_kΨ_k b‖² + (b − b_h)ᵀ pen_m (b − b_h)
    + (b − b_t)ᵀ diag(s_m + λ_m)(b − b_t): pen_m, b_h the hidden-direction penalty and its target
    (``Observability.penalty``, checked against its definition above), b_t the ridges' target (the global
    model, or zero); the same minimiser from a dense least squares of the stacked system, so this checks
    how the solve assembles them. The global model is the pull prior's, fitted with either target."""
    rng = np.random.default_rng(17)
    family = "wiping"
    k = features.q.shape[0]
    proj = random_projectors(rng, k, 4)
    y = np.einsum("kij,kj->ki", proj, rng.normal(0, 0.1, (k, N)) - 0.4 * (features.q - features.q.mean(axis=0)))
    fields = ReceptiveFields(features.q[[0, 1]], np.full((2, N), 0.4))
    pol = LocallyWeightedPolicy(robot, method="lwcpl", regressors=family, fields=fields, posture_prior="pull-hidden",
                                ridge_target=ridge_target)
    pol.fit(features.q, y, proj, centre=features.centre, radius=features.radius, states=features.states)
    psi = pol._psi_factors(features.q, features.centre, features.radius, None, features.states)
    r = psi.project(proj)
    dense = r.dense()
    p = dense.shape[2]
    weights = fields.weights(features.q)
    gram, rhs = normal_equations(r, y, np.ones((k, 1)))
    restricted = restricted_pull_model(gram[0], rhs[0], family, N)
    twin = LocallyWeightedPolicy(robot, method="lwcpl", regressors=family, fields=fields, posture_prior="pull")
    twin.fit(features.q, y, proj, centre=features.centre, radius=features.radius, states=features.states)
    np.testing.assert_array_equal(pol.global_params_, twin.global_params_)  # the pull prior's global model
    target = pol.global_params_ if ridge_target == "global" else np.zeros(p)
    pen, goal = Observability.of(psi, proj, features.q, weights).penalty(pol.global_params_, -restricted[CIRCLE_COLUMNS[family]],
                                                                        CIRCLE_COLUMNS[family], N)
    mask = slope_columns(family, N)
    for m in range(2):
        w = weights[:, m]
        g_m = np.einsum("k,kip,kiq->pq", w, dense, dense)
        lam = pol.ridge * (np.trace(g_m + pen[m]) / p + 1e-12)
        diag = lam + pol.slope_ridge * w.sum() * mask
        evals, evecs = np.linalg.eigh(pen[m])
        root = np.sqrt(np.clip(evals, 0, None))[:, None] * evecs.T  # rootᵀ root = pen
        a = np.concatenate([(np.sqrt(w)[:, None, None] * dense).reshape(k * N, p), root, np.diag(np.sqrt(diag))])
        t = np.concatenate([(np.sqrt(w)[:, None] * y).reshape(-1), root @ goal[m], np.sqrt(diag) * target])
        want = np.linalg.lstsq(a, t, rcond=None)[0]
        np.testing.assert_allclose(pol.params_[m], want, rtol=1e-6, atol=1e-7 * np.abs(want).max())


def test_a_direction_one_group_alone_observes_is_held_at_the_restricted_model(robot) -> None:
    """Two groups share one field; 90 % of the weight sees a rank-4 null space, 10 % also sees one more
    output direction v, where the truth's gains are −2 g instead of −g. ``pull`` fits v's gains from
    the few samples (close to −2 g); ``pull-hidden`` holds them near the restricted model's rate."""
    rng = np.random.default_rng(18)
    k, g = 1000, 0.5
    q = rng.uniform(-0.3, 0.3, (k, N))
    basis = np.linalg.qr(rng.standard_normal((N, N)))[0]
    v = basis[:, 4]
    many = basis[:, :4] @ basis[:, :4].T
    few = basis[:, :5] @ basis[:, :5].T
    proj = np.where((np.arange(k) < 0.9 * k)[:, None, None], many[None], few[None])
    gains = -g * np.eye(N) - g * np.outer(v, v)  # −2g along v, −g elsewhere
    y = np.einsum("kij,kj->ki", proj, q @ gains.T)
    fields = ReceptiveFields(np.zeros((1, N)), np.full((1, N), 10.0))
    mask = slope_columns("linear-no-circle", N)
    along = {}
    for prior in ("pull", "pull-hidden"):
        pol = LocallyWeightedPolicy(robot, method="lwcpl", regressors="linear-no-circle", fields=fields, posture_prior=prior)
        pol.fit(q, y, proj)
        fitted = pol.params_[0][mask].reshape(N, N).T  # output × input
        along[prior] = float(v @ fitted @ v)
    gram, rhs = normal_equations(pol._psi_factors(q, None, None, None, None).project(proj), y, np.ones((k, 1)))
    rate = -float(restricted_pull_model(gram[0], rhs[0], "linear-no-circle", N)[mask][0])
    assert along["pull"] == pytest.approx(-2 * g, rel=1e-3)
    # the data weigh v's gains with their share 0.1 × var(q), the prior with 0.9 × the same variance
    assert along["pull-hidden"] == pytest.approx(0.1 * (-2 * g) + 0.9 * (-rate), abs=0.02 * g)
    assert abs(along["pull-hidden"] + rate) < 0.25 * abs(along["pull"] + rate)


@pytest.mark.filterwarnings("ignore:receptive fields reach")
@pytest.mark.parametrize("ridge_target", ["global", "zero"])
def test_a_rest_posture_far_from_zero_is_kept_where_a_field_hides_it(robot, ridge_target: str) -> None:
    """Two fields; field A's samples all hide three directions, field B's show everything. The truth
    −G (q − q₀), a rate per joint, pulls towards a rest posture q₀ far from q = 0; the global model sees
    all of it. In A's hidden directions the gains and the offset are held together: the map −g·I through
    the global model's prediction at A's mean posture, so there A predicts the truth, whatever the ridge
    target. (Holding only the gains, the offset went to the ridge target: zero, or the global model's
    offset beside −g·I gains, a rest posture (G/g) q₀ instead of q₀.) The prediction is checked at A's
    mean posture, where the tie-break puts it; away from it the slope is −g·I, not the truth's −G."""
    rng = np.random.default_rng(21)
    rates, q0 = np.linspace(0.3, 0.7, N), np.array([0.0, 0.6, 0.0, -1.4, 0.0, 1.1, 0.0])
    near, far = q0 + rng.uniform(-0.2, 0.2, (600, N)), q0 + 0.8 + rng.uniform(-0.2, 0.2, (600, N))
    q = np.vstack([near, far])
    keep = np.linalg.qr(rng.standard_normal((N, N)))[0][:, :4]
    proj = np.concatenate([np.broadcast_to(keep @ keep.T, (600, N, N)), np.broadcast_to(np.eye(N), (600, N, N))])
    y = np.einsum("kij,kj->ki", proj, -rates * (q - q0))
    fields = ReceptiveFields(np.vstack([q0, q0 + 0.8]), np.full((2, N), 0.15))
    # the isotropic posture-gain ridge left out: it pulls the gains towards the ridge target too (towards
    # zero, or the global model's per-joint rates), which biases this by up to 2e-4 rad/s at 1e-5
    pol = LocallyWeightedPolicy(robot, method="lwcpl", regressors="linear-no-circle", fields=fields,
                                posture_prior="pull-hidden", ridge_target=ridge_target, slope_ridge=0.0)
    pol.fit(q, y, proj)
    w = fields.weights(q)[:, 0]
    mean = w @ q / w.sum()  # field A's mean posture (field B's weight is negligible there)
    assert fields.weights(mean[None])[0, 1] < 1e-12
    # the offset's tie-break (HIDDEN_ANCHOR, 1e-4) against the relative ridge (1e-8 of the mean diagonal)
    # towards the ridge target leaves up to 2.4e-5 rad/s; holding only the gains gave 0.067 and 0.62
    np.testing.assert_allclose(pol.predict(mean[None])[0], -rates * (mean - q0), atol=1e-4)


def test_pull_hidden_fits_a_global_model_whatever_the_ridge_target(robot) -> None:
    """The restricted model comes from the global model's normal equations, so ``pull-hidden`` fits one
    with ``ridge_target="zero"`` too (the ridges then pull towards zero; the local models' fit is checked
    above); ``pull`` without a global model stays an error."""
    assert LocallyWeightedPolicy(robot, posture_prior="pull-hidden", ridge_target="zero").uses_global
    assert not LocallyWeightedPolicy(robot, posture_prior="zero", ridge_target="zero").uses_global
    with pytest.raises(UsageError, match=r"posture_prior 'pull' acts through the global model"):
        LocallyWeightedPolicy(robot, posture_prior="pull", ridge_target="zero").check_params()


def test_a_truth_in_the_restricted_family_is_recovered_exactly(robot, features) -> None:
    """Posture part −g·I q + c and the circle part of the wiping family, observed through rank-4
    projectors: the penalty vanishes at the truth, so the fit is exact, like the zero prior's."""
    rng = np.random.default_rng(19)
    family = "wiping"
    psi = psi_factors(family)(features)
    k, n, p = psi.shape
    mask = slope_columns(family, n)
    b = rng.normal(0, 1, p)
    b[mask] = 0.0
    b[np.flatnonzero(mask)[:: n + 1]] = -0.5
    proj = random_projectors(rng, k, 4)
    y = np.einsum("kip,p->ki", psi.project(proj).dense(), b)
    pol = LocallyWeightedPolicy(robot, method="lwcpl", regressors=family, max_models=6, posture_prior="pull-hidden")
    with pytest.warns(UserWarning, match="receptive fields reach"):
        pol.fit(features.q, y, proj, centre=features.centre, radius=features.radius, states=features.states)
    pred = pol.predict(features.q, centre=features.centre, radius=features.radius, states=features.states)
    truth = np.einsum("kip,p->ki", psi.dense(), b)
    assert np.abs(pred - truth).max() < 1e-6 * np.abs(truth).max()
