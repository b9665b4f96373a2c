"""`lwcpl pipeline sample_logs/ --out DIR` end to end, checked against the spec's thresholds."""

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from lwcpl_cli.cli.app import app

SAMPLE = Path(__file__).resolve().parents[1] / "sample_logs"
runner = CliRunner()


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("pipeline") / "demo"
    r = runner.invoke(app, ["pipeline", str(SAMPLE), "--out", str(out), "--sim-duration", "6", "--json"])
    assert r.exit_code == 0, r.stderr
    return out, json.loads(r.stdout)


def test_every_artifact_and_the_report_are_written(run_dir):
    out, _ = run_dir
    for name in ("dataset.h5", "constraints.h5", "policy.h5", "report.md", "report.json", "spectra.png", "paths.png",
                 "sim_flat.h5", "sim_flat.mcap", "sim_flat.png", "sim_cylinder.h5", "sim_cylinder.png"):
        assert (out / name).is_file(), name
    report = (out / "report.md").read_text()
    assert "![singular value spectra](spectra.png)" in report and "## Simulation: cylinder" in report
    from PIL import Image

    with Image.open(out / "sim_flat.gif") as gif:  # the held-out replay, embedded in the report
        assert gif.size == (240, 180) and gif.n_frames == 48  # 6 s at 8 fps: t = 0, 0.125, …, 5.875
    assert "](sim_flat.gif)" in report


def test_report_figures_meet_the_spec(run_dir):
    _, res = run_dir
    figs = res["figures"]
    assert figs["evaluation"]["demos"] == ["wipe_12"]  # held out, never fitted
    assert all(c["rank"] == 3 for c in figs["constraints"])
    for kind in ("flat", "cylinder"):
        m = figs["simulation"][kind]
        assert m["contact_fraction"] >= 0.995, kind
        assert m["alignment_mean_deg"] <= 1.0, kind
        assert abs(m["force_error_pct"]) <= 5.0, kind
        assert abs(m["circle_radius_error_pct"]) <= 10.0, kind


def test_existing_run_is_kept_without_force(run_dir):
    out, _ = run_dir
    before = (out / "policy.h5").read_bytes()
    r = runner.invoke(app, ["pipeline", str(SAMPLE), "--out", str(out), "--no-simulate"])
    assert r.exit_code == 5 and "pass --force" in r.stderr
    assert (out / "policy.h5").read_bytes() == before


def test_the_report_s_figures_refuse_to_overwrite(run_dir):
    from lwcpl_cli.artifacts.constraints import read_constraints
    from lwcpl_cli.errors import OutputExists
    from lwcpl_cli.workflow.report import plot_spectra

    out, _ = run_dir
    before = (out / "spectra.png").read_bytes()
    with pytest.raises(OutputExists, match="pass --force"):
        plot_spectra(out / "spectra.png", read_constraints(out / "constraints.h5"))
    assert (out / "spectra.png").read_bytes() == before
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temporary folder left behind


def test_failing_step_reports_its_name_and_code(tmp_path):
    (tmp_path / "logs").mkdir()
    (tmp_path / "logs" / "bad.mcap").write_bytes(b"not an mcap at all")
    r = runner.invoke(app, ["pipeline", str(tmp_path / "logs"), "--out", str(tmp_path / "run")])
    assert r.exit_code == 2
    assert r.stderr.startswith("lwcpl: error: pipeline step 'ingest' failed: ")
    assert not (tmp_path / "run" / "dataset.h5").exists()


