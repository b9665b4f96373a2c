"""`--keep-going` on estimate-constraints and pipeline (ingest's is in test_ingest_real): one bad
demonstration or log is listed and skipped, the rest are written, and the exit code is 3."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from conftest import dataset_from_truth
from lwcpl_cli.artifacts.constraints import read_constraints
from lwcpl_cli.artifacts.dataset import Demo, read_dataset, write_dataset
from lwcpl_cli.cli.app import app
from lwcpl_cli.logs.joint_log import read_joint_log
from lwcpl_cli.logs.writers import write_log

LOGS = sorted((Path(__file__).resolve().parents[1] / "sample_logs").glob("wipe_0[1-3].mcap"))
PROV = {"command": "test", "inputs": "[]", "seed": 7, "lwcpl_version": "test"}
STILL = "demo 'still': every action u is zero; the robot did not move"
runner = CliRunner()


def _with_a_still_demo(robot, truth_demos, path: Path) -> Path:
    ds = dataset_from_truth(robot, truth_demos[:3])
    d = ds.demos[1]
    ds.demos[1] = Demo(name="still", t=d.t, q=np.tile(d.q[:1], (d.t.size, 1)), u=np.zeros_like(d.u), source="synthetic", rate_hz=50.0)
    write_dataset(path, ds, provenance=PROV)
    return path


def test_estimate_keep_going_skips_a_still_demonstration(tmp_path, robot, truth_demos) -> None:
    ds = _with_a_still_demo(robot, truth_demos, tmp_path / "ds.h5")
    res = runner.invoke(app, ["estimate-constraints", str(ds), "-o", str(tmp_path / "no.h5")])
    assert (res.exit_code, res.stderr) == (6, f"lwcpl: error: {STILL}\n")  # without it the whole dataset fails
    assert not (tmp_path / "no.h5").exists()
    res = runner.invoke(app, ["estimate-constraints", str(ds), "-o", str(tmp_path / "cs.h5"), "--keep-going", "--json"])
    assert res.exit_code == 3
    assert res.stderr.splitlines() == [
        f"warning: skipped demonstration still (exit 6): {STILL}",
        "warning: --keep-going: 1 of 3 demonstrations failed and were skipped",
    ]
    assert json.loads(res.stdout)["failed"] == [{"source": "still", "error": STILL, "exit_code": 6}]
    assert read_constraints(tmp_path / "cs.h5").names() == ["surface_00", "surface_02"]
    # the others are estimated exactly as without the still one
    only = tmp_path / "only.h5"
    full = dataset_from_truth(robot, truth_demos[:3])
    full.demos = [full.demos[0], full.demos[2]]
    write_dataset(only, full, provenance=PROV)
    assert runner.invoke(app, ["-q", "estimate-constraints", str(only), "-o", str(tmp_path / "cs2.h5")]).exit_code == 0
    for a, b in zip(read_constraints(tmp_path / "cs.h5").demos, read_constraints(tmp_path / "cs2.h5").demos, strict=True):
        np.testing.assert_array_equal(a.estimate.N, b.estimate.N)


def test_estimate_keep_going_when_every_demonstration_fails(tmp_path, robot, truth_demos) -> None:
    ds = dataset_from_truth(robot, truth_demos[:2])
    ds.demos = [Demo(name=f"still{i}", t=d.t, q=np.tile(d.q[:1], (d.t.size, 1)), u=np.zeros_like(d.u)) for i, d in enumerate(ds.demos)]
    write_dataset(tmp_path / "ds.h5", ds, provenance=PROV)
    res = runner.invoke(app, ["estimate-constraints", str(tmp_path / "ds.h5"), "-o", str(tmp_path / "cs.h5"), "--keep-going"])
    assert res.exit_code == 6
    assert res.stderr == ("lwcpl: error: demo 'still0': every action u is zero; the robot did not move "
                          "(and 1 other demonstrations failed: nothing to write)\n")
    assert not (tmp_path / "cs.h5").exists()


def test_pipeline_keep_going_and_split(tmp_path) -> None:
    """A log of a robot at rest among three good ones: pipeline --keep-going runs on the three
    (and --split means what it means for ingest)."""
    log = read_joint_log(LOGS[0])
    still = dataclasses.replace(log, position=np.tile(log.position[:1], (log.t_ns.size, 1)), velocity=None)
    bad = write_log(tmp_path / "still.mcap", still)
    logs = [str(bad), *map(str, LOGS)]
    run = tmp_path / "run"
    res = runner.invoke(app, ["-q", "pipeline", *logs, "--out", str(run), "--no-simulate", "--no-gif"])
    assert res.exit_code == 6 and not run.exists()
    res = runner.invoke(app, ["pipeline", *logs, "--out", str(run), "--no-simulate", "--no-gif", "--keep-going", "--split"])
    assert res.exit_code == 3, res.output
    skipped = [line for line in res.stderr.splitlines() if "skipped" in line]
    assert len(skipped) == 1 and skipped[0].startswith(f"warning: --keep-going: skipped log {bad} (exit 6): {bad}: the robot does not move")
    report = json.loads((run / "report.json").read_text())
    assert [f["source"] for f in report["failed"]] == [str(bad)]
    assert "skipped log" in (run / "report.md").read_text()
    single = tmp_path / "single.h5"
    assert runner.invoke(app, ["-q", "ingest", *logs, "-o", str(single), "--keep-going", "--split"]).exit_code == 3
    got, want = read_dataset(run / "dataset.h5").demos, read_dataset(single).demos
    assert [d.name for d in got] == [d.name for d in want] and all(d.name.count("_") == 2 for d in got)  # wipe_01_01, ...
    for a, b in zip(got, want, strict=True):
        np.testing.assert_array_equal(a.q, b.q)
