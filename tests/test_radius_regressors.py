"""Issue 12: the wiping regressors that learn how the context radius enters (``wiping-radius``,
``wiping-tilt-radius``): Ψ_κ = [c⊥, c(1 − r/‖c‖), −c/‖c‖, −c r/‖c‖], r_eff = r₀ + α r."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from lwcpl_cli.artifacts.hdf5 import provenance
from lwcpl_cli.artifacts.policy import read_policy, write_policy
from lwcpl_cli.cli.app import app
from lwcpl_cli.kinematics import tool_states
from lwcpl_cli.locally_weighted import LocallyWeightedPolicy, fit_receptive_fields, slope_columns
from lwcpl_cli.regressors import (
    PSI,
    PolicyFeatures,
    circle_in_tool_plane,
    damped_pinv,
    kappa_psi,
    kappa_radius_psi,
    learnt_radius,
    psi_factors,
    tilt_holding_jacobian,
    tool_plane_jacobian,
)
from lwcpl_cli.workflow.steps import estimate_dataset, fit_policy

HOME = np.array([0.0, 0.7, 0.0, -1.4, 0.0, 1.0, 0.0])
PAIRS = (("wiping", "wiping-radius"), ("wiping-tilt", "wiping-tilt-radius"))


def _features(robot, k=400, seed=0, radius=None):
    """Postures around home, one circle centre near the tool and a radius per sample (4–6 cm)."""
    rng = np.random.default_rng(seed)
    q = HOME + rng.uniform(-0.3, 0.3, (k, 7))
    st = tool_states(robot, q)
    centre = tool_states(robot, HOME[None]).position[0] + np.array([0.04, -0.02, 0.0])
    r = rng.uniform(0.04, 0.06, k) if radius is None else np.full(k, radius)
    return PolicyFeatures(q, st, np.tile(centre, (k, 1)), r)


def test_kappa_radius_psi_is_eq_36_plus_the_radial_unit_vector_and_r_times_it():
    c = np.array([[0.03, 0.04], [-0.01, 0.02]])
    r = np.array([0.05, 0.07])
    psi = kappa_radius_psi(c, r)
    assert psi.shape == (2, 2, 4)
    np.testing.assert_array_equal(psi[:, :, :2], kappa_psi(c, r))
    unit = c / np.linalg.norm(c, axis=1, keepdims=True)
    np.testing.assert_allclose(psi[:, :, 2], -unit, rtol=1e-15)
    np.testing.assert_allclose(psi[:, :, 3], -unit * r[:, None], rtol=1e-15)
    # weights (ω, k, β, γ) wipe the circle of radius r_eff = r + (β + γ r) / k: eq. 36 with r_eff
    b = np.array([1.3, 2.0, 0.02, -0.8])
    r_eff = r + (b[2] + b[3] * r) / b[1]
    np.testing.assert_allclose(psi @ b, kappa_psi(c, r_eff) @ b[:2], rtol=1e-13, atol=1e-16)
    r0, alpha = learnt_radius(b)
    np.testing.assert_allclose(r0 + alpha * r, r_eff, rtol=1e-13)


@pytest.mark.parametrize(("plain", "radius"), PAIRS)
def test_radius_family_is_the_plain_one_with_two_more_circle_columns(robot, plain, radius):
    f = _features(robot, k=5)
    a, b = PSI[plain](f), PSI[radius](f)
    n = f.q.shape[1]
    assert a.shape == (5, n, 2 + n * (n + 1)) and b.shape == (5, n, 4 + n * (n + 1))
    np.testing.assert_array_equal(b[:, :, :2], a[:, :, :2])
    np.testing.assert_array_equal(b[:, :, 4:], a[:, :, 2:])
    # the extra columns are the plain family's circle map (J⁺ of the tool plane) applied to −c/‖c‖ and −c r/‖c‖
    c = circle_in_tool_plane(f.states, f.centre)
    unit = c / np.linalg.norm(c, axis=1, keepdims=True)
    jac = tool_plane_jacobian(f.states) if plain == "wiping" else tilt_holding_jacobian(f.states)
    lift = damped_pinv(jac)[:, :, :2]
    np.testing.assert_allclose(b[:, :, 2], -np.einsum("kia,ka->ki", lift, unit), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(b[:, :, 3], b[:, :, 2] * f.radius[:, None], rtol=1e-13, atol=1e-16)
    np.testing.assert_array_equal(psi_factors(radius)(f).dense(), b)


@pytest.mark.parametrize("radius", ["wiping-radius", "wiping-tilt-radius"])
def test_slope_columns_of_the_radius_family_are_the_gains_on_q_and_with_radius_gain_on_r(robot, radius):
    f = _features(robot, k=3)
    psi = PSI[radius](f)
    mask, with_r = slope_columns(radius, 7), slope_columns(radius, 7, radius_gain=True)
    assert mask.size == with_r.size == psi.shape[-1] and mask.sum() == 49 and not mask[:4].any()
    np.testing.assert_array_equal(with_r, mask | (np.arange(mask.size) == 3))
    # φ's q set to zero: exactly the posture gains' columns vanish; the radius set to zero too: also γ's
    zero_q = PSI[radius](PolicyFeatures(np.zeros_like(f.q), f.states, f.centre, f.radius))
    assert np.abs(zero_q[..., mask]).max() == 0.0 and np.abs(psi[..., mask]).max() > 0
    np.testing.assert_array_equal(zero_q[..., ~mask], psi[..., ~mask])
    zero = PSI[radius](PolicyFeatures(np.zeros_like(f.q), f.states, f.centre, np.zeros_like(f.radius)))
    assert np.abs(zero[..., with_r]).max() == 0.0 and np.abs(zero[..., 2]).max() > 0
    assert slope_columns("wiping", 7, radius_gain=True).sum() == 49  # no radius gain in eq. 36's family


def _law(robot, plain, r0, alpha, seed=3):
    """Noise-free actions from the plain family's own law (posture gains random) with r_eff = r₀ + α r."""
    f = _features(robot, seed=seed)
    eff = PolicyFeatures(f.q, f.states, f.centre, r0 + alpha * f.radius)
    n = f.q.shape[1]
    b = np.concatenate([[np.pi, 2.0], np.random.default_rng(seed).normal(0, 0.3, n * (n + 1))])
    return f, np.einsum("knp,p->kn", PSI[plain](eff), b)


