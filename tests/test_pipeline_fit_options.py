"""`pipeline` takes fit-policy's options (declared once in cli/options.py) and means the same by them."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
from typer.testing import CliRunner

from lwcpl_cli.cli.app import app
from lwcpl_cli.locally_weighted import SLOPE_RIDGE_GRID

LOGS = sorted((Path(__file__).resolve().parents[1] / "sample_logs").glob("wipe_0[1-3].mcap"))
FIT = ["--method", "lwcpl", "--regressors", "linear", "--min-weight", "0.5", "--width", "1.5", "--max-models", "40",
       "--initial-models", "10", "--ridge", "1e-6", "--slope-ridge", "1e-4", "--ridge-target", "zero",
       "--prior-weight", "0.01", "--posture-prior", "pull", "--seed", "3"]
PROVENANCE = {"command", "inputs", "lwcpl_version"}
runner = CliRunner()


def _contents(path: Path) -> dict[str, object]:
    """Every dataset and attribute of an HDF5 file, provenance left out."""
    out: dict[str, object] = {}
    with h5py.File(path) as f:
        out.update({f"@{k}": v for k, v in f.attrs.items() if k not in PROVENANCE})
        f.visititems(lambda name, obj: out.update({name: obj[()]}) if isinstance(obj, h5py.Dataset) else None)
    return out


def _same(a: dict[str, object], b: dict[str, object]) -> None:
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(np.asarray(a[k]), np.asarray(b[k]), err_msg=k)


def test_pipeline_fit_options_equal_the_single_commands(tmp_path: Path) -> None:
    run = tmp_path / "run"
    res = runner.invoke(app, ["-q", "pipeline", *map(str, LOGS), "--out", str(run), "--no-simulate", "--no-gif", *FIT])
    assert res.exit_code == 0, res.output
    ds, cs, pol = tmp_path / "ds.h5", tmp_path / "cs.h5", tmp_path / "policy.h5"
    assert runner.invoke(app, ["-q", "ingest", *map(str, LOGS), "-o", str(ds)]).exit_code == 0
    assert runner.invoke(app, ["-q", "estimate-constraints", str(ds), "-o", str(cs)]).exit_code == 0
    res = runner.invoke(app, ["-q", "fit-policy", str(cs), "-o", str(pol), "--exclude", LOGS[-1].stem, *FIT])
    assert res.exit_code == 0, res.output
    got, want = _contents(run / "policy.h5"), _contents(pol)
    _same(got, want)
    # the options took effect (the defaults would give 0.7, 2.0 and 1e-8)
    assert (want["@min_weight"], want["@width"], want["@ridge"], want["@regressors"]) == (0.5, 1.5, 1e-6, "linear")
    # (the defaults: 1e-5, global, 0)
    assert (want["@slope_ridge"], want["@ridge_target"], want["@prior_weight"]) == (1e-4, "zero", 0.01)
    assert want["@posture_prior"] == "pull"
    default = tmp_path / "default.h5"
    assert runner.invoke(app, ["-q", "fit-policy", str(cs), "-o", str(default), "--exclude", LOGS[-1].stem]).exit_code == 0
    d = _contents(default)
    assert (d["@width"], d["@slope_ridge"], d["@ridge_target"], d["@prior_weight"]) == (2.0, 1e-5, "global", 0.0)
    assert d["@posture_prior"] == "pull-hidden"
    # --choose-slope-ridge: the value chosen among the grid is the one the policy keeps
    chosen = tmp_path / "chosen.h5"
    res = runner.invoke(app, ["-q", "fit-policy", str(cs), "-o", str(chosen), "--exclude", LOGS[-1].stem,
                              "--choose-slope-ridge", "--json"])
    assert res.exit_code == 0, res.output
    value = json.loads(res.stdout)["slope_ridge"]
    assert value in SLOPE_RIDGE_GRID and _contents(chosen)["@slope_ridge"] == value


def test_pipeline_checks_the_fit_options_before_any_work(tmp_path: Path) -> None:
    for bad, msg in ((["--min-weight", "1.5"], "lwcpl: error: --min-weight must be in (0, 1), got 1.5"),
                     (["--width", "0"], "lwcpl: error: --width must be positive, got 0.0"),
                     (["--ridge", "-1"], "lwcpl: error: --ridge must be ≥ 0, got -1.0"),
                     (["--slope-ridge", "-1"], "lwcpl: error: --slope-ridge must be ≥ 0, got -1.0"),
                     (["--prior-weight", "-1"], "lwcpl: error: --prior-weight must be ≥ 0, got -1.0"),
                     (["--ridge-target", "far"], "lwcpl: error: unknown --ridge-target 'far'; expected one of zero, global"),
                     (["--method", "svm"], "lwcpl: error: unknown method 'svm'; expected one of lwcpl, lwccl, dpl")):
        res = runner.invoke(app, ["pipeline", *map(str, LOGS), "--out", str(tmp_path / "bad"), *bad])
        assert (res.exit_code, res.stderr.strip()) == (2, msg)
        assert not (tmp_path / "bad").exists()
        res = runner.invoke(app, ["fit-policy", str(tmp_path / "none.h5"), "-o", str(tmp_path / "p.h5"), *bad])
        assert (res.exit_code, res.stderr.strip()) == (2, msg)
