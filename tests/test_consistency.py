"""The cross-demonstration consistency check at fit time (lwcpl_cli.consistency, fit_policy)."""

import copy
import warnings

import numpy as np
import pytest

from lwcpl_cli import findings as fd
from lwcpl_cli.artifacts.constraints import read_constraints, write_constraints
from lwcpl_cli.consistency import FACTOR, FLOOR, alternative_residuals, choose, projected_residual
from lwcpl_cli.constraints import null_space_projectors
from lwcpl_cli.constraint_models import kept_alternatives, surface_a
from lwcpl_cli.surface_model import RIVAL_DEG, angle_deg
from lwcpl_cli.workflow import steps
from lwcpl_cli.kinematics import tool_states
from lwcpl_cli.regressors import constraint_regressors
from lwcpl_cli.synth.protocol import ProtocolConfig, observe, simulate_protocol
from lwcpl_cli.workflow.steps import estimate_dataset, fit_policy


def _stub(rho):
    calls = []

    def fit(names):
        calls.append(list(names))
        return tuple(names)

    return calls, fit, lambda policy, name: rho[name]


def test_choose_drops_the_inconsistent_and_takes_back_the_consistent():
    rho = {"a": 0.04, "b": 0.05, "c": 0.03, "d": 0.5, "e": 0.06}  # d trusted but off; e flagged but in line
    calls, fit, residual = _stub(rho)
    c = choose(list(rho), ["a", "b", "c", "d"], fit, residual)
    assert c.reference == pytest.approx(0.04)  # median of the trusted ones kept
    assert c.held_out_reference == pytest.approx(0.04)  # this stub's ρ does not depend on the fit
    assert c.kept == ["a", "b", "c", "e"] and c.dropped == ["d"] and c.rescued == ["e"]
    # one fit on the trusted ones, one without each of them (d is above the bar), one without
    # each trusted one left (e is flagged: the held-out reference), the last on the kept
    assert calls[0] == ["a", "b", "c", "d"] and len(calls) == 9 and calls[-1] == ["a", "b", "c", "e"]
    assert sorted(map(tuple, calls[5:8])) == [("a", "b"), ("a", "c"), ("b", "c")]
    assert c.policy == ("a", "b", "c", "e")


def test_choose_does_not_drop_a_neighbour_of_a_wrong_normal():
    """A wrong Ñ (w) in the fit raises its neighbour's ρ (v) more than its own: leaving each one
    out in turn finds w, and v is kept."""
    def residual(policy, name):
        clean = "w" not in policy
        return {"v": 0.04 if clean else 0.8, "w": 0.9 if clean else 0.1}.get(name, 0.04 if clean else 0.06)

    calls = []

    def fit(names):
        calls.append(list(names))
        return tuple(names)

    c = choose(["a", "b", "c", "v", "w"], ["a", "b", "c", "v", "w"], fit, residual)
    assert c.kept == ["a", "b", "c", "v"] and c.dropped == ["w"] and not c.rescued


def test_choose_fits_once_when_the_checks_were_right():
    rho = {"a": 0.04, "b": 0.05, "c": 0.03, "e": 1.0}
    calls, fit, residual = _stub({n: rho[n] for n in "abc"})
    c = choose(["a", "b", "c"], ["a", "b", "c"], fit, residual)
    assert c.kept == ["a", "b", "c"] and len(calls) == 1 and np.isnan(c.held_out_reference)
    # a flagged one: one fit more per trusted one, for the held-out reference
    calls, fit, residual = _stub(rho)
    c = choose(list(rho), ["a", "b", "c"], fit, residual)
    assert c.kept == ["a", "b", "c"] and not c.dropped and not c.rescued and len(calls) == 4
    # the bar is FACTOR × the median: 3 × 0.04 = 0.12 keeps 0.11, not 0.13
    for value, kept in ((0.99 * FACTOR * 0.04, True), (1.01 * FACTOR * 0.04, False)):
        c = choose(["a", "b", "c", "e"], ["a", "b", "c"], *_stub({**rho, "e": value})[1:])
        assert ("e" in c.kept) is kept


