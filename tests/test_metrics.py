import numpy as np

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
