"""Each training circle's context radius as a latent (``context_radius="latent"``, lwcpl_cli.context_radius).

Data made from the regressor family itself, with each circle's true radius known and its "measured" radius
off by a few per cent (as a demonstrator's drawn circle is off the asked one), observed through random
rank-4 projectors: the fixed effects must give back the true radii, and the rank-two update of the normal
equations must equal a fit made at those radii."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import random_projectors

from lwcpl_cli.context_radius import circle_groups
from lwcpl_cli.kinematics import tool_states
from lwcpl_cli.locally_weighted import LocallyWeightedPolicy, ReceptiveFields, slope_columns
from lwcpl_cli.regressors import PolicyFeatures, psi_factors

HOME = np.array([0.0, 0.6, 0.0, -1.4, 0.0, 1.1, 0.0])


def circles_data(robot, family: str, gain: float, *, seed: int = 3, circles: int = 5, per: int = 120,
                 offsets: tuple[float, ...] = (0.06, -0.08, 0.03, -0.02, 0.09)):
    """Postures around home in ``circles`` groups, each with one circle (centre near its tools, true radius
    3–7 cm); y = P Ψ(true radii) b with circle gain ``gain``; the measured radii are the true ones × (1 + offset)."""
    rng = np.random.default_rng(seed)
    q = HOME + rng.uniform(-0.3, 0.3, (circles * per, 7))
    st = tool_states(robot, q)
    groups = np.repeat(np.arange(circles), per)
    centres = np.array([st.position[groups == g].mean(axis=0) for g in range(circles)]) + rng.normal(0, 0.01, (circles, 3))
    true = rng.uniform(0.03, 0.07, circles)
    centre, radius = centres[groups], true[groups]
    psi = psi_factors(family)(PolicyFeatures(q=q, states=st, centre=centre, radius=radius))
    p = psi.shape[2]
    b = rng.normal(0, 1, p)
    b[:2] = (3.0, gain)
    mask = slope_columns(family, 7)
    b[mask] = 0.0
    b[np.flatnonzero(mask)[:: 8]] = -0.5
    proj = random_projectors(rng, q.shape[0], 4)
    y = np.einsum("kip,p->ki", psi.project(proj).dense(), b)
    measured = (true * (1 + np.asarray(offsets[:circles])))[groups]
    return {"q": q, "states": st, "centre": centre, "true": true, "measured": measured, "y": y, "proj": proj, "b": b,
            "true_k": radius}


def true_of(d, table: np.ndarray) -> np.ndarray:
    """The true radius of each row of a policy's context_radii_ (matched by its measured radius)."""
    by_measured = {round(m, 12): t for m, t in zip(d["measured"], d["true_k"], strict=True)}
    return np.array([by_measured[round(m, 12)] for m in table[:, 3]])


def one_field(q: np.ndarray) -> ReceptiveFields:
    return ReceptiveFields(q.mean(axis=0, keepdims=True), np.full((1, q.shape[1]), 100.0))


def fit(robot, d, **kw) -> LocallyWeightedPolicy:
    kw = {"regressors": "wiping", "fields": one_field(d["q"]), "slope_ridge": 0.0, **kw}
    return LocallyWeightedPolicy(robot, **kw).fit(d["q"], d["y"], d["proj"], centre=d["centre"],
                                                  radius=d["measured"], states=d["states"])


@pytest.mark.parametrize("family", ["wiping", "wiping-tilt"])
@pytest.mark.parametrize("prior", [{"posture_prior": "pull-hidden"}, {"posture_prior": "zero", "ridge_target": "zero"}])
def test_the_true_radii_of_data_from_the_family_come_back(robot, family: str, prior: dict) -> None:
    """With and without a global model among the fitted ones (the latter solves its own global normal equations)."""
    d = circles_data(robot, family, 8.0)
    pol = fit(robot, d, regressors=family, **prior)
    table = pol.context_radii_
    assert table.shape == (5, 5)
    order = np.argsort(table[:, 3])  # rows come sorted by circle; match them to the data's by measured radius
    want = np.sort(d["measured"][np.unique(d["measured"], return_index=True)[1]])
    assert np.allclose(table[order, 3], want, rtol=0, atol=1e-15)
    expect = true_of(d, table)
    assert np.abs(table[:, 4] - expect).max() < 1e-6 * expect.max()
    # and the policy is the truth's: its prediction at the true radii is the data's π
    truth = psi_factors(family)(PolicyFeatures(q=d["q"], states=d["states"], centre=d["centre"],
                                               radius=d["true_k"]))
    pred = pol.predict(d["q"], centre=d["centre"], radius=d["true_k"], states=d["states"])
    pi = np.einsum("kip,p->ki", truth.dense(), d["b"])
    assert np.abs(pred - pi).max() < 1e-5 * np.abs(pi).max()
    # measured radii taken as they are miss it
    meas = fit(robot, d, regressors=family, context_radius="measured", **prior)
    assert len(meas.context_radii_) == 0
    off = meas.predict(d["q"], centre=d["centre"], radius=d["true_k"], states=d["states"])
    assert np.abs(off - pi).max() > 1e-3 * np.abs(pi).max()