def test_choose_compares_a_flagged_demonstration_with_the_trusted_ones_held_out():
    """A flagged demonstration's ρ is out of sample (π̃ learned without it); the trusted ones'
    in-sample ρ is lower by construction. Here every demonstration has ρ = 0.03 in sample and
    0.06 out of sample; the flagged right one e (0.15, out of sample) is within 3 × 0.06 = 0.18
    but not within 3 × 0.03 = 0.09, the flagged wrong one w (0.5) within neither."""
    out = {"a": 0.06, "b": 0.06, "c": 0.06, "d": 0.06, "e": 0.15, "w": 0.5}

    def residual(policy, name):
        return 0.03 if name in policy else out[name]

    calls = []

    def fit(names):
        calls.append(list(names))
        return tuple(names)

    c = choose(list(out), ["a", "b", "c", "d"], fit, residual)
    assert c.reference == pytest.approx(0.03) and c.held_out_reference == pytest.approx(0.06)
    assert c.kept == ["a", "b", "c", "d", "e"] and c.rescued == ["e"] and not c.dropped
    assert c.policy == ("a", "b", "c", "d", "e")
    assert len(calls) == 1 + 4 + 1  # the trusted ones, each of them left out, the kept
    assert 0.15 > FACTOR * c.reference  # the in-sample reference would have left e out


def test_choose_takes_back_a_flagged_one_whose_other_normals_the_policy_rejects():
    """Above the bar (3 × 0.04 = 0.12), a flagged demonstration is taken back when every other
    normal its checks raised has ρ more than FACTOR × its own under the trusted ones' policy:
    r (right, ρ 0.2; its other normal 0.61 > 0.6) is, w (wrong, ρ 0.2; its other normal, the
    truth, 0.05) is not, nor x (0.58 < 0.6: not rejected enough) nor y (no other normal).
    Within the bar nobody's alternatives are asked for."""
    rho = {"a": 0.04, "b": 0.04, "c": 0.04, "r": 0.2, "w": 0.2, "x": 0.2, "y": 0.2, "e": 0.1}
    alt = {"r": [0.61, 0.9], "w": [0.9, 0.05], "x": [0.58], "y": []}
    asked = []

    def alternatives(policy, name):
        asked.append((policy, name))
        return alt[name]

    c = choose(list(rho), ["a", "b", "c"], *_stub(rho)[1:], alternatives=alternatives)
    assert c.rescue_bar == pytest.approx(FACTOR * 0.04)
    assert c.kept == ["a", "b", "c", "r", "e"] and c.rescued == ["r", "e"] and not c.dropped
    assert c.arbitrated == {"r": pytest.approx(0.61)}
    assert sorted(n for _, n in asked) == ["r", "w", "x", "y"]  # e is within the bar
    assert all(p == ("a", "b", "c") for p, _ in asked)  # scored by the trusted ones' policy
    assert c.policy == ("a", "b", "c", "r", "e")
    # without the callback the rule is as before
    assert choose(list(rho), ["a", "b", "c"], *_stub(rho)[1:]).kept == ["a", "b", "c", "e"]


def test_choose_keeps_everything_below_the_floor():
    """Noise-free, ρ is the policy's own approximation error: spread over orders of magnitude,
    all of it consistent."""
    rho = {"a": 1e-6, "b": 1e-5, "c": 1e-4, "d": 0.5 * FLOOR}
    c = choose(list(rho), list(rho), *_stub(rho)[1:])
    assert c.kept == list(rho)


def test_projected_residual():
    rng = np.random.default_rng(0)
    ns = rng.standard_normal((5, 3))
    eye = np.broadcast_to(np.eye(3), (5, 3, 3))
    assert projected_residual(ns, eye, ns) == 0.0
    assert projected_residual(ns, eye, np.zeros_like(ns)) == pytest.approx(1.0)
    assert projected_residual(ns, np.zeros_like(eye), ns) == pytest.approx(1.0)
    assert projected_residual(np.zeros_like(ns), eye, ns) == 0.0


@pytest.fixture(scope="module")
def protocol(robot):
    truth = simulate_protocol(robot, ProtocolConfig(orientations=6, configs=12), seed=7)
    return truth, estimate_dataset(observe(truth, 0.05, seed=7), robot=robot)


