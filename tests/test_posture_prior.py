"""Issue 12: the posture prior (``posture_prior="pull"``).

The global model's posture gains are pulled towards −g·I, g the rate of the restricted model "one
pull towards a rest posture" fitted on the same normal equations, instead of towards zero.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import posture_features, random_projectors
from typer.testing import CliRunner

from lwcpl_cli.artifacts.policy import read_policy, write_policy
from lwcpl_cli.cli.app import app
from lwcpl_cli.errors import UsageError
from lwcpl_cli.locally_weighted import (
    LocallyWeightedPolicy,
    ReceptiveFields,
    normal_equations,
    posture_pull_gains,
    slope_columns,
)
from lwcpl_cli.regressors import FactoredPsi, psi_factors

N = 7


def _global_system(q: np.ndarray, y: np.ndarray, proj: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """The global model's normal equations (weight 1 on every sample) for Ψ = [qᵀ 1] ⊗ I."""
    psi: FactoredPsi = psi_factors("linear-no-circle")(_features(q))
    r = psi.project(proj)
    gram, rhs = normal_equations(r, y, np.ones((q.shape[0], 1)))
    return gram[0], rhs[0]


def _features(q: np.ndarray):  # the linear-no-circle family reads only q
    from lwcpl_cli.regressors import PolicyFeatures

    return PolicyFeatures(q=q, states=None, centre=None, radius=None)  # type: ignore[arg-type]


FAMILIES = ("linear-no-circle", "linear", "wiping", "wiping-tilt", "wiping-radius", "wiping-tilt-radius")


@pytest.fixture(scope="module")
def features(robot):
    """Random postures about home with their tool states, and a circle context per sample."""
    return posture_features(robot, 4, 500)


@pytest.mark.parametrize("family", FAMILIES)
@pytest.mark.parametrize("projected", [False, True])
def test_pull_gains_are_the_rate_of_a_truth_in_the_restricted_family(features, family: str, projected: bool) -> None:
    """A truth whose posture gains are −g·I (every other parameter random): the restricted fit gives
    −g on the gains' diagonal, 0 elsewhere, for every regressor family, whether π is seen whole or
    only through rank-4 null-space projectors; and on data from outside the family it is the
    brute-force least-squares fit of the restricted model."""
    rng = np.random.default_rng(5)
    psi = psi_factors(family)(features)
    k, n, p = psi.shape
    mask = slope_columns(family, n)
    diagonal = np.flatnonzero(mask)[:: n + 1]
    b = rng.normal(0, 1, p)
    b[mask], b[diagonal] = 0.0, -0.37
    proj = random_projectors(rng, k, 4) if projected else None
    r = psi.project(proj)
    dense = r.dense()
    y = np.einsum("kip,p->ki", dense, b)
    gram, rhs = normal_equations(r, y, np.ones((k, 1)))
    prior = posture_pull_gains(gram[0], rhs[0], family, n)
    gains = prior[mask].reshape(n, n)
    np.testing.assert_allclose(np.diag(gains), -0.37, rtol=1e-6)
    assert np.abs(gains - np.diag(np.diag(gains))).max() == 0.0 and np.abs(prior[~mask]).max() == 0.0
    # outside the family: the restricted least squares, solved directly on the samples
    y = rng.normal(0, 0.1, (k, n)) if proj is None else np.einsum("kij,kj->ki", proj, rng.normal(0, 0.1, (k, n)))
    x = np.concatenate([dense[:, :, ~mask], -dense[:, :, diagonal].sum(axis=2, keepdims=True)], axis=2)
    rate = np.linalg.lstsq(x.reshape(k * n, -1), y.reshape(-1), rcond=None)[0][-1]
    gram, rhs = normal_equations(r, y, np.ones((k, 1)))
    # the restricted solve carries the global model's relative ridge (1e-8 of the mean diagonal), which
    # moves g of the worst-conditioned family (wiping-tilt under projection) by up to 2e-5 relative
    np.testing.assert_allclose(-posture_pull_gains(gram[0], rhs[0], family, n)[diagonal], max(rate, 0.0),
                               rtol=1e-4, atol=1e-12)