def test_radii_that_are_right_stay(robot) -> None:
    d = circles_data(robot, "wiping", 8.0, offsets=(0.0,) * 5)
    table = fit(robot, d).context_radii_
    assert np.abs(table[:, 4] - table[:, 3]).max() < 1e-6 * table[:, 3].max()  # the global ridge's 1e-8 bias


def test_the_update_is_a_fit_at_the_latent_radii(robot) -> None:
    """Noisy data, several fields, the library's defaults: the local models' normal equations moved by the
    rank-two update give the parameters a fit made directly at the estimated radii gives."""
    d = circles_data(robot, "wiping-tilt", 8.0)
    d["y"] = d["y"] + np.random.default_rng(5).normal(0, 0.05, d["y"].shape)
    lat = LocallyWeightedPolicy(robot, max_models=8, min_weight=0.2).fit(d["q"], d["y"], d["proj"], centre=d["centre"],
                                                          radius=d["measured"], states=d["states"])
    radius = np.array([lat.latent_radius(c, r) for c, r in zip(d["centre"], d["measured"], strict=True)])
    assert not np.allclose(radius, d["measured"])
    direct = LocallyWeightedPolicy(robot, max_models=8, min_weight=0.2, context_radius="measured", fields=lat.fields_).fit(
        d["q"], d["y"], d["proj"], centre=d["centre"], radius=radius, states=d["states"])
    assert np.abs(lat.params_ - direct.params_).max() < 1e-9 * np.abs(direct.params_).max()
    assert np.abs(lat.global_params_ - direct.global_params_).max() < 1e-9 * np.abs(direct.global_params_).max()


def test_without_a_circle_law_the_measured_radii_stand(robot) -> None:
    """A circle gain ≤ 0 has no radius to read: a warning, no estimate, the measured fit."""
    d = circles_data(robot, "wiping", -3.0)
    with pytest.warns(UserWarning, match="circle gain is not positive"):
        pol = fit(robot, d)
    assert len(pol.context_radii_) == 0
    meas = fit(robot, d, context_radius="measured")
    assert np.array_equal(pol.params_, meas.params_)


@pytest.mark.parametrize("family", ["linear", "wiping-radius", "wiping-tilt-radius"])
def test_families_without_a_lone_radius_gain_are_left_alone(robot, family: str) -> None:
    d = circles_data(robot, "wiping", 8.0)  # any targets: the question is only whether radii are estimated
    pol = fit(robot, d, regressors=family)
    assert not pol.uses_latent_radii and len(pol.context_radii_) == 0
    assert np.array_equal(pol.params_, fit(robot, d, regressors=family, context_radius="measured").params_)


def test_latent_radius_looks_up_a_training_circle_and_passes_others(robot) -> None:
    d = circles_data(robot, "wiping", 8.0)
    pol = fit(robot, d)
    c, r = d["centre"][0], d["measured"][0]
    assert pol.latent_radius(c, r) == pytest.approx(d["true"][0], rel=1e-6)
    assert pol.latent_radius(c + 0.01, r) == r and pol.latent_radius(c, r + 0.001) == r + 0.001


def test_circle_groups() -> None:
    centre = np.array([[0, 0, 0], [1, 0, 0], [0, 0, 0], [1, 0, 0], [0, 0, 0.0]])
    radius = np.array([0.05, 0.05, 0.05, 0.05, 0.04])
    groups, centres, radii = circle_groups(centre, radius)
    assert groups[0] == groups[2] and groups[1] == groups[3] and len({groups[0], groups[1], groups[4]}) == 3
    assert np.array_equal(centres[groups], centre) and np.array_equal(radii[groups], radius)


def test_an_unknown_context_radius_is_a_usage_error(robot) -> None:
    from lwcpl_cli.errors import UsageError

    with pytest.raises(UsageError, match="unknown context_radius 'asked'; expected one of latent, measured"):
        LocallyWeightedPolicy(robot, context_radius="asked").check_params()


