import h5py
import numpy as np
import pytest

from lwcpl_cli.artifacts.constraints import read_constraints, write_constraints
from lwcpl_cli.artifacts.dataset import read_dataset
from lwcpl_cli.artifacts.hdf5 import provenance
from lwcpl_cli.artifacts.policy import read_policy, write_policy
from lwcpl_cli.errors import ArtifactError, ArtifactNotFound, OutputExists
from lwcpl_cli.workflow.steps import estimate_dataset, fit_policy


@pytest.fixture(scope="module")
def artifacts(tmp_path_factory, robot, truth_demos):
    from conftest import dataset_from_truth

    root = tmp_path_factory.mktemp("art")
    ds = dataset_from_truth(robot, truth_demos)
    from lwcpl_cli.artifacts.dataset import write_dataset

    write_dataset(root / "dataset.h5", ds, provenance=provenance())
    cs = estimate_dataset(ds)
    write_constraints(root / "constraints.h5", cs, provenance=provenance([root / "dataset.h5"]))
    res = fit_policy(cs, exclude=["surface_08"])
    write_policy(root / "policy.h5", res.policy, provenance=provenance([root / "constraints.h5"], seed=0))
    return root, ds, cs, res


def test_dataset_round_trip(artifacts):
    root, ds, *_ = artifacts
    back = read_dataset(root / "dataset.h5")
    assert [d.name for d in back.demos] == [d.name for d in ds.demos]
    for a, b in zip(ds.demos, back.demos, strict=True):
        np.testing.assert_array_equal(a.q, b.q)
        np.testing.assert_array_equal(a.u, b.u)
        np.testing.assert_array_equal(a.circle.centre, b.circle.centre)
    assert {k: v for k, v in back.robot.items() if k != "tool_offset"} == {k: v for k, v in ds.robot.items() if k != "tool_offset"}
    np.testing.assert_array_equal(back.robot["tool_offset"], ds.robot["tool_offset"])


def test_constraints_round_trip(artifacts):
    root, _, cs, _ = artifacts
    back = read_constraints(root / "constraints.h5")
    for a, b in zip(cs.demos, back.demos, strict=True):
        np.testing.assert_array_equal(a.estimate.N, b.estimate.N)
        np.testing.assert_array_equal(a.estimate.W, b.estimate.W)
        assert a.estimate.rank == b.estimate.rank and b.estimate.warnings == []
        assert b.estimate.diagnosis.halves_dN == a.estimate.diagnosis.halves_dN is not None
        assert b.estimate.diagnosis.w_a_min == a.estimate.diagnosis.w_a_min
        assert b.estimate.diagnosis.notes == a.estimate.diagnosis.notes


def test_policy_round_trip_predicts_the_same(artifacts, truth_demos):
    root, _, _, res = artifacts
    back = read_policy(root / "policy.h5")
    d = truth_demos[-1]
    np.testing.assert_array_equal(res.policy.predict(d.q, centre=d.centre, radius=d.radius),
                                  back.predict(d.q, centre=d.centre, radius=d.radius))
    assert back.held_out_ == ["surface_08"] and back.robot.name == "iiwa"


def test_provenance_records_inputs(artifacts):
    root, *_ = artifacts
    with h5py.File(root / "policy.h5") as f:
        assert f.attrs["schema"] == "lwcpl.policy" and f.attrs["schema_version"] == 2
        assert "constraints.h5" in f.attrs["inputs"] and len(f.attrs["inputs"]) > 64
        assert f.attrs["seed"] == 0


def test_same_inputs_give_identical_files(tmp_path, artifacts):
    root, _, cs, res = artifacts
    for name in ("a.h5", "b.h5"):
        write_constraints(tmp_path / name, cs, provenance=provenance([root / "dataset.h5"], command="x"))
    assert (tmp_path / "a.h5").read_bytes() == (tmp_path / "b.h5").read_bytes()


def test_wrong_kind(artifacts):
    root, *_ = artifacts
    with pytest.raises(ArtifactError, match="is a lwcpl.dataset artifact; expected lwcpl.policy"):
        read_policy(root / "dataset.h5")


def test_missing_and_old_schema_version(tmp_path, artifacts):
    root, *_ = artifacts
    for edit, msg in ((lambda f: f.attrs.__delitem__("schema_version"), "has no schema_version"),
                      (lambda f: f.attrs.__setitem__("schema_version", 0), "has schema_version 0, this lwcpl reads 2")):
        p = tmp_path / "p.h5"
        p.write_bytes((root / "policy.h5").read_bytes())
        with h5py.File(p, "a") as f:
            edit(f)
        with pytest.raises(ArtifactError, match=msg):
            read_policy(p)


def test_missing_dataset_inside(tmp_path, artifacts):
    root, *_ = artifacts
    p = tmp_path / "c.h5"
    p.write_bytes((root / "constraints.h5").read_bytes())
    with h5py.File(p, "a") as f:
        del f["demos/surface_00/N"]
    with pytest.raises(ArtifactError, match="/demos/surface_00 lacks dataset 'N'"):
        read_constraints(p)


def test_not_hdf5_and_missing(tmp_path):
    (tmp_path / "x.h5").write_text("hello")
    with pytest.raises(ArtifactError, match="not an HDF5 file"):
        read_dataset(tmp_path / "x.h5")
    with pytest.raises(ArtifactNotFound, match="file not found"):
        read_dataset(tmp_path / "nope.h5")


def test_existing_output_is_kept_and_no_temp_file_left(tmp_path, artifacts):
    root, _, cs, _ = artifacts
    out = tmp_path / "c.h5"
    out.write_text("keep me")
    with pytest.raises(OutputExists, match="pass --force"):
        write_constraints(out, cs)
    assert out.read_text() == "keep me"
    write_constraints(out, cs, force=True)
    read_constraints(out)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.h5"]


def test_failure_while_writing_leaves_nothing(tmp_path, artifacts, monkeypatch):
    _, _, cs, _ = artifacts
    import lwcpl_cli.artifacts.constraints as mod

    def boom(g, d):
        raise RuntimeError("disk full")

    monkeypatch.setattr(mod, "_write_demo", boom)
    with pytest.raises(RuntimeError):
        write_constraints(tmp_path / "c.h5", cs)
    assert list(tmp_path.iterdir()) == []