def test_a_push_gives_the_zero_prior() -> None:
    """Data that push away from the rest posture (g < 0) give the zero prior, not a push."""
    rng = np.random.default_rng(8)
    q = rng.uniform(-0.3, 0.3, (400, N))
    gram, rhs = _global_system(q, 0.4 * q, None)
    assert np.abs(posture_pull_gains(gram, rhs, "linear-no-circle", N)).max() == 0.0


def test_pull_gains_of_a_per_joint_truth_are_its_weighted_mean_rate() -> None:
    """A truth outside the restricted family (a rate per joint) gives one rate between the joints' own."""
    rng = np.random.default_rng(5)
    k = 800
    rates = np.linspace(0.2, 0.8, N)
    q = rng.uniform(-0.3, 0.3, (k, N))
    gram, rhs = _global_system(q, -rates * q, None)
    rate = -np.diag(posture_pull_gains(gram, rhs, "linear-no-circle", N)[slope_columns("linear-no-circle", N)]
                    .reshape(N, N))[0]
    assert rates.min() < rate < rates.max()
    np.testing.assert_allclose(rate, np.sum(rates * np.var(q, axis=0)) / np.sum(np.var(q, axis=0)), rtol=0.05)


def test_unobserved_gains_go_to_the_fitted_rate_not_to_zero(robot) -> None:
    """A joint the data never move: with the pull prior its gain becomes −g, the rate every other joint
    shows; with the zero prior it becomes 0 (what issue 12's ridge did)."""
    rng = np.random.default_rng(6)
    k, g = 900, 0.5
    q = rng.uniform(-0.3, 0.3, (k, N))
    q[:, 6] = 0.01  # held still: its column of gains is not determined by the data
    proj = random_projectors(rng, k, 5)
    y = np.einsum("kij,kj->ki", proj, -g * q)
    fields = ReceptiveFields(np.zeros((1, N)), np.full((1, N), 10.0))
    mask = slope_columns("linear-no-circle", N)
    got = {}
    for prior in ("zero", "pull"):
        pol = LocallyWeightedPolicy(robot, method="lwcpl", regressors="linear-no-circle", fields=fields,
                                    slope_ridge=1e-5, posture_prior=prior)
        pol.fit(q, y, proj)
        got[prior] = pol.params_[0][mask].reshape(N, N)  # rows: q_j, columns: joints
    assert abs(got["zero"][6, 6]) < 0.02
    np.testing.assert_allclose(got["pull"][6, 6], -g, atol=0.02)
    for prior in ("zero", "pull"):  # the observed gains are the data's either way
        np.testing.assert_allclose(np.diag(got[prior])[:6], -g, atol=1e-3)


def test_unknown_posture_prior_is_a_usage_error() -> None:
    with pytest.raises(UsageError, match=r"unknown posture_prior 'towards'; expected one of zero, pull, pull-hidden"):
        LocallyWeightedPolicy(None, posture_prior="towards").check_params()  # type: ignore[arg-type]
    # without a global model the prior would have nothing to act on: said, not silently ignored
    with pytest.raises(UsageError, match=r"posture_prior 'pull' acts through the global model"):
        LocallyWeightedPolicy(None, posture_prior="pull", ridge_target="zero").check_params()  # type: ignore[arg-type]
    LocallyWeightedPolicy(None, posture_prior="pull", ridge_target="zero", prior_weight=0.01).check_params()  # type: ignore[arg-type]


def test_the_consistency_check_settings_are_the_calibration_ones() -> None:
    """The check's bars were calibrated with the library's defaults of issue 17's sessions. Since the
    default posture prior became ``pull-hidden`` (issue 12, session 8) the check keeps the zero prior
    it was calibrated with, on purpose, and the default fit refits with the run's settings; so does the
    measured context radius since the latent one became the default (session 9); every other setting is
    still the library's default."""
    import inspect

    from lwcpl_cli.consistency import CHECK_SETTINGS

    sig = inspect.signature(LocallyWeightedPolicy.__init__)
    defaults = {k: sig.parameters[k].default for k in CHECK_SETTINGS}
    assert defaults["posture_prior"] == "pull-hidden" and defaults["context_radius"] == "latent"
    assert CHECK_SETTINGS == {**defaults, "posture_prior": "zero", "context_radius": "measured"}


