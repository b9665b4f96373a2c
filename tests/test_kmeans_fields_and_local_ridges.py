"""Issue 12, third session: receptive fields by k-means with widths from the data, and a ridge per
local model (both off by default)."""

import warnings

import numpy as np
import pytest

from lwcpl_cli.errors import UsageError
from lwcpl_cli.locally_weighted import (
    LocallyWeightedPolicy,
    ReceptiveFields,
    kmeans_receptive_fields,
    local_ridges,
)

pytestmark = pytest.mark.filterwarnings("ignore:receptive fields reach a coverage")

MEANS = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]])
SPREADS = np.array([[0.3, 0.1], [0.2, 0.4], [0.5, 0.25]])


def _clusters(n=200, seed=0):
    """Three far-apart Gaussian clusters in 2-D with known means and per-axis spreads."""
    rng = np.random.default_rng(seed)
    q = np.vstack([m + s * rng.standard_normal((n, 2)) for m, s in zip(MEANS, SPREADS, strict=True)])
    labels = np.repeat(np.arange(3), n)
    return q, labels


def _order(centres):
    """Indices putting ``centres`` in MEANS' order (nearest mean)."""
    return np.argmin(((centres[None, :, :] - MEANS[:, None, :]) ** 2).sum(axis=2), axis=1)


def test_kmeans_spread_widths_are_each_clusters_rms_spread_times_width():
    q, labels = _clusters()
    f = kmeans_receptive_fields(q, models=3, widths="spread", width=2.0, seed=1)
    idx = _order(f.centres)
    assert sorted(idx) == [0, 1, 2]
    # RMS distance to the centre per joint = the members' standard deviation (ddof 0), floored at half
    # the median over clusters (binding here for cluster 0's second joint: 0.1 against 0.5 · 0.25)
    std = np.array([q[labels == c].std(axis=0) for c in range(3)])
    floor = 0.5 * np.median(std, axis=0)
    assert (std[0, 1] < floor[1]) and (std[:, 0] > floor[0]).all()
    for c in range(3):
        np.testing.assert_allclose(f.centres[idx[c]], q[labels == c].mean(axis=0), atol=1e-9)
        np.testing.assert_allclose(f.widths[idx[c]], 2.0 * np.maximum(std[c], floor), rtol=1e-9)


def test_kmeans_spread_floors_a_single_sample_cluster_at_half_the_median_spread():
    q, labels = _clusters(n=50)
    q = np.vstack([q, [[30.0, 30.0]]])  # a cluster of one sample: no spread of its own
    f = kmeans_receptive_fields(q, models=4, widths="spread", width=1.0, seed=0)
    lone = int(np.argmin(np.linalg.norm(f.centres - [30.0, 30.0], axis=1)))
    np.testing.assert_allclose(f.centres[lone], [30.0, 30.0])
    spreads = np.array([q[:-1][labels == c].std(axis=0) for c in range(3)] + [[0.0, 0.0]])
    np.testing.assert_allclose(f.widths[lone], 0.5 * np.median(spreads, axis=0), rtol=1e-9)


def test_kmeans_nearest_widths_are_half_the_nearest_centre_distance_in_standardised_joints():
    q, _ = _clusters()
    f = kmeans_receptive_fields(q, models=3, widths="nearest", width=2.0, seed=1)
    idx = _order(f.centres)
    scale = q.std(axis=0)
    z = MEANS / scale
    # standardised distances between the true means (the k-means centres to ≈ 1e-2 of a cluster's spread)
    d = np.linalg.norm(z[:, None] - z[None], axis=2) + np.diag([np.inf] * 3)
    for c in range(3):
        np.testing.assert_allclose(f.widths[idx[c]], 0.5 * 2.0 * d[c].min() * scale, rtol=2e-2)
    # and exactly from the fitted centres
    zc = f.centres / scale
    dc = np.linalg.norm(zc[:, None] - zc[None], axis=2) + np.diag([np.inf] * 3)
    np.testing.assert_allclose(f.widths, dc.min(axis=1)[:, None] * scale[None, :], rtol=1e-12)