def _dpl(robot, regressors, f, u, fields):
    pol = LocallyWeightedPolicy(robot, method="dpl", regressors=regressors, fields=fields, slope_ridge=0.0, ridge=1e-12,
                                min_weight=0.3)
    return pol.fit(f.q, u, centre=f.centre, radius=f.radius, states=f.states)


@pytest.mark.parametrize(("plain", "radius"), PAIRS)
def test_data_that_follow_eq_36_learn_r0_zero_alpha_one_and_the_plain_predictions(robot, plain, radius):
    f, u = _law(robot, plain, 0.0, 1.0)
    fields = fit_receptive_fields(f.q, max_models=20, min_weight=0.3, seed=0)
    a, b = _dpl(robot, plain, f, u, fields), _dpl(robot, radius, f, u, fields)
    r0, alpha = learnt_radius(np.vstack([b.params_, b.global_params_[None]]))
    np.testing.assert_allclose(r0, 0.0, atol=1e-7)  # m
    np.testing.assert_allclose(alpha, 1.0, atol=1e-5)
    test = _features(robot, k=50, seed=9)
    pa = a.predict(test.q, centre=test.centre, radius=test.radius)
    pb = b.predict(test.q, centre=test.centre, radius=test.radius)
    np.testing.assert_allclose(pb, pa, atol=1e-7 * np.abs(pa).max())


