import numpy as np
import pytest

from lwcpl_cli.metrics import ncce, ncpe, nupe, observed_metrics, policy_variance


def _loop_reference(pi, ns, n, pi_hat):
    k = len(pi)
    var = sum(np.var(pi[:, j]) for j in range(pi.shape[1]))
    upe = sum(np.sum((pi[i] - pi_hat[i]) ** 2) for i in range(k)) / (k * var)
    cpe = sum(np.sum((ns[i] - n[i] @ pi_hat[i]) ** 2) for i in range(k)) / (k * var)
    cce = sum(np.sum((ns[i] - np.outer(ns[i], ns[i]) / (ns[i] @ ns[i]) @ pi_hat[i]) ** 2) for i in range(k)) / (k * var)
    return upe, cpe, cce


def test_metrics_match_table_ii_written_as_loops():
    rng = np.random.default_rng(0)
    k, n = 50, 7
    pi, pi_hat = rng.normal(size=(k, n)), rng.normal(size=(k, n))
    a = rng.normal(size=(k, 3, n))
    proj = np.eye(n) - np.linalg.pinv(a) @ a
    ns = np.einsum("kij,kj->ki", proj, pi)
    upe, cpe, cce = _loop_reference(pi, ns, proj, pi_hat)
    np.testing.assert_allclose([nupe(pi, pi_hat), ncpe(ns, proj, pi_hat, pi), ncce(ns, pi_hat, pi)], [upe, cpe, cce], rtol=1e-12)


def test_perfect_policy_scores_zero_and_zero_policy_scores_mean_square_over_variance():
    rng = np.random.default_rng(1)
    pi = rng.normal(size=(40, 3)) + 2.0
    assert nupe(pi, pi) == 0.0
    np.testing.assert_allclose(nupe(pi, np.zeros_like(pi)), np.mean(np.sum(pi**2, axis=1)) / policy_variance(pi))


def test_observed_metrics_vanish_when_the_policy_explains_the_null_space_motion():
    rng = np.random.default_rng(2)
    pi = rng.normal(size=(30, 7))
    a = rng.normal(size=(30, 3, 7))
    proj = np.eye(7) - np.linalg.pinv(a) @ a
    ns = np.einsum("kij,kj->ki", proj, pi)
    m = observed_metrics(ns, proj, pi)
    assert m["obs_nCPE"] < 1e-20 and m["obs_nCCE"] < 1e-20


def test_evaluate_gates_live_in_the_library() -> None:
    from lwcpl_cli.cli.common import cli_message
    from lwcpl_cli.errors import UsageError
    from lwcpl_cli.metrics import failed_gates

    pooled = {"nUPE": 0.2, "nCPE": 0.01, "nCCE": float("nan"), "obs_nCPE": 0.03}
    failed = failed_gates(pooled, {"max_nupe": 0.1, "max_ncpe": 0.05, "max_ncce": None, "max_obs_ncpe": 0.5})
    # nUPE exceeds its limit; nCPE and obs_nCPE are within theirs, but a NaN metric fails every gate
    assert list(failed) == ["max_nupe", "max_ncpe", "max_obs_ncpe"]
    assert failed["max_nupe"] == "nUPE = 0.2 exceeds max_nupe 0.1"
    assert cli_message(failed["max_ncpe"], tuple(failed)) == "nCPE = 0.01 is within --max-ncpe 0.05, but nCCE is not a finite number"
    assert failed_gates({"nUPE": 0.05, "obs_nCPE": 0.1}, {"max_nupe": 0.1, "max_obs_ncpe": 0.2}) == {}
    assert failed_gates({"obs_nCPE": float("inf")}, {"max_obs_ncpe": 1.0}) == {
        "max_obs_ncpe": "obs_nCPE is inf (not a finite number), which fails max_obs_ncpe 1"}
    with pytest.raises(UsageError, match="max_nupe needs nUPE, which needs ground truth"):
        failed_gates({"obs_nCPE": 0.1}, {"max_nupe": 0.1})