@pytest.mark.parametrize(("kw", "msg"), [({"widths": "wide"}, "unknown kmeans widths"),
                                         ({"models": 0}, "models ≥ 1"), ({"width": 0.0}, "width > 0")])
def test_kmeans_fields_reject_bad_settings(kw, msg):
    q, _ = _clusters(n=20)
    with pytest.raises(UsageError, match=msg):
        kmeans_receptive_fields(q, **{"models": 3, **kw})


def _grams(seed=0, m=4, p=5):
    rng = np.random.default_rng(seed)
    a = rng.standard_normal((m, 3 * p, p)) * np.array([1.0, 1.0, 1.0, 1e-3, 1e-4])  # two weak directions
    return np.einsum("mki,mkj->mij", a, a)


def test_condition_ridge_is_the_least_that_bounds_the_eigenvalue_ratio():
    g = _grams()
    ev0 = np.linalg.eigvalsh(g)
    lam = local_ridges(g, np.ones(4), 1e-3, "condition")
    ev = np.linalg.eigvalsh(g + lam[:, None, None] * np.eye(5))
    np.testing.assert_allclose(ev[:, 0] / ev[:, -1], 1e-3, rtol=1e-9)  # binding: exactly the bound
    assert (ev0[:, 0] / ev0[:, -1] < 1e-3).all()
    # a model already better conditioned than the bound gets no ridge
    assert local_ridges(np.eye(5)[None] * [1.0, 2, 2, 2, 2], np.ones(1), 0.1, "condition")[0] == 0.0


def test_count_ridge_scales_the_relative_ridge_by_the_median_weight_over_the_models():
    g = _grams()
    sums = np.array([1.0, 2.0, 4.0, 8.0])
    rel = 1e-2 * np.trace(g, axis1=1, axis2=2) / 5
    np.testing.assert_allclose(local_ridges(g, sums, 1e-2, "fit"), rel, rtol=1e-9)
    np.testing.assert_allclose(local_ridges(g, sums, 1e-2, "count"), rel * 3.0 / sums, rtol=1e-9)


