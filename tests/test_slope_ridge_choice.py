"""Issue 12: the posture-gain ridge chosen by leave-one-orientation-out, against explicit refits."""

from __future__ import annotations

import numpy as np
import pytest

from lwcpl_cli.bench import trials as T
from lwcpl_cli.errors import UsageError
from lwcpl_cli.kinematics import tool_states
from lwcpl_cli.locally_weighted import LocallyWeightedPolicy, fit_receptive_fields
from lwcpl_cli.synth.protocol import ProtocolConfig, observe, simulate_protocol

GRID = (0.0, 1e-5, 1e-3, 1e-1)


@pytest.fixture(scope="module")
def data(robot):
    truth = simulate_protocol(robot, ProtocolConfig(orientations=3, configs=6, points=60), 7)
    tr = T.training_data(robot, observe(truth, 0.0, 7), list(truth.demos))
    return tr, fit_receptive_fields(tr.q, max_models=8, seed=1)


@pytest.mark.filterwarnings("ignore:receptive fields reach")
@pytest.mark.parametrize("regressors", ["wiping", "linear"])
@pytest.mark.parametrize("prior", ["zero", "pull-hidden"])
@pytest.mark.parametrize("context", ["measured", "latent"])
def test_leave_one_group_out_equals_refits_without_each_group(robot, data, regressors, prior, context) -> None:
    """For ``pull-hidden`` also the hidden-direction penalty: each fold's Observability is the full
    statistics minus the group's, as a refit on the other groups computes them; with latent context radii
    each fold's circles are estimated without the held-out group at the fold's ridge, as the refit does,
    and the held-out group is scored at its measured radius."""
    tr, fields = data
    pol = LocallyWeightedPolicy(robot, regressors=regressors, fields=fields, posture_prior=prior, context_radius=context)
    got = pol.slope_ridge_errors(tr.q, tr.ns, tr.N, tr.groups, GRID, centre=tr.centre, radius=tr.radius)
    assert tr.groups is not None and np.unique(tr.groups).size == 3
    for c in GRID:
        err = 0.0
        for g in np.unique(tr.groups):
            out = tr.groups == g
            sub = LocallyWeightedPolicy(robot, regressors=regressors, fields=fields, slope_ridge=c, posture_prior=prior,
                                        context_radius=context)
            sub.fit(tr.q[~out], tr.ns[~out], tr.N[~out], centre=tr.centre[~out], radius=tr.radius[~out])
            assert (1 <= len(sub.context_radii_) <= 2) if sub.uses_latent_radii else len(sub.context_radii_) == 0
            pred = sub.predict(tr.q[out], centre=tr.centre[out], radius=tr.radius[out])
            err += float(np.sum((np.einsum("kij,kj->ki", tr.N[out], pred) - tr.ns[out]) ** 2))
        assert got[c] == pytest.approx(err / float(np.sum(tr.ns**2)), rel=1e-6)
    chosen = pol.choose_slope_ridge(tr.q, tr.ns, tr.N, tr.groups, GRID, centre=tr.centre, radius=tr.radius,
                                    states=tool_states(robot, tr.q))
    assert chosen == got and pol.slope_ridge == min(GRID, key=lambda c: got[c])


def test_one_group_is_refused(robot, data) -> None:
    tr, fields = data
    with pytest.raises(UsageError, match="two groups"):
        LocallyWeightedPolicy(robot, fields=fields).slope_ridge_errors(
            tr.q, tr.ns, tr.N, np.zeros(len(tr.q)), GRID, centre=tr.centre, radius=tr.radius)
