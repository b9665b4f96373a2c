"""estimate-constraints → fit-policy → evaluate on the command line: outputs, JSON, exit codes."""

import json
import re

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from lwcpl_cli.cli.app import app

runner = CliRunner()


def run(*args):
    return runner.invoke(app, [str(a) for a in args])


def one_line_error(result, code, text):
    assert result.exit_code == code, (result.exit_code, result.stdout, result.stderr)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("lwcpl: error: ") and text in lines[0], result.stderr
    assert "Traceback" not in result.stderr


@pytest.fixture(scope="module")
def chain(tmp_path_factory, robot, truth_demos):
    from conftest import dataset_from_truth

    from lwcpl_cli.artifacts.dataset import write_dataset

    tmp_path = tmp_path_factory.mktemp("chain")
    dataset_file = tmp_path / "dataset.h5"
    write_dataset(dataset_file, dataset_from_truth(robot, truth_demos))
    c, p = tmp_path / "constraints.h5", tmp_path / "policy.h5"
    r1 = run("estimate-constraints", dataset_file, "-o", c, "--json")
    assert r1.exit_code == 0, r1.stderr
    r2 = run("fit-policy", c, "-o", p, "--exclude", "surface_08", "--regressors", "wiping", "--json")
    assert r2.exit_code == 0, r2.stderr
    return c, p, json.loads(r1.stdout), json.loads(r2.stdout)


COMMANDS = {"info", "ingest", "estimate-constraints", "fit-policy", "fit", "evaluate", "simulate", "synth", "benchmark",
            "pipeline", "view"}


def test_help_lists_every_command():
    """Every command is registered, and listed in the Commands panel of --help (the app's
    help paragraph names six of them too, so the panel's first column is what counts)."""
    import typer

    assert set(typer.main.get_command(app).commands) == COMMANDS
    r = runner.invoke(app, ["--help"], env={"COLUMNS": "200"})
    assert r.exit_code == 0, r.stderr
    panel = r.stdout.split("Commands", 1)[1]
    listed = {m.group(1) for m in re.finditer(r"^│ (\S+)\s{2,}\S", panel, re.M)}
    assert listed == COMMANDS


def test_chain_json(chain):
    c, p, est, fit = chain
    assert [d["rank"] for d in est["demos"]] == [3] * 9
    assert all(d["sigma_below_cut"] < 1e-9 * d["sigma_above_cut"] for d in est["demos"])
    assert fit["held_out"] == ["surface_08"] and fit["coverage"] >= 0.7 and fit["models"] >= 25
    assert fit["left_out"] == {} and len(fit["train"]) == 8  # noise-free: every training demonstration is consistent


def test_fit_alias(chain, tmp_path):
    """`fit` is fit-policy: the same options give the same policy, bit for bit."""
    from lwcpl_cli.artifacts.policy import read_policy

    c, *_ = chain
    args = [c, "--method", "lwccl", "--exclude", "surface_08", "--regressors", "linear", "-q"]
    r = run("fit", "-o", tmp_path / "alias.h5", *args)
    assert r.exit_code == 0 and r.stdout == "", r.stderr
    assert run("fit-policy", "-o", tmp_path / "full.h5", *args).exit_code == 0
    alias, full = read_policy(tmp_path / "alias.h5"), read_policy(tmp_path / "full.h5")
    assert (alias.method, alias.regressors, alias.held_out_) == ("lwccl", "linear", ["surface_08"])
    np.testing.assert_array_equal(alias.params_, full.params_)
    np.testing.assert_array_equal(alias.fields_.centres, full.fields_.centres)


def test_evaluate_observed_only(chain):
    c, p, *_ = chain
    r = run("evaluate", p, c, "--json")
    assert r.exit_code == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["demos"] == ["surface_08"] and not out["truth"] and out["pooled"]["obs_nCPE"] < 0.01


def test_evaluate_on_dataset_estimates_on_the_fly(chain, dataset_file):
    _, p, *_ = chain
    r = run("evaluate", p, dataset_file, "--json")
    assert r.exit_code == 0 and json.loads(r.stdout)["demos"] == ["surface_08"]