def _problem(robot, n=300, seed=0):
    rng = np.random.default_rng(seed)
    q = 0.5 * (robot.lower + robot.upper) + 0.2 * rng.standard_normal((n, 7))
    y = rng.standard_normal((n, 7))
    fields = ReceptiveFields(q[[0, n // 3, 2 * n // 3]], np.full((3, 7), 0.3))
    return q, y, fields


@pytest.mark.parametrize(("mode", "ridge"), [("count", 1e-2), ("condition", 1e-3)])
def test_per_model_ridge_solves_each_models_own_ridge_regression(robot, mode, ridge):
    q, y, fields = _problem(robot)
    pol = LocallyWeightedPolicy(robot, method="dpl", regressors="linear-no-circle", fields=fields, ridge=ridge,
                                ridge_per_model=mode, slope_ridge=0.0, ridge_target="zero")
    pol.fit(q, y)
    psi = pol._psi(q, None, None, None, None)
    w = fields.weights(q)
    sums = w.sum(axis=0)
    for m in range(3):  # independent: each model's weighted least squares with its own λ_m, by numpy
        g = np.einsum("k,kni,knj->ij", w[:, m], psi, psi)
        r = np.einsum("k,kni,kn->i", w[:, m], psi, y)
        ev = np.linalg.eigvalsh(g)
        lam = (ridge * np.trace(g) / g.shape[0] * np.median(sums) / sums[m] if mode == "count"
               else max(0.0, (ridge * ev[-1] - ev[0]) / (1 - ridge)))
        b = np.linalg.solve(g + lam * np.eye(g.shape[0]), r)
        np.testing.assert_allclose(pol.params_[m], b, rtol=1e-6, atol=1e-9 * np.abs(b).max())


def test_a_large_per_model_ridge_pulls_every_local_model_to_the_global_one(robot):
    q, y, fields = _problem(robot)
    kw = {"method": "dpl", "regressors": "linear-no-circle", "fields": fields, "ridge_target": "global"}
    for mode, ridge in (("count", 1e8), ("condition", 1 - 1e-12)):
        pol = LocallyWeightedPolicy(robot, ridge=ridge, ridge_per_model=mode, **kw).fit(q, y)
        np.testing.assert_allclose(pol.params_, np.broadcast_to(pol.global_params_, pol.params_.shape),
                                   rtol=1e-5, atol=1e-7)


def test_defaults_are_unchanged_by_the_new_options(robot):
    q, y, fields = _problem(robot)
    kw = {"method": "dpl", "regressors": "linear-no-circle", "fields": fields, "ridge": 1e-3}
    a = LocallyWeightedPolicy(robot, **kw).fit(q, y)
    b = LocallyWeightedPolicy(robot, ridge_per_model="fit", placement="grow", **kw).fit(q, y)
    np.testing.assert_array_equal(a.params_, b.params_)
    # "count" with equal summed weights is the one relative ridge of "fit"
    even = ReceptiveFields(np.repeat(q[:1], 2, axis=0), np.full((2, 7), 0.3))
    c = LocallyWeightedPolicy(robot, **{**kw, "fields": even}).fit(q, y)
    d = LocallyWeightedPolicy(robot, ridge_per_model="count", **{**kw, "fields": even}).fit(q, y)
    np.testing.assert_allclose(d.params_, c.params_, rtol=1e-9)


def test_kmeans_placement_in_the_policy_uses_max_models_centres(robot):
    q, y, _ = _problem(robot)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # k-means does not grow to min_weight: the fit says so
        pol = LocallyWeightedPolicy(robot, method="dpl", regressors="linear-no-circle", max_models=12,
                                    placement="kmeans-nearest").fit(q, y)
    ref = kmeans_receptive_fields(q, models=12, widths="nearest", width=2.0, seed=0)
    np.testing.assert_array_equal(pol.fields_.centres, ref.centres)
    np.testing.assert_array_equal(pol.fields_.widths, ref.widths)


@pytest.mark.parametrize(("kw", "msg", "param"), [
    ({"placement": "grid"}, "^unknown placement 'grid'", "placement"),
    ({"ridge_per_model": "each"}, "^unknown ridge_per_model 'each'", "ridge_per_model"),
    ({"ridge_per_model": "condition", "ridge": 1.0}, "^ridge_per_model condition needs ridge < 1", "ridge"),
])
def test_new_options_are_checked(robot, kw, msg, param):
    q, y, fields = _problem(robot, n=50)
    with pytest.raises(UsageError, match=msg) as exc:
        LocallyWeightedPolicy(robot, method="dpl", regressors="linear-no-circle", fields=fields, **kw).fit(q, y)
    assert exc.value.params == (param,)


def test_policy_artifact_keeps_the_new_settings_and_reads_old_files_as_the_defaults(robot, tmp_path):
    import h5py

    from lwcpl_cli.artifacts.policy import read_policy, write_policy

    q, y, fields = _problem(robot)
    pol = LocallyWeightedPolicy(robot, method="dpl", regressors="linear-no-circle", fields=fields, ridge=1e-2,
                                ridge_per_model="count", placement="kmeans-nearest").fit(q, y)
    write_policy(tmp_path / "p.h5", pol)
    back = read_policy(tmp_path / "p.h5")
    assert (back.placement, back.ridge_per_model) == ("kmeans-nearest", "count")
    np.testing.assert_array_equal(back.predict(q[:5]), pol.predict(q[:5]))
    with h5py.File(tmp_path / "p.h5", "r+") as f:  # a policy written before the two settings existed
        del f.attrs["placement"], f.attrs["ridge_per_model"]
    old = read_policy(tmp_path / "p.h5")
    assert (old.placement, old.ridge_per_model) == ("grow", "fit")
    with h5py.File(tmp_path / "p.h5", "r+") as f:
        f.attrs["placement"] = 3
    from lwcpl_cli.errors import ArtifactError

    with pytest.raises(ArtifactError, match="attribute 'placement' is 3, not a name"):
        read_policy(tmp_path / "p.h5")
