"""sample_logs/ is exactly what `lwcpl synth` makes with its recorded seed, and is usable."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from lwcpl_cli.artifacts.truth import read_truth
from lwcpl_cli.synth.truth import derive_truth
from lwcpl_cli.cli.app import app
from lwcpl_cli.logs.joint_log import read_joint_log

SAMPLE = Path(__file__).resolve().parent.parent / "sample_logs"
COMMAND = ["synth", "--out", "{out}", "--orientations", "12", "--seed", "3"]


@pytest.fixture(scope="module")
def regenerated(tmp_path_factory):
    out = tmp_path_factory.mktemp("sample_logs")
    args = [a.replace("{out}", str(out)) for a in COMMAND]
    result = CliRunner().invoke(app, ["-q", *args])
    assert result.exit_code == 0, result.output
    return out


def test_sample_logs_are_small_and_complete():
    files = sorted(SAMPLE.glob("*.mcap"))
    assert len(files) == 12
    assert (SAMPLE / "truth.h5").is_file()
    assert sum(f.stat().st_size for f in SAMPLE.iterdir() if f.is_file()) < 6_000_000


def test_sample_logs_regenerate_to_the_same_data(regenerated):
    for path in sorted(SAMPLE.glob("*.mcap")):
        ours, theirs = read_joint_log(path), read_joint_log(regenerated / path.name)
        assert ours.joint_names == theirs.joint_names
        np.testing.assert_array_equal(ours.t_ns, theirs.t_ns)
        np.testing.assert_array_equal(ours.position, theirs.position)
        np.testing.assert_array_equal(ours.velocity, theirs.velocity)
        np.testing.assert_array_equal(ours.wrench, theirs.wrench)
    a, b = derive_truth(read_truth(SAMPLE / "truth.h5")), derive_truth(read_truth(regenerated / "truth.h5"))
    assert list(a.demos) == [p.stem for p in sorted(SAMPLE.glob("*.mcap"))] == list(b.demos)
    for name in a.demos:
        for key in ("t", "q", "pi", "b", "N"):
            np.testing.assert_array_equal(getattr(a.demos[name], key), getattr(b.demos[name], key))


def test_human_demonstrations_look_like_the_paper():
    truth = derive_truth(read_truth(SAMPLE / "truth.h5"))
    for name, d in truth.demos.items():
        log = read_joint_log(SAMPLE / f"{name}.mcap")
        rate = 1e9 / np.median(np.diff(log.t_ns))
        assert rate == pytest.approx(100.0)
        assert 1800 <= d.n_samples <= 2200
        assert log.t_ns.size == d.n_samples
        contact = d.in_contact
        assert 0.6 < contact.mean() < 0.95 and not contact[0] and not contact[-1]  # approach and retreat
        fz = log.wrench[contact, 2]
        assert 5.0 < fz.mean() < 15.0  # pressing: f_z > 0 (tool on surface, tool axes)
        assert np.abs(log.wrench[~contact, 2]).max() < 0.5  # only sensor noise in the air
        np.testing.assert_allclose(np.einsum("kij,kj->ki", d.A, d.ts), d.b, atol=1e-12)
        # the stated sensor model: 1e-5 rad of white encoder noise on the positions; the
        # velocity is the driver's filtered difference: 3.7 ms late, ≈2.5e-3 rad/s of noise
        noise = log.position - d.q
        assert 0.8e-5 < noise.std() < 1.2e-5 and np.abs(noise).max() < 7e-5
        lagged = np.stack([np.interp(d.t - 1 / (2 * np.pi * 50) - 5e-4, d.t, d.u[:, j]) for j in range(7)], axis=1)
        v_noise = log.velocity - lagged
        assert 1.5e-3 < v_noise.std() < 4e-3
        assert np.abs(v_noise.mean(axis=0)).max() < 1e-3  # no bias beyond the lag
