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



def test_the_floor_parts_rows_are_fits_of_the_data_they_name(bench: ModuleType, robot, capsys: pytest.CaptureFixture[str]) -> None:
    """Part 5 (``--parts floor``): every row is recomputed here by the library's own Table I scoring
    (``trials.score``: its own fields, fit and metrics) on the data the row names: the benchmark's training
    orientations (so the first row is Table I's cell), every orientation, the test orientation alone, and
    the training states with the true π for DPL; the in-sample sets hold the test orientation's samples."""
    from lwcpl_cli.bench import trials as T

    assert [(m, w) for _, m, w in bench.FLOOR_FITS] == [("lwcpl", "train"), ("lwcpl", "every"), ("lwcpl", "own"),
                                                         ("dpl", "whole")]
    bench.part_floor(robot, [0], 8)
    printed = {(c[1].strip(), c[2].strip()): [float(x) for x in (c[3].split(" / ")[0], c[4].split(" / ")[0])]
               for c in (line.split("|") for line in capsys.readouterr().out.splitlines())
               if len(c) > 5 and c[1].strip() in ("wiping", "linear")}
    d = bench.protocol_trial(robot, 0)
    sets = bench.floor_data(robot, d)
    settings = T.TrialSettings(ncs=(8,), estimators=("closed-form",))
    for label, method, which in bench.FLOOR_FITS:
        for row in T.score(robot, sets[which], d["test"], (method,), ("wiping", "linear"), settings, d["seed"]):
            nupe, ncpe = printed[(row["regressors"], label)]
            assert nupe == pytest.approx(100 * row["nUPE"], abs=0.006), (label, row["regressors"])
            assert ncpe == pytest.approx(100 * row["nCPE"], abs=0.006), (label, row["regressors"])
    test_n = d["test"]["q"].shape[0]
    assert np.array_equal(sets["own"].q, d["test"]["q"]) and list(sets["own"].names) == d["test_names"]
    assert sets["every"].q.shape[0] == d["train"].q.shape[0] + test_n
    assert not set(d["test_names"]) & set(d["train"].names) and set(d["test_names"]) <= set(sets["every"].names)
    whole = sets["whole"]
    assert np.array_equal(whole.q, d["train"].q) and not np.array_equal(whole.u, d["train"].u)
    # π seen whole is the true π at the training states: its null-space part is the observed ns
    assert np.allclose(np.einsum("kij,kj->ki", d["train"].N, whole.u), d["train"].ns, atol=1e-8)