@pytest.mark.parametrize(("plain", "radius"), PAIRS)
def test_data_of_another_radius_law_are_learnt_where_eq_36_misses_them(robot, plain, radius):
    """Demonstrations that wipe r_eff = 3 cm + 0.4 r (the context radius half-ignored, as the
    demonstrated radius of a constrained wipe is): the radius family recovers the law exactly."""
    f, u = _law(robot, plain, 0.03, 0.4)
    fields = fit_receptive_fields(f.q, max_models=20, min_weight=0.3, seed=0)
    a, b = _dpl(robot, plain, f, u, fields), _dpl(robot, radius, f, u, fields)
    r0, alpha = learnt_radius(b.params_)
    np.testing.assert_allclose(r0, 0.03, atol=1e-7)
    np.testing.assert_allclose(alpha, 0.4, atol=1e-5)
    err_a = np.abs(a.predict(f.q, centre=f.centre, radius=f.radius) - u).max()
    err_b = np.abs(b.predict(f.q, centre=f.centre, radius=f.radius) - u).max()
    assert err_b < 1e-6 * np.abs(u).max() < err_a / 100


@pytest.mark.parametrize("slope", [0.0, 1e-5])
def test_one_context_radius_leaves_alpha_to_the_ridges_which_pull_towards_eq_36(robot, slope):
    """Every sample with the same r: β and γ are collinear, the data fix only r₀ + α r. What is left goes
    where the relative ridge pulls: towards the global model, whose γ the same ridge pulls to eq. 36's 0
    (α = 1, not an arbitrary split); the posture-gain ridge (on q, not on γ) does not change that."""
    f = _features(robot, radius=0.05)
    n = f.q.shape[1]
    b_true = np.concatenate([[np.pi, 2.0], np.random.default_rng(3).normal(0, 0.3, n * (n + 1))])
    u = np.einsum("knp,p->kn", PSI["wiping"](f), b_true)
    fields = fit_receptive_fields(f.q, max_models=20, min_weight=0.3, seed=0)
    pol = LocallyWeightedPolicy(robot, method="dpl", regressors="wiping-radius", fields=fields, slope_ridge=slope,
                                min_weight=0.3)
    pol.fit(f.q, u, centre=f.centre, radius=f.radius, states=f.states)
    r0, alpha = learnt_radius(np.vstack([pol.params_, pol.global_params_[None]]))
    np.testing.assert_allclose(r0 + alpha * 0.05, 0.05, atol=1e-7)  # what the data show
    np.testing.assert_allclose(alpha, 1.0, atol=1e-4)  # what the ridges decide


@pytest.fixture(scope="module")
def fitted(robot, truth_demos):
    from conftest import dataset_from_truth

    cs = estimate_dataset(dataset_from_truth(robot, truth_demos))
    return cs, fit_policy(cs, exclude=["surface_08"], regressors="wiping-tilt-radius", max_models=100).policy


def test_policy_artifact_round_trip_with_the_radius_family(tmp_path, truth_demos, fitted):
    _, pol = fitted
    write_policy(tmp_path / "p.h5", pol, provenance=provenance())
    back = read_policy(tmp_path / "p.h5")
    assert back.regressors == "wiping-tilt-radius" and back.params_.shape == pol.params_.shape
    d = truth_demos[-1]
    np.testing.assert_array_equal(back.predict(d.q, centre=d.centre, radius=d.radius),
                                  pol.predict(d.q, centre=d.centre, radius=d.radius))


runner = CliRunner()


def test_cli_accepts_the_radius_family_and_rejects_an_unknown_one_with_exit_2(tmp_path, fitted):
    from lwcpl_cli.artifacts.constraints import write_constraints

    cs, _ = fitted
    write_constraints(tmp_path / "cs.h5", cs, provenance=provenance())
    res = runner.invoke(app, ["fit-policy", str(tmp_path / "cs.h5"), "-o", str(tmp_path / "p.h5"), "--exclude",
                              "surface_08", "--regressors", "wiping-radius", "--max-models", "100", "--json"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["regressors"] == "wiping-radius"
    assert read_policy(tmp_path / "p.h5").regressors == "wiping-radius"
    res = runner.invoke(app, ["fit-policy", str(tmp_path / "cs.h5"), "-o", str(tmp_path / "q.h5"),
                              "--regressors", "wiping-radial"])
    assert res.exit_code == 2 and not (tmp_path / "q.h5").exists()
    assert res.stderr.strip().splitlines() == [
        "lwcpl: error: unknown policy regressors 'wiping-radial'; expected one of linear, wiping, wiping-tilt, "
        "linear-no-circle, wiping-radius, wiping-tilt-radius"]
