"""Issue 12: the policy on an unseen orientation stays on the demonstrated postures.

The posture-gain ridge (``slope_ridge``), the global model (``prior_weight``, ``ridge_target``)
and their artifact round trip.
"""

import warnings

import numpy as np
import pytest

from lwcpl_cli.demos import Circle, Dataset, Demo
from lwcpl_cli.artifacts.policy import read_policy, write_policy
from lwcpl_cli.errors import ArtifactError, UsageError
from lwcpl_cli.kinematics import tool_states
from lwcpl_cli.workflow.steps import estimate_dataset, fit_policy, reproduce
from lwcpl_cli.locally_weighted import FAR_WEIGHT, LocallyWeightedPolicy, ReceptiveFields, slope_columns


@pytest.fixture(scope="module")
def human(robot):
    """A small human-mode data set (8 orientations, ≈8 s of contact each), noise-free, closed form.

    Seed and held-out orientation were picked as a case where the policy without the
    posture-gain ridge leaves its receptive fields (a regression test of issue 12's failure).
    """
    from lwcpl_cli.synth.human import HumanConfig, simulate_human

    demos = simulate_human(robot, HumanConfig(orientations=8, contact_s=(8.0, 9.0)), seed=11)
    out = []
    for h in demos:
        tr = h.truth
        idx = np.flatnonzero(tr.in_contact)
        sl = slice(idx[0] + 50, idx[-1] - 50)  # clear of touch-down and lift-off
        circle = Circle(centre=tr.circle_centre, radius=tr.circle_radius, normal=tr.surface_normal)
        out.append(Demo(name=h.name, t=tr.t[sl], q=tr.q[sl], u=tr.u[sl], circle=circle, source="synthetic", rate_hz=100.0))
    return estimate_dataset(Dataset(demos=out, robot=robot.describe()), robot=robot, model="closed-form")


