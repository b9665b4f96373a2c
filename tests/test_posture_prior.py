"""Issue 12: the posture prior (``posture_prior="pull"``).

The global model's posture gains are pulled towards −g·I, g the rate of the restricted model "one
pull towards a rest posture" fitted on the same normal equations, instead of towards zero.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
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


def _projectors(rng: np.random.Generator, k: int, rank: int) -> np.ndarray:
    """k random orthogonal projectors of rank ``rank`` (n × n): a constraint's null space per sample."""
    a = rng.standard_normal((k, N, rank))
    qr = np.linalg.qr(a)[0]
    return np.einsum("kir,kjr->kij", qr, qr)


def _global_system(q: np.ndarray, y: np.ndarray, proj: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """The global model's normal equations (weight 1 on every sample) for Ψ = [qᵀ 1] ⊗ I."""
    psi: FactoredPsi = psi_factors("linear-no-circle")(_features(q))
    r = psi.project(proj)
    gram, rhs = normal_equations(r, y, np.ones((q.shape[0], 1)))
    return gram[0], rhs[0]


def _features(q: np.ndarray):  # the linear-no-circle family reads only q
    from lwcpl_cli.regressors import PolicyFeatures

    return PolicyFeatures(q=q, states=None, centre=None, radius=None)  # type: ignore[arg-type]


@pytest.mark.parametrize("projected", [False, True])
def test_pull_gains_are_the_rate_of_a_truth_in_the_restricted_family(projected: bool) -> None:
    """π = −g (q − q₀): the restricted fit gives −g on the diagonal of the gains, 0 elsewhere, exactly,
    whether π is seen whole or only through rank-4 null-space projectors."""
    rng = np.random.default_rng(4)
    k, g = 600, 0.37
    q0 = rng.uniform(-1, 1, N)
    q = q0 + rng.uniform(-0.3, 0.3, (k, N))
    pi = -g * (q - q0)
    proj = _projectors(rng, k, 4) if projected else None
    y = pi if proj is None else np.einsum("kij,kj->ki", proj, pi)
    gram, rhs = _global_system(q, y, proj)
    prior = posture_pull_gains(gram, rhs, "linear-no-circle", N)
    mask = slope_columns("linear-no-circle", N)
    gains = prior[mask].reshape(N, N)
    np.testing.assert_allclose(np.diag(gains), -g, rtol=1e-6)
    assert np.abs(gains - np.diag(np.diag(gains))).max() == 0.0
    assert np.abs(prior[~mask]).max() == 0.0  # the intercepts are not part of the prior mean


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
    proj = _projectors(rng, k, 5)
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
    with pytest.raises(UsageError, match=r"unknown posture_prior 'towards'; expected one of zero, pull"):
        LocallyWeightedPolicy(None, posture_prior="towards").check_params()  # type: ignore[arg-type]


def test_cli_rejects_an_unknown_posture_prior_with_exit_2(tmp_path: Path) -> None:
    res = CliRunner().invoke(app, ["fit-policy", str(tmp_path / "missing.h5"), "-o", str(tmp_path / "p.h5"),
                                   "--posture-prior", "towards"])
    assert res.exit_code == 2
    assert res.output == "lwcpl: error: unknown --posture-prior 'towards'; expected one of zero, pull\n"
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
    assert res.output == "lwcpl: error: unknown --posture-prior 'towards'; expected one of zero, pull\n"
    assert not out.exists()
