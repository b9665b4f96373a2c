"""Issue 12's protocol replay measure (benchmarks/bench_generalise.py) against the generator's own policy."""

from __future__ import annotations

import copy
import importlib.util
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from lwcpl_cli.constraints import estimate_constraint
from lwcpl_cli.synth.protocol import ProtocolConfig

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_generalise.py"


@pytest.fixture(scope="module")
def bench() -> ModuleType:
    spec = importlib.util.spec_from_file_location("bench_generalise", SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_true_policy_reproduces_its_held_out_demonstrations(bench: ModuleType, robot) -> None:
    """The measure replays each trajectory as the protocol made it, so the generator's π scores zero
    error on every one; the old measure (12 s from the first start, against the commanded radius)
    fails that same π by tens of per cent on this trial: it scored the protocol, not the learning."""
    d = bench.protocol_trial(robot, 1)
    name = d["test_names"][0]
    demo = d["ds"].demo(name)
    W = estimate_constraint(robot, demo.q, demo.u, check=False, name=name).W
    truth = bench.TruePolicy(robot, ProtocolConfig().params, bench._fields({}, d["train"].q, d["seed"]))
    res = bench.protocol_replays(robot, truth, demo, W, ProtocolConfig().points)
    assert len(res) == demo.q.shape[0] // ProtocolConfig().points == 3
    assert max(abs(e) for e, _ in res) < 1e-9
    old = bench.replay_figures(robot, truth, W, demo.q[0], demo.circle.centre, demo.circle.normal, demo.circle.radius,
                               bench.STEPS, 0.02)[0]
    assert abs(old) > 0.3
    # a learned policy is measured alike and does not reproduce them exactly
    pol = bench._policy(robot, "lwcpl", "wiping", {}, bench._fields({}, d["train"].q, d["seed"]), d["seed"],
                        d["train"], d["states"])
    errs = [e for e, _ in bench.protocol_replays(robot, pol, demo, W, ProtocolConfig().points)]
    assert np.all(np.isfinite(errs)) and max(abs(e) for e in errs) > 1e-3


@pytest.mark.parametrize("variant", ["default", "learnt radius"])
def test_the_split_policy_swaps_one_term_and_the_two_swaps_add_up(bench: ModuleType, robot, variant: str) -> None:
    """Part 2d's replays: learnt circle + true posture plus true circle + learnt posture is π̃ + π, and the
    circle term taken from the learned policy is the one its Ψ's head columns give (the true π replayed
    through both swaps with itself would be π)."""
    from lwcpl_cli.kinematics import tool_states

    d = bench.protocol_trial(robot, 0)
    params = bench.VARIANTS[variant]
    pol = bench._policy(robot, "lwcpl", "wiping", params, bench._fields(params, d["train"].q, d["seed"]), d["seed"],
                        d["train"], d["states"])
    assert pol.regressors == ("wiping-radius" if variant == "learnt radius" else "wiping")
    test = d["test"]
    q = test["q"][:40]
    kw = {"centre": test["centre"][:40], "radius": test["radius"][:40], "states": tool_states(robot, q)}
    cfg = ProtocolConfig().params
    circle = bench.SplitPolicy(pol, cfg, "circle").predict(q, **kw)
    posture = bench.SplitPolicy(pol, cfg, "posture").predict(q, **kw)
    np.testing.assert_allclose(circle + posture, pol.predict(q, **kw) + test["pi"][:40], atol=1e-9)
    assert np.abs(circle - test["pi"][:40]).max() > 1e-6 and np.abs(posture - test["pi"][:40]).max() > 1e-6
    # the sum above holds whichever columns a mode takes; this pins which: a change to the head's
    # (circle) parameters reaches the "circle" replay only
    altered = copy.deepcopy(pol)
    h = 4 if variant == "learnt radius" else 2
    altered.params_[:, :h] *= 1.5
    np.testing.assert_allclose(bench.SplitPolicy(altered, cfg, "posture").predict(q, **kw), posture, atol=1e-12)
    assert np.abs(bench.SplitPolicy(altered, cfg, "circle").predict(q, **kw) - circle).max() > 1e-6


def test_the_offset_variant_registers_its_family_only_when_fitted(bench: ModuleType, robot) -> None:
    """``learnt offset``'s family is the radius family without γ's column, and exists only once used."""
    from lwcpl_cli import regressors as R
    from lwcpl_cli.kinematics import tool_states

    assert "wiping-offset" not in R.PSI  # importing the benchmark leaves the library's tables alone
    assert bench._regressors("wiping", bench.VARIANTS["learnt radius"]) == "wiping-radius"
    assert bench._regressors("linear", bench.VARIANTS["learnt radius"]) == "linear"
    try:
        assert bench._regressors("wiping-tilt", bench.VARIANTS["learnt offset"]) == "wiping-tilt-offset"
        assert R.CIRCLE_COLUMNS["wiping-tilt-offset"] == 3
        q = np.random.default_rng(0).uniform(-1, 1, (4, 7))
        st = tool_states(robot, q)
        f = R.PolicyFeatures(q, st, np.tile(st.position[0] + [0.03, -0.02, 0.0], (4, 1)), np.full(4, 0.05))
        np.testing.assert_array_equal(R.PSI["wiping-tilt-offset"](f), np.delete(R.PSI["wiping-tilt-radius"](f), 3, axis=2))
    finally:
        for name in ("wiping-offset", "wiping-tilt-offset"):
            for table in (R.PSI, R.PSI_FACTORS, R.CIRCLE_COLUMNS):
                table.pop(name, None)


def test_variant_names_survive_the_comma_list(bench: ModuleType) -> None:
    """--variants is a comma list: a name with a comma would silently run as two other variants (it happened
    with "pull-hidden, slope chosen by LOO", issue 12, session 8)."""
    assert not [name for name in bench.VARIANTS if "," in name]
    with pytest.raises(SystemExit):
        bench.main(["--variants", "no such variant", "--parts", "sample"])


def test_the_floor_parts_learned_column_is_table_one_and_its_in_sample_fit_sees_the_test_orientation(
        bench: ModuleType, robot, capsys: pytest.CaptureFixture[str]) -> None:
    """Part 5 (``--parts floor``): its LWCPL columns are the benchmark's own Table I cells (computed here by the
    library's ``table1_trial``, an independent path), so its in-sample and fully observed columns are floors
    for those cells; the in-sample fit is given the held-out orientation's data."""
    from lwcpl_cli.bench import trials as T

    bench.part_floor(robot, [0], 8)
    rows = {line.split("|")[1].strip(): [c.strip() for c in line.split("|")[2:-1]]
            for line in capsys.readouterr().out.splitlines() if line.startswith(("| wiping", "| linear"))}
    cells = {r["regressors"]: r for r in T.table1_trial(0, T.TrialSettings(ncs=(8,), estimators=("closed-form",)))
             if r["method"] == "lwcpl"}
    for reg in ("wiping", "linear"):
        nupe, ncpe = (float(c.split(" / ")[0]) for c in rows[reg][:2])
        assert nupe == pytest.approx(100 * cells[reg]["nUPE"], abs=0.006)
        assert ncpe == pytest.approx(100 * cells[reg]["nCPE"], abs=0.006)
    d = bench.protocol_trial(robot, 0)
    every = T.training_data(robot, d["ds"], list(d["truth"].demos), "closed-form")
    assert set(d["test_names"]) <= set(every.names) and not set(d["test_names"]) & set(d["train"].names)
    assert every.q.shape[0] == d["train"].q.shape[0] + d["test"]["q"].shape[0]