def _replay(robot, policy, d, steps=500):
    rep = reproduce(robot, policy, d.estimate.W, d.q[0], centre=d.circle.centre, radius=d.circle.radius, steps=steps,
                    dt=0.01)
    p = tool_states(robot, rep).position - d.circle.centre
    n = d.circle.normal
    r = np.linalg.norm(p - np.outer(p @ n, n), axis=1)
    return float(np.median(r[steps // 4 :]) / d.circle.radius - 1.0), float(policy.fields_.support(rep).min())


def _fit(cs, robot, held, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fit_policy(cs, exclude=[held], robot=robot, **kw).policy


def test_held_out_reproductions_stay_inside_the_fields_and_mostly_on_their_circles(robot, human):
    """Each of the 8 orientations held out in turn and replayed under the library's defaults: every replay
    stays inside the fields (never ≈3 widths from every centre), and at least 6 of the 8 within ±10 % of
    their radius. (The zero prior, the default until issue 12's eighth session: 6 within, 7 inside; with
    the default wipe_03 runs at −14.6 % and wipe_02 at +6.3 %, with the zero prior +6.2 % and +12.4 %.)"""
    figures = {d.name: _replay(robot, _fit(human, robot, d.name), d) for d in human.demos}
    assert all(support >= FAR_WEIGHT for _, support in figures.values()), figures
    assert sum(abs(err) <= 0.10 for err, _ in figures.values()) >= 6, figures
    # without the posture-gain ridge and the posture prior the same replay drifts off its postures (issue 12)
    d = next(x for x in human.demos if x.name == "wipe_03")
    err0, support0 = _replay(robot, _fit(human, robot, "wipe_03", slope_ridge=0.0, posture_prior="zero"), d)
    assert support0 < FAR_WEIGHT and abs(err0) > 0.2


def test_slope_ridge_pulls_unexcited_posture_gains_to_zero(robot, human):
    """A joint that never moves in the data gets a posture gain of ≈0, not an arbitrary one."""
    d = human.demos[0]
    q = d.q.copy()
    q[:, 6] = 0.01  # the last joint held still: its gains are unobserved
    kw = dict(regressors="wiping-tilt", centre=np.tile(d.circle.centre, (len(q), 1)), radius=np.full(len(q), d.circle.radius))
    fields = ReceptiveFields(q.mean(axis=0, keepdims=True), np.full((1, 7), 10.0))
    n = q.shape[1]
    gains = {}
    for ridge in (0.0, 1e-5):  # the zero prior: the gains' ridge pulls them towards zero
        pol = LocallyWeightedPolicy(robot, regressors=kw["regressors"], fields=fields, slope_ridge=ridge, posture_prior="zero")
        pol.fit(q, d.estimate.ns_u, d.estimate.N, centre=kw["centre"], radius=kw["radius"])
        b = pol.params_[0][slope_columns("wiping-tilt", n)].reshape(n, n)  # rows: φ's q_i, columns: joints
        gains[ridge] = np.abs(b[6]).max()
    assert gains[1e-5] < 1e-3 < gains[0.0]


def test_slope_columns_are_the_q_coefficients(robot):
    q = np.array([[0.1, 0.5, -0.1, -1.4, 0.2, 1.0, 0.3]])
    states = tool_states(robot, q)
    for reg in ("wiping", "wiping-tilt", "linear", "linear-no-circle"):
        pol = LocallyWeightedPolicy(robot, regressors=reg)
        psi = pol._psi(q, np.array([0.5, 0.0, 0.3]), 0.05, None, states)
        mask = slope_columns(reg, 7)
        assert mask.size == psi.shape[-1] and mask.sum() == 49
        # the same tool states with φ's q set to zero: exactly the masked columns vanish
        psi0 = pol._psi(np.zeros_like(q), np.array([0.5, 0.0, 0.3]), 0.05, None, states)
        assert np.abs(psi0[..., mask]).max() == 0.0 and np.abs(psi[..., mask]).max() > 0
        np.testing.assert_array_equal(psi0[..., ~mask], psi[..., ~mask])


@pytest.fixture(scope="module")
def with_global(robot, human):
    return _fit(human, robot, "wipe_08", prior_weight=0.01, ridge_target="global", ridge=1e-2, slope_ridge=1e-5)


def test_far_from_every_field_the_prediction_is_the_global_model(robot, with_global):
    p = with_global
    far = p.fields_.centres[:1] + 50.0  # every local weight underflows to zero
    assert p.fields_.weights(far).max() == 0.0
    c, r = np.array([0.5, 0.0, 0.3]), 0.05
    glob = LocallyWeightedPolicy(robot, regressors=p.regressors)
    glob.fields_ = ReceptiveFields(far.copy(), np.ones_like(far))  # one field, centred there
    glob.params_, glob.global_params_ = p.global_params_[None, :], None
    np.testing.assert_allclose(p.predict(far, centre=c, radius=r), glob.predict(far, centre=c, radius=r), rtol=0, atol=1e-9)
    # near the data the mix is dominated by the local models (prior weight 0.01)
    near = p.fields_.centres[:1]
    assert not np.allclose(p.predict(near, centre=c, radius=r), glob.predict(near, centre=c, radius=r), atol=1e-6)


def test_ridge_towards_the_global_model(robot, human):
    strong = _fit(human, robot, "wipe_08", ridge_target="global", ridge=1e6)
    np.testing.assert_allclose(strong.params_, np.broadcast_to(strong.global_params_, strong.params_.shape), atol=1e-4)
    zero = _fit(human, robot, "wipe_08", ridge_target="zero", ridge=1e6, posture_prior="zero")
    assert zero.global_params_ is None and np.abs(zero.params_).max() < 1e-4


def test_policy_artifact_round_trip_is_exact_with_the_global_model(tmp_path, robot, human, with_global):
    path = tmp_path / "policy.h5"
    write_policy(path, with_global, provenance={"command": "test", "inputs": "[]", "seed": 0, "lwcpl_version": "test"})
    back = read_policy(path)
    for k in ("slope_ridge", "prior_weight", "ridge_target", "ridge", "width", "min_weight"):
        assert getattr(back, k) == getattr(with_global, k), k
    np.testing.assert_array_equal(back.global_params_, with_global.global_params_)
    np.testing.assert_array_equal(back.params_, with_global.params_)
    d = human.demos[-1]
    q = np.vstack([d.q[:50], d.q[:1] + 50.0])  # near and far from every field
    np.testing.assert_array_equal(with_global.predict(q, centre=d.circle.centre, radius=d.circle.radius),
                                  back.predict(q, centre=d.circle.centre, radius=d.circle.radius))
    import h5py

    with h5py.File(path, "a") as f:  # a global model that does not fit the regressors
        g = f["model/global_params"][()]
        del f["model/global_params"]
        f["model/global_params"] = g[:-1]
    with pytest.raises(ArtifactError, match="global_params has 57 parameters; wiping-tilt regressors for 7 joints have 58"):
        read_policy(path)
    with h5py.File(path, "a") as f:  # a policy that needs its global model but lost it
        del f["model/global_params"]
    with pytest.raises(ArtifactError, match="global_params is missing"):
        read_policy(path)


@pytest.mark.parametrize("kw", [{}, {"ridge_target": "zero", "slope_ridge": 0.0, "posture_prior": "zero"}])
def test_policy_artifact_round_trip_with_and_without_a_global_model(tmp_path, robot, human, kw):
    pol = _fit(human, robot, "wipe_08", **kw)
    path = tmp_path / "p.h5"
    write_policy(path, pol, provenance={"command": "test", "inputs": "[]", "seed": 0, "lwcpl_version": "test"})
    back = read_policy(path)
    assert (back.global_params_ is None) == bool(kw) and back.slope_ridge == pol.slope_ridge
    if not kw:  # the defaults fit a global model (the posture gains' ridge target)
        np.testing.assert_array_equal(back.global_params_, pol.global_params_)
    np.testing.assert_array_equal(back.predict(human.demos[0].q[:20], centre=human.demos[0].circle.centre, radius=0.05),
                                  pol.predict(human.demos[0].q[:20], centre=human.demos[0].circle.centre, radius=0.05))


@pytest.mark.parametrize(("kw", "msg"), [({"prior_weight": -1.0}, "^prior_weight must be ≥ 0"),
                                         ({"slope_ridge": float("nan")}, "^slope_ridge must be ≥ 0"),
                                         ({"ridge_target": "home"}, "^unknown ridge_target 'home'")])
def test_new_parameters_are_checked(robot, human, kw, msg):
    # the library names its parameters; the CLI shows them as --prior-weight etc.
    with pytest.raises(UsageError, match=msg) as exc:
        _fit(human, robot, "wipe_08", **kw)
    assert exc.value.params == (next(iter(kw)),)