def test_report_says_where_a_reproduction_leaves_the_receptive_fields(run_dir):
    out, res = run_dir
    left = res["figures"]["reproduction_left_fields_s"]
    assert set(left) == {"wipe_12", "wipe_01", "wipe_02"}
    assert left["wipe_01"] is None and left["wipe_02"] is None  # training demonstrations stay inside
    report = (out / "report.md").read_text()
    for name, t in left.items():
        if t is not None:
            assert f"{name} after {t:.1f} s" in report
        else:
            assert f"{name} after" not in report
    # the share of replay steps (after first contact) inside the fields, recomputed from the
    # stored replay and policy: the report's figure is that share, not any number in [0, 1]
    from lwcpl_cli.artifacts.policy import read_policy
    from lwcpl_cli.artifacts.simulation import read_simulation
    from lwcpl_cli.locally_weighted import FAR_WEIGHT

    fields = read_policy(out / "policy.h5").fields_
    for kind in ("flat", "cylinder"):
        rec = read_simulation(out / f"sim_{kind}.h5")
        after = rec.run["t"] >= rec.metrics["first_contact_s"]
        inside = fields.support(rec.run["q"][after]) >= FAR_WEIGHT
        assert res["figures"]["simulation"][kind]["in_fields_fraction"] == pytest.approx(inside.mean(), abs=1e-12)


def test_the_readme_python_block_runs_on_the_pipeline_output(run_dir):
    import re

    import numpy as np

    out, _ = run_dir
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    block = re.search(r"## From Python.*?```python\n(.*?)```", readme, re.S).group(1)
    scope: dict = {}
    exec(block.replace('"runs/demo/', f'"{out}/'), scope)  # noqa: S102 - the README's own example
    assert scope["pi"].shape == (5, 7) and np.isfinite(scope["pi"]).all()
    assert scope["inside"].all() and scope["N"].shape[1:] == (7, 7)


def test_the_report_says_which_demonstration_came_from_a_damaged_log(tmp_path):
    """A log cut at 90 %: the pipeline completes with exit 3 and report.md lists the loss."""
    logs = tmp_path / "logs"
    logs.mkdir()
    for name in ("wipe_01", "wipe_02", "wipe_03"):
        data = (SAMPLE / f"{name}.mcap").read_bytes()
        (logs / f"{name}.mcap").write_bytes(data[: int(0.9 * len(data))] if name == "wipe_01" else data)
    res = CliRunner().invoke(app, ["-q", "pipeline", str(logs), "--out", str(tmp_path / "run"), "--no-simulate", "--no-gif"])
    assert res.exit_code == 3, res.output
    report = (tmp_path / "run" / "report.md").read_text()
    assert "## Data loss" in report and "wipe_01" in report.split("## Data loss")[1].split("##")[0]



def test_the_report_replays_training_demonstrations_also_with_their_estimated_radii(run_dir):
    """The default latent context radius: the policy stores every training circle's drawn and estimated
    radius; the report replays every shown demonstration given its drawn radius (the headline figures), and
    the training ones also given their estimated radius, and says which is which; the estimates lie nearer
    the 5.00 cm the demonstrators were asked for (sample_logs/truth.h5) than the drawn radii, on average."""
    from lwcpl_cli.artifacts.policy import read_policy
    from lwcpl_cli.artifacts.truth import read_truth

    out, res = run_dir
    policy = read_policy(out / "policy.h5")
    table = policy.context_radii_
    assert policy.context_radius == "latent" and table.shape == (11, 5)
    assert {float(d.circle_radius) for d in read_truth(SAMPLE / "truth.h5").demos.values()} == {0.05}
    assert np.abs(table[:, 4] - 0.05).mean() < 0.5 * np.abs(table[:, 3] - 0.05).mean()
    figs = res["figures"]
    shown = set(figs["reproduction_radius_error"])
    assert shown == {"wipe_12", "wipe_01", "wipe_02"}
    assert set(figs["reproduction_estimated_radius"]) == set(figs["reproduction_radius_error_estimated"]) == {
        "wipe_01", "wipe_02"}  # the held-out one has no estimate
    for name, radius in figs["reproduction_estimated_radius"].items():
        c = policy.demo_circles_[name]
        assert radius == pytest.approx(policy.latent_radius(c.centre, c.radius), abs=1e-15) and radius != c.radius
    assert "Given instead the radius the fit estimated for its circle" in (out / "report.md").read_text()