def _wrong_normal(robot, d):
    """Replace the estimate of ``d`` by the projectors of a normal 90° from the truth, its
    checks passing: independent truth that this Ñ is wrong."""
    states = tool_states(robot, d.q)
    phi_a, _ = constraint_regressors(states, d.q, "flat")
    n = d.estimate.surface.normal
    wrong = np.cross(n, np.eye(3)[int(np.argmin(np.abs(n)))])
    N = null_space_projectors(surface_a(phi_a, wrong / np.linalg.norm(wrong)))
    d.estimate.N, d.estimate.ns_u = N, np.einsum("kij,kj->ki", N, d.u)


def test_fit_leaves_out_a_wrong_normal_the_checks_passed(robot, protocol):
    truth, cs = protocol
    assert not any(d.estimate.diagnosis.undetermined for d in cs.demos)
    assert max(np.abs(d.estimate.N - truth.demos[d.name].N).max() for d in cs.demos) < 1e-2
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        clean = fit_policy(cs, robot=robot, regressors="wiping", max_models=200)  # right normals: nothing to say
    assert clean.train == cs.names() and clean.left_out == {}
    cs = copy.deepcopy(cs)  # the module's fixture stays right for the tests after this one
    _wrong_normal(robot, cs.demos[2])
    with pytest.warns(UserWarning, match=r"leaving out 1 of 6 training demonstrations whose constraint disagrees with the "
                                         r"policy the others teach \(orient_02: ρ = ") as rec:
        res = fit_policy(cs, robot=robot, regressors="wiping", max_models=200)
    assert any(getattr(w.message.args[0], "code", None) == fd.INCONSISTENT for w in rec)
    assert res.train == [n for n in cs.names() if n != "orient_02"] and res.left_out == {"orient_02": fd.INCONSISTENT}
    kept = fit_policy(cs, robot=robot, regressors="wiping", max_models=200, undetermined="learn")
    assert kept.train == cs.names() and kept.left_out == {}


def test_fit_learns_from_a_flagged_demonstration_whose_normal_agrees(robot, protocol):
    truth, cs = protocol
    d = cs.demos[4]
    d.estimate.diagnosis.ambiguous = True  # the checks flag it; its Ñ is right (checked above)
    try:
        with pytest.warns(UserWarning, match=r"learning from 1 training demonstrations whose checks flag their constraint "
                                             r"but whose Ñ agrees with the policy the others teach \(orient_04"):
            res = fit_policy(cs, robot=robot, regressors="wiping", max_models=200)
        assert "orient_04" in res.train and "orient_04" not in res.left_out
        # lwccl keeps the checks' verdict
        with pytest.warns(UserWarning, match=r"leaving out 1 of 6 training demonstrations whose constraint their data do not "
                                             r"determine \(orient_04"):
            lwccl = fit_policy(cs, robot=robot, method="lwccl", regressors="wiping", max_models=200)
        assert "orient_04" not in lwccl.train and lwccl.left_out == {"orient_04": fd.UNDETERMINED}
    finally:
        d.estimate.diagnosis.ambiguous = False