def test_cli_rejects_an_unknown_posture_prior_with_exit_2(tmp_path: Path) -> None:
    res = CliRunner().invoke(app, ["fit-policy", str(tmp_path / "missing.h5"), "-o", str(tmp_path / "p.h5"),
                                   "--posture-prior", "towards"])
    assert res.exit_code == 2
    assert res.output == "lwcpl: error: unknown --posture-prior 'towards'; expected one of zero, pull, pull-hidden\n"
    assert not (tmp_path / "p.h5").exists()


def test_posture_prior_round_trips_and_old_policies_read_as_zero(tmp_path: Path, robot) -> None:
    import h5py

    rng = np.random.default_rng(7)
    q = rng.uniform(-0.3, 0.3, (300, N))
    pol = LocallyWeightedPolicy(robot, method="dpl", regressors="linear-no-circle", max_models=5, initial_models=3, min_weight=0.01,
                                posture_prior="pull").fit(q, -0.5 * q)
    path = tmp_path / "policy.h5"
    write_policy(path, pol)
    back = read_policy(path)
    assert back.posture_prior == "pull"
    np.testing.assert_array_equal(back.predict(q), pol.predict(q))
    with h5py.File(path, "a") as f:  # a policy written before the setting existed
        del f.attrs["posture_prior"]
    assert read_policy(path).posture_prior == "zero"


def test_benchmark_scores_with_the_asked_prior_and_ridge(robot) -> None:
    """run_benchmark's Table I cell equals a fit made directly with the same data and settings, and differs
    from the default's."""
    import warnings

    from lwcpl_cli.bench import trials as T
    from lwcpl_cli.bench.runner import run_benchmark
    from lwcpl_cli.metrics import truth_metrics
    from lwcpl_cli.synth.protocol import ProtocolConfig, observe, simulate_protocol

    asked = T.TrialSettings(ncs=(8,), estimators=("closed-form",), posture_prior="pull", slope_ridge=1e-3)
    rows = {s: run_benchmark(1, settings=s, parts=("table1",)).raw["table1"]
            for s in (asked, T.TrialSettings(ncs=(8,), estimators=("closed-form",)))}
    cell = {s: next(r for r in rs if (r["method"], r["regressors"]) == ("lwcpl", "wiping")) for s, rs in rows.items()}
    seed = T.trial_seed(0, 0, 8)
    truth = simulate_protocol(robot, ProtocolConfig(orientations=8), seed)
    ds = observe(truth, 0.0, seed)
    train_names, test_names = T.split_orientations(list(truth.demos), np.random.default_rng(seed))
    tr = T.training_data(robot, ds, train_names, "closed-form")
    test = T.held_out_truth(truth, test_names)
    fields = T.fit_receptive_fields(tr.q, min_weight=0.7, max_models=50, seed=seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pol = LocallyWeightedPolicy(robot, regressors="wiping", max_models=50, fields=fields, seed=seed,
                                    posture_prior="pull", slope_ridge=1e-3).fit(tr.q, tr.ns, tr.N, centre=tr.centre,
                                                                                 radius=tr.radius)
    want = truth_metrics(test["pi"], test["ns"], test["N"], pol.predict(test["q"], centre=test["centre"],
                                                                        radius=test["radius"]))["nUPE"]
    assert cell[asked]["nUPE"] == pytest.approx(want, rel=1e-9)
    assert abs(cell[asked]["nUPE"] - [c for s, c in cell.items() if s is not asked][0]["nUPE"]) > 1e-6


def test_benchmark_rejects_a_bad_prior_before_any_folder(tmp_path: Path) -> None:
    out = tmp_path / "bench"
    res = CliRunner().invoke(app, ["benchmark", "--trials", "1", "--parts", "table1", "-o", str(out),
                                   "--posture-prior", "towards"])
    assert res.exit_code == 2
    assert res.output == "lwcpl: error: unknown --posture-prior 'towards'; expected one of zero, pull, pull-hidden\n"
    assert not out.exists()


def test_cli_refuses_the_pull_prior_without_a_global_model(tmp_path: Path) -> None:
    res = CliRunner().invoke(app, ["fit-policy", str(tmp_path / "missing.h5"), "-o", str(tmp_path / "p.h5"),
                                   "--posture-prior", "pull", "--ridge-target", "zero"])
    assert res.exit_code == 2
    assert res.output == ("lwcpl: error: --posture-prior 'pull' acts through the global model, which is fitted only "
                          "with --ridge-target 'global' or --prior-weight > 0\n")
    assert not (tmp_path / "p.h5").exists()