def test_gate_fails_with_exit_1(chain):
    c, p, *_ = chain
    one_line_error(run("evaluate", p, c, "--max-obs-ncpe", "1e-12"), 1, "obs_nCPE = ")
    assert "exceeds --max-obs-ncpe 1e-12" in run("evaluate", p, c, "--max-obs-ncpe", "1e-12").stderr  # the flag, not max_obs_ncpe
    assert run("evaluate", p, c, "--max-obs-ncpe", "0.5").exit_code == 0


def test_truth_gates_need_truth(chain):
    c, p, *_ = chain
    one_line_error(run("evaluate", p, c, "--max-nupe", "0.1"), 2, "--max-nupe/--max-ncpe/--max-ncce need --truth")


def test_existing_output_exit_5_and_kept(tmp_path, dataset_file):
    c = tmp_path / "c.h5"
    c.write_bytes(b"precious")
    one_line_error(run("estimate-constraints", dataset_file, "-o", c), 5, "output exists")
    assert c.read_bytes() == b"precious"
    assert run("estimate-constraints", dataset_file, "-o", c, "--force", "-q").exit_code == 0


def test_wrong_artifact_exit_4(chain, dataset_file, tmp_path):
    c, p, *_ = chain
    one_line_error(run("fit-policy", dataset_file, "-o", tmp_path / "x.h5"), 4, "is a lwcpl.dataset artifact; expected lwcpl.constraints")
    assert not (tmp_path / "x.h5").exists()


def test_old_schema_version_exit_4(chain, tmp_path):
    p = tmp_path / "old.h5"
    p.write_bytes(chain[1].read_bytes())
    with h5py.File(p, "a") as f:
        f.attrs["schema_version"] = 99
    one_line_error(run("evaluate", p, chain[0]), 4, "schema_version 99")


def test_missing_input_exit_2(tmp_path):
    one_line_error(run("estimate-constraints", tmp_path / "none.h5", "-o", tmp_path / "c.h5"), 2, "file not found")


def _dataset_with(tmp_path, robot, truth_demos, edit):
    from conftest import dataset_from_truth

    from lwcpl_cli.artifacts.dataset import write_dataset

    ds = dataset_from_truth(robot, truth_demos[:2])
    for d in ds.demos:  # the truth is shared by the session: edit copies
        d.q, d.u, d.t = d.q.copy(), d.u.copy(), d.t.copy()
    edit(ds.demos[1])
    path = tmp_path / "bad.h5"
    write_dataset(path, ds)
    return path


@pytest.mark.parametrize(
    ("edit", "msg"),
    [
        (lambda d: setattr(d, "q", d.q[:12]) or setattr(d, "u", d.u[:12]) or setattr(d, "t", d.t[:12]), "demo 'surface_01': 12 samples, fewer than the 19 regressors"),
        (lambda d: setattr(d, "u", np.zeros_like(d.u)), "demo 'surface_01': every action u is zero"),
        (lambda d: d.u.__setitem__((3, 3), np.nan), "demo 'surface_01': 1 samples hold NaN"),
    ],
)
def test_bad_demonstrations_exit_6_no_output(tmp_path, robot, truth_demos, edit, msg):
    bad = _dataset_with(tmp_path, robot, truth_demos, edit)
    out = tmp_path / "c.h5"
    one_line_error(run("estimate-constraints", bad, "-o", out), 6, msg)
    assert not out.exists()


def test_unknown_exclude(chain, tmp_path):
    c, *_ = chain
    one_line_error(run("fit-policy", c, "-o", tmp_path / "p.h5", "--exclude", "nope"), 2, "--exclude nope: no such demonstration")


def test_unknown_method(chain, tmp_path):
    c, *_ = chain
    one_line_error(run("fit-policy", c, "-o", tmp_path / "p.h5", "--method", "gpr"), 2, "unknown method 'gpr'")