@pytest.fixture(scope="module")
def noisy(robot):
    """6 orientations at 20 % protocol noise (task and null-space parts): orient_01's Ñ is right
    (checked against the truth) but its two halves disagree by ~76°, so its checks flag it."""
    truth = simulate_protocol(robot, ProtocolConfig(orientations=6, configs=12), seed=1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return truth, estimate_dataset(observe(truth, 0.2, seed=1), robot=robot)


def test_the_policy_of_the_others_rejects_the_other_normal_of_a_right_estimate(robot, noisy, tmp_path):
    truth, cs = noisy
    d = _demo(cs, "orient_01")
    assert d.estimate.diagnosis.undetermined and d.estimate.diagnosis.halves_disagree
    assert np.abs(d.estimate.N - truth.demos["orient_01"].N).max() < 1e-2  # independent truth: right
    alts = kept_alternatives(d.estimate)
    assert alts and all(angle_deg(a, d.estimate.surface.normal) > RIVAL_DEG for a in alts)
    assert all(angle_deg(a, truth.demos["orient_01"].surface_normal) > RIVAL_DEG for a in alts)
    write_constraints(tmp_path / "c.h5", cs)  # stored with the checks: the same after a reload
    back = kept_alternatives(_demo(read_constraints(tmp_path / "c.h5"), "orient_01").estimate)
    assert np.allclose(np.array(back), np.array(alts))
    # the policy learned from the other five, as fit_policy's consistency fits do
    others = steps.fit_policy(cs, robot=robot, regressors="wiping", max_models=200, exclude=["orient_01"]).policy
    phi_a, _ = constraint_regressors(tool_states(robot, d.q), d.q, "flat")
    centre, radius = np.tile(d.circle.centre, (len(d.q), 1)), np.full(len(d.q), d.circle.radius)
    pi_hat = others.predict(d.q, centre=centre, radius=radius)
    own = alternative_residuals(d.u, phi_a, [d.estimate.surface.normal], pi_hat)[0]
    assert own == pytest.approx(projected_residual(d.estimate.ns_u, d.estimate.N, pi_hat), rel=0.05)
    assert min(alternative_residuals(d.u, phi_a, alts, pi_hat)) > FACTOR * own
    # a wrong Ñ whose other normal is the right one: that one is the more consistent
    wrong = np.cross(d.estimate.surface.normal, np.eye(3)[0])
    rho_wrong, rho_right = alternative_residuals(d.u, phi_a, [wrong / np.linalg.norm(wrong), d.estimate.surface.normal], pi_hat)
    assert rho_right * FACTOR < rho_wrong


def test_fit_takes_back_a_right_normal_above_the_bar_and_not_a_wrong_one(robot, noisy):
    """orient_01 with more null-space motion than the others' policy predicts (u += Ñ ξ, ξ white,
    0.3 × the mean ‖ns_ũ‖): its ρ is above the bar though its Ñ is right — what a demonstration
    far from the others' postures meets, where π̃ extrapolates. It is learned from because the
    others' policy rejects its halves' other normal; with a wrong Ñ (90° off, its estimate's
    normal as the other normal) it is left out."""
    truth, cs = noisy
    cs = copy.deepcopy(cs)
    d = _demo(cs, "orient_01")
    xi = 0.3 * np.linalg.norm(d.estimate.ns_u, axis=1).mean() * np.random.default_rng(0).standard_normal(d.u.shape)
    extra = np.einsum("kij,kj->ki", d.estimate.N, xi)
    d.u, d.estimate.ns_u = d.u + extra, d.estimate.ns_u + extra
    with pytest.warns(UserWarning, match=r"whose other normals \(their halves', their rival's\) the policy the others teach "
                                         r"rejects \(orient_01: ρ = (\S+), the other normals ≥ (\S+), over 3× as much\)") as rec:
        res = steps.fit_policy(cs, robot=robot, regressors="wiping", max_models=200)
    assert "orient_01" in res.train and "orient_01" not in res.left_out
    assert not any("orient_01: ρ" in str(w.message) and "≤" in str(w.message) for w in rec)  # not within the bar
    right = d.estimate.surface.normal.copy()
    _wrong_normal(robot, d)
    d.estimate.checks["surface"]["alternatives"] = [right.tolist()]
    assert np.abs(d.estimate.N - truth.demos["orient_01"].N).max() > 0.1
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = steps.fit_policy(cs, robot=robot, regressors="wiping", max_models=200)
    assert "orient_01" not in res.train and res.left_out == {"orient_01": fd.UNDETERMINED}


def _demo(cs, name):
    return next(d for d in cs.demos if d.name == name)


@pytest.mark.parametrize("settings", [{"posture_prior": "pull", "slope_ridge": 1e-3}, {"slope_ridge": 0.1}])
def test_the_check_does_not_depend_on_the_policy_settings(robot, protocol, settings):
    """The consistency check compares ρ with bars calibrated under its own settings: the user's fit settings
    (stronger ridges, the posture prior) change the policy that is written, not which demonstrations agree."""
    truth, cs = protocol
    cs = copy.deepcopy(cs)
    _wrong_normal(robot, cs.demos[2])
    with pytest.warns(UserWarning, match=r"leaving out 1 of 6 training demonstrations whose constraint disagrees"):
        res = fit_policy(cs, robot=robot, regressors="wiping", max_models=200, **settings)
    assert res.left_out == {"orient_02": fd.INCONSISTENT}
    for key, value in settings.items():  # the policy written is the user's
        assert getattr(res.policy, key) == value
