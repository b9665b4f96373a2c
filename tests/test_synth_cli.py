"""`lwcpl synth` on the command line: modes, outputs, errors."""

from __future__ import annotations

import json

import numpy as np
from typer.testing import CliRunner

from lwcpl_cli.artifacts.dataset import read_dataset
from lwcpl_cli.artifacts.truth import read_truth
from lwcpl_cli.synth.truth import derive_truth
from lwcpl_cli.cli.app import app

runner = CliRunner()


def test_protocol_mode_writes_dataset_and_truth(tmp_path):
    args = ["synth", "--mode", "protocol", "-o", str(tmp_path), "-n", "3", "--configs", "3", "--points", "30", "--noise", "5", "--json"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert [d["name"] for d in summary["demos"]] == ["orient_00", "orient_01", "orient_02"]
    ds, truth = read_dataset(tmp_path / "dataset.h5"), derive_truth(read_truth(tmp_path / "truth.h5"))
    for d in ds.demos:
        t = truth.demos[d.name]
        np.testing.assert_array_equal(d.q, t.q)
        assert not np.allclose(d.u, t.u)  # 5 % noise
    again = runner.invoke(app, args)
    assert again.exit_code == 5 and "--force" in again.output


def test_unknown_mode_is_a_usage_error(tmp_path):
    result = runner.invoke(app, ["synth", "--mode", "nope", "-o", str(tmp_path)])
    assert result.exit_code == 2
    assert "expected one of human, protocol" in result.output


def test_split_layout_error_is_one_line(tmp_path):
    result = runner.invoke(app, ["synth", "--mode", "protocol", "-o", str(tmp_path), "-n", "5", "--configs", "2"])
    assert result.exit_code == 2
    assert "raise --configs" in result.output