def test_the_estimated_radii_round_trip_and_old_policies_read_as_measured(tmp_path, robot) -> None:
    import h5py

    from lwcpl_cli.artifacts.policy import read_policy, write_policy

    d = circles_data(robot, "wiping", 8.0)
    pol = fit(robot, d)
    path = tmp_path / "policy.h5"
    write_policy(path, pol)
    back = read_policy(path)
    assert back.context_radius == "latent"
    np.testing.assert_array_equal(back.context_radii_, pol.context_radii_)
    assert back.latent_radius(d["centre"][0], d["measured"][0]) == pol.latent_radius(d["centre"][0], d["measured"][0])
    with h5py.File(path, "a") as f:  # a policy written before the setting existed
        del f.attrs["context_radius"]
        del f["model"]["context_radii"]
    old = read_policy(path)
    assert old.context_radius == "measured" and old.context_radii_.shape == (0, 5)
    with h5py.File(path, "a") as f:
        f["model"].create_dataset("context_radii", data=np.zeros((3, 4)))
    from lwcpl_cli.errors import ArtifactError

    with pytest.raises(ArtifactError, match=r"/model/context_radii has shape \(3, 4\), expected \['G', 5\]"):
        read_policy(path)


def test_cli_rejects_an_unknown_context_radius_with_exit_2(tmp_path) -> None:
    from typer.testing import CliRunner

    from lwcpl_cli.cli.app import app

    for cmd in (["fit-policy", str(tmp_path / "missing.h5"), "-o", str(tmp_path / "p.h5")],
                ["pipeline", str(tmp_path), "--out", str(tmp_path / "run")]):
        res = CliRunner().invoke(app, [*cmd, "--context-radius", "asked"])
        assert res.exit_code == 2, res.output
        assert res.output == "lwcpl: error: unknown --context-radius 'asked'; expected one of latent, measured\n"
    assert not (tmp_path / "p.h5").exists() and not (tmp_path / "run").exists()


@pytest.mark.parametrize(("gain", "kept"), [(0.5, 3), (0.05, 0), (0.005, 0)])
def test_a_weak_circle_gain_keeps_the_measured_radii_it_would_throw_off(robot, gain: float, kept: int) -> None:
    """k small: β/k blows up. Estimates more than MAX_SHIFT off the drawn radius are not taken, and when most
    circles' are, none is (warned either way)."""
    from lwcpl_cli.context_radius import MAX_SHIFT

    d = circles_data(robot, "wiping", gain)
    d["y"] = d["y"] + np.random.default_rng(5).normal(0, 0.05, d["y"].shape)
    tail = "those keep their measured radius" if kept else "every circle keeps its measured radius"
    with pytest.warns(UserWarning, match=rf"circles' estimated radii are more than 25 % off their measured ones .*{tail}"):
        pol = fit(robot, d)
    table = pol.context_radii_
    assert len(table) == kept and (np.abs(table[:, 4] - table[:, 3]) <= MAX_SHIFT * table[:, 3]).all()
    dropped = {round(r, 12) for r in d["measured"]} - {round(r, 12) for r in table[:, 3]}
    assert dropped and all(pol.latent_radius(d["centre"][i], d["measured"][i]) == d["measured"][i]
                           for i in range(len(d["q"])) if round(d["measured"][i], 12) in dropped)


def test_circles_of_few_samples_keep_their_measured_radius(robot) -> None:
    """Four circles of 120 samples and one of 19 (< MIN_CIRCLE_SAMPLES): the small one is not estimated."""
    d = circles_data(robot, "wiping", 8.0)
    keep = np.r_[0:4 * 120, 4 * 120 : 4 * 120 + 19]
    d = {k: (v[keep] if k in ("q", "centre", "measured", "y", "proj") else v) for k, v in d.items()}
    d["states"] = tool_states(robot, d["q"])
    pol = fit(robot, d)
    assert len(pol.context_radii_) == 4
    assert pol.latent_radius(d["centre"][-1], d["measured"][-1]) == d["measured"][-1]
    tiny = {k: (v[-19:] if k in ("q", "centre", "measured", "y", "proj") else v) for k, v in d.items()}
    tiny["states"] = tool_states(robot, tiny["q"])
    assert len(fit(robot, tiny).context_radii_) == 0  # nothing to estimate: no warning, the measured fit


@pytest.mark.parametrize("method", ["lwccl", "dpl"])
def test_the_baselines_recover_the_radii_too(robot, method: str) -> None:
    """DPL sees Ψθ whole (no projector), LWCCL each sample's line of ns: the fixed effects work through either."""
    d = circles_data(robot, "wiping", 8.0)
    if method == "dpl":
        psi = psi_factors("wiping")(PolicyFeatures(q=d["q"], states=d["states"], centre=d["centre"],
                                                   radius=d["true_k"]))
        d["y"] = np.einsum("kip,p->ki", psi.dense(), d["b"])
    pol = fit(robot, d, method=method)
    table = pol.context_radii_
    expect = true_of(d, table)
    assert len(table) == 5 and np.abs(table[:, 4] - expect).max() < 1e-5 * expect.max()
