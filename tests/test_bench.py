"""`lwcpl benchmark`: structure, LWCPL against LWCCL, independence from --jobs, non-convex."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from lwcpl_cli.bench.nonconvex import fit_nonconvex, projector_error, unit_from_angles
from lwcpl_cli.bench.runner import PAPER_TABLE1, run_benchmark
from lwcpl_cli.bench.trials import TrialSettings
from lwcpl_cli.cli.app import app

SMALL = TrialSettings(ncs=(8,), noise_levels=(0.0, 0.2), max_models=30)


@pytest.fixture(scope="module")
def result():
    return run_benchmark(2, jobs=1, settings=SMALL, parts=("table1", "noise"))


def test_table1_structure(result):
    cells = {(e["method"], e["nc"], e["regressors"], e["estimator"]) for e in result.table1}
    assert cells == {(m, 8, r, est) for m in ("lwcpl", "lwccl", "dpl") for r in ("linear", "wiping")
                     for est in ("closed-form", "auto")}
    raw = result.raw["table1"]
    for e in result.table1:
        assert e["trials"] == 2
        trials = [r for r in raw if all(r[k] == e[k] for k in ("method", "nc", "regressors", "estimator"))]
        assert sorted(r["trial"] for r in trials) == [0, 1]
        for m in ("nUPE", "nCPE", "nCCE"):  # each cell is the mean and std over its own trials
            values = [r[m] for r in trials]
            assert e[m] == pytest.approx(np.mean(values), rel=1e-12) and e[f"{m}_std"] == pytest.approx(np.std(values), abs=1e-15)
        for r in trials:
            # ns_u lies in the range of the true N, so projecting π̃ onto ns_u's line can only
            # lose the part of Nπ̃ off that line: nCCE ≤ nCPE in every trial (Table I's rows too)
            assert np.isfinite(r["nUPE"]) and r["nCCE"] <= r["nCPE"] * (1 + 1e-9)
        if e["method"] != "dpl":
            assert e["paper"] == dict(zip(("nUPE", "nCPE", "nCCE"), PAPER_TABLE1[(e["method"], 8, e["regressors"])], strict=True))


@pytest.fixture(scope="module")
def eight():
    return run_benchmark(8, jobs=1, settings=TrialSettings(ncs=(8,), max_models=30, estimators=("closed-form",)),
                         parts=("table1",))


def test_lwcpl_beats_lwccl(eight):
    """On the projected error and on nUPE, as the means of Table I (100 trials) show in every cell with
    the default posture prior. A claim about means: a single trial can go the other way (trial 1 of
    these, linear regressors: LWCPL nCPE 0.298 against LWCCL's 0.173), so it is checked over 8 trials."""
    by = {(e["method"], e["regressors"]): e for e in eight.table1 if e["estimator"] == "closed-form"}
    assert by[("lwcpl", "wiping")]["nUPE"] < by[("lwccl", "wiping")]["nUPE"]
    assert by[("lwcpl", "linear")]["nUPE"] < by[("lwccl", "linear")]["nUPE"]
    for reg in ("linear", "wiping"):
        assert by[("lwcpl", reg)]["nCPE"] < by[("lwccl", reg)]["nCPE"]


def test_noise_levels(result):
    assert sorted((e["noise_parts"], e["noise"], e["estimator"]) for e in result.noise) == [
        (p, n, est) for p in ("both", "null") for n in (0.0, 0.2) for est in ("auto", "closed-form")]


def test_fig3_task_noise_breaks_the_closed_form_not_auto(result):
    """20 % noise on ts and ns: the closed form's Ñ is lost, auto's is kept (median over
    training demonstrations and trials), and auto's nUPE stays near its noise-free value."""
    by = {(e["noise_parts"], e["noise"], e["estimator"]): e for e in result.noise}
    assert by[("both", 0.2, "closed-form")]["N_error_median_median"] > 0.1
    assert by[("both", 0.2, "auto")]["N_error_median_median"] < 1e-2
    assert by[("both", 0.0, "auto")]["N_error_median_median"] < 1e-9
    assert by[("both", 0.2, "auto")]["nUPE"] < by[("both", 0.2, "closed-form")]["nUPE"]


def test_results_do_not_depend_on_jobs(result):
    parallel = run_benchmark(2, jobs=2, settings=SMALL, parts=("table1",))
    assert parallel.raw["table1"] == result.raw["table1"]


def test_nonconvex_recovers_the_constraint_from_null_space_data():
    from lwcpl_cli.constraints import null_space_projectors
    from lwcpl_cli.kinematics import tool_point_jacobian, tool_states
    from lwcpl_cli.robots import load_robot
    from lwcpl_cli.synth.protocol import ProtocolConfig, simulate_protocol

    robot = load_robot("iiwa")
    d = next(iter(simulate_protocol(robot, ProtocolConfig(orientations=1, configs=2), seed=1).demos.values()))
    phi_a = tool_point_jacobian(tool_states(robot, d.q))
    fit = fit_nonconvex(phi_a, d.ns, 3, np.random.default_rng(0))
    assert projector_error(null_space_projectors(fit.A), d.N) < 1e-6
    np.testing.assert_allclose(np.linalg.norm(fit.W, axis=1), 1.0)


def test_hyperspherical_angles_give_unit_vectors():
    v = unit_from_angles(np.random.default_rng(0).uniform(0, np.pi, size=8))
    assert v.shape == (9,) and np.linalg.norm(v) == pytest.approx(1.0)


def test_cli_writes_reports(tmp_path):
    args = ["benchmark", "--trials", "1", "--parts", "closed-form", "--sizes", "150", "-o", str(tmp_path), "--json"]
    out = CliRunner().invoke(app, args)
    assert out.exit_code == 0, out.output
    data = json.loads(out.stdout)
    assert [r["nonconvex_data"] for r in data["closed_form"]] == ["ns", "u"]
    assert (tmp_path / "benchmark.md").read_text().startswith("# lwcpl benchmark")
    assert json.loads((tmp_path / "benchmark.json").read_text())["closed_form"]


def test_cli_rejects_unknown_part():
    out = CliRunner().invoke(app, ["benchmark", "--parts", "tableX"])
    assert out.exit_code == 2 and "expected some of table1, noise, closed-form" in out.output
