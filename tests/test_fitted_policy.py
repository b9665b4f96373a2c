"""One fitted policy (issue 13, REVIEW P1): ``fit`` sets every fitted attribute and the artifact
restores exactly those, so a fresh policy and its round trip evaluate and simulate identically."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from lwcpl_cli.artifacts.hdf5 import provenance
from lwcpl_cli.artifacts.policy import read_policy, write_policy
from lwcpl_cli.locally_weighted import FITTED, LocallyWeightedPolicy
from lwcpl_cli.robots import load_robot
from lwcpl_cli.sim.policy_adapter import policy_defaults
from lwcpl_cli.sim.replay import ReplayOptions, replay, sim_robot
from lwcpl_cli.synth.protocol import ProtocolConfig, protocol_dataset
from lwcpl_cli.workflow.steps import estimate_dataset, evaluate_policy, fit_policy

SETTINGS = ("method", "regressors", "min_weight", "width", "ridge", "seed", "slope_ridge", "prior_weight", "ridge_target")


@pytest.fixture(scope="module")
def fitted(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    ds, truth = protocol_dataset(load_robot("iiwa"), ProtocolConfig(orientations=4, configs=6), seed=0)
    cs = estimate_dataset(ds)
    held = cs.names()[-1]
    fresh = fit_policy(cs, exclude=[held], regressors="wiping", width=2.0, max_models=40).policy
    path = Path(tmp_path_factory.mktemp("fitted")) / "policy.h5"
    write_policy(path, fresh, provenance=provenance())
    return {"cs": cs, "truth": truth, "held": held, "fresh": fresh, "back": read_policy(path)}


def _same(a: object, b: object) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.array_equal(np.asarray(a), np.asarray(b))
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if hasattr(a, "__dataclass_fields__"):
        return type(a) is type(b) and all(_same(getattr(a, f), getattr(b, f)) for f in a.__dataclass_fields__)
    return a == b


def test_fit_sets_every_fitted_attribute_and_the_artifact_restores_exactly_those(fitted: dict) -> None:
    fresh, back, cs, held = fitted["fresh"], fitted["back"], fitted["cs"], fitted["held"]
    assert fresh.train_demos_ == [n for n in cs.names() if n != held] and fresh.held_out_ == [held]
    assert set(fresh.demo_circles_) == set(cs.names())  # training and held out: the simulator's defaults
    for name in FITTED:
        assert _same(getattr(fresh, name), getattr(back, name)), name
    for name in SETTINGS:
        assert getattr(fresh, name) == getattr(back, name), name
    assert fresh.robot.describe() == back.robot.describe()
    learned = {k for k in vars(back) if k.endswith("_")}
    assert learned == set(FITTED)  # nothing more is attached on the way back
    assert {k for k in vars(fresh) if k.endswith("_")} == set(FITTED)


def test_a_policy_fitted_directly_records_no_demonstrations(fitted: dict) -> None:
    cs = fitted["cs"]
    d = cs.demos[0]
    pol = LocallyWeightedPolicy(fitted["fresh"].robot, regressors="linear-no-circle", width=3.0).fit(
        d.q, d.estimate.ns_u, d.estimate.N)
    assert pol.train_demos_ == [] and pol.held_out_ == [] and pol.demo_circles_ == {}
    with pytest.warns(UserWarning, match="fitted on every demonstration"):
        assert evaluate_policy(pol, cs).on_training_data


def test_fresh_and_round_trip_evaluate_identically_on_the_held_out_demonstration(fitted: dict) -> None:
    fresh, back, cs, truth = fitted["fresh"], fitted["back"], fitted["cs"], fitted["truth"]
    a, b = evaluate_policy(fresh, cs, truth=truth), evaluate_policy(back, cs, truth=truth)
    # the fresh policy knows its held-out demonstration (before issue 13 it was evaluated on training data)
    assert a.demos == b.demos == [fitted["held"]] and not a.on_training_data and not b.on_training_data
    assert a.per_demo == b.per_demo and a.pooled == b.pooled
    assert np.isfinite(a.pooled["nUPE"])


def test_fresh_and_round_trip_simulate_identically(fitted: dict) -> None:
    fresh, back = fitted["fresh"], fitted["back"]
    assert _same(policy_defaults(fresh), policy_defaults(back))
    opts = ReplayOptions(roll=12.0, pitch=-22.0, duration=1.0)
    robot = sim_robot(fresh)
    assert sim_robot(back) is robot  # one robot load: the cached iiwa with the policy's tool
    ra, rb = replay(fresh, robot, opts), replay(back, robot, opts)
    for name in ("t", "q", "u", "position", "rotation", "wrench", "contact", "contact_points", "centre"):
        np.testing.assert_array_equal(getattr(ra, name), getattr(rb, name), err_msg=name)
    assert ra.radius == rb.radius and ra.first_contact == rb.first_contact
    assert ra.metrics.reproducible() == rb.metrics.reproducible()
    assert ra.first_contact >= 0 and ra.contact.any()  # the short run does reach the surface


def test_the_estimate_carries_its_tool_states_to_the_fit_only_for_its_own_robot(fitted: dict) -> None:
    from lwcpl_cli.kinematics import tool_states
    from lwcpl_cli.workflow.steps import carried

    cs, robot = fitted["cs"], fitted["fresh"].robot
    d = cs.demos[0]
    assert carried(cs, robot) and d.states is not None
    np.testing.assert_array_equal(d.states.jacobian, tool_states(robot, d.q).jacobian)  # the one kinematics pass
    longer_tool = load_robot("iiwa", tool_offset=(0.0, 0.0, 0.2))
    assert not carried(cs, longer_tool)  # another tool: its states are recomputed, never reused
