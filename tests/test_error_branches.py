"""The error branches REVIEW §5 found untested: each asserts the exact message and the exit
code (on the command line) or the exception class and message (in the library)."""

from __future__ import annotations

import re
import shutil
from pathlib import Path
from types import SimpleNamespace

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from lwcpl_cli.cli.app import app
from lwcpl_cli.errors import ArtifactError, EstimationError, UsageError

SAMPLE_LOG = Path(__file__).resolve().parents[1] / "sample_logs" / "wipe_01.mcap"
runner = CliRunner()


def run(*args):
    return runner.invoke(app, [str(a) for a in args])


def one_line_error(result, code: int, message: str) -> None:
    """Exit ``code`` and exactly ``lwcpl: error: <message>`` on stderr, no traceback."""
    assert result.exit_code == code, (result.exit_code, result.stdout, result.stderr)
    assert result.stderr.strip().splitlines() == [f"lwcpl: error: {message}"], result.stderr
    assert "Traceback" not in result.stderr


@pytest.fixture(scope="module")
def two_demos(tmp_path_factory, robot, truth_demos):
    """A dataset and its constraints for two demonstrations (surface_00, surface_01)."""
    from conftest import dataset_from_truth

    from lwcpl_cli.artifacts.dataset import write_dataset

    folder = tmp_path_factory.mktemp("two_demos")
    ds, cs = folder / "dataset.h5", folder / "constraints.h5"
    write_dataset(ds, dataset_from_truth(robot, truth_demos[:2]),
                  provenance={"command": "test", "inputs": "[]", "seed": 7, "lwcpl_version": "test"})
    r = run("-q", "estimate-constraints", ds, "-o", cs)
    assert r.exit_code == 0, r.stderr
    return ds, cs


# --- command line: options checked before any work -----------------------------------------


@pytest.mark.parametrize("trim", ["0.5", "-0.1"])
def test_estimate_trim_out_of_range_exit_2_no_output(two_demos, tmp_path, trim):
    ds, _ = two_demos
    out = tmp_path / "c.h5"
    one_line_error(run("estimate-constraints", ds, "-o", out, "--trim", trim), 2,
                   f"--trim must be in [0, 0.5), got {float(trim)}")
    assert not out.exists()


def test_benchmark_sizes_not_integers_exit_2():
    one_line_error(run("benchmark", "--parts", "closed-form", "--sizes", "150,abc"), 2,
                   "--sizes expects comma-separated integers, got '150,abc'")


def test_benchmark_sizes_below_one_exit_2():
    # was exit 6 "demonstration: 0 samples, fewer than the 19 regressors": a usage error
    one_line_error(run("benchmark", "--parts", "closed-form", "--trials", "1", "--sizes", "150,0"), 2,
                   "--sizes must be positive sample counts, got 150, 0")


def test_ingest_end_before_start_exit_2_no_output(tmp_path):
    out = tmp_path / "d.h5"
    one_line_error(run("ingest", SAMPLE_LOG, "-o", out, "--start", "5", "--end", "2"), 2,
                   "--end (2.0) must be after --start (5.0)")
    assert not out.exists()


@pytest.mark.parametrize("smooth", ["-1", "nan"])
def test_ingest_smoothing_window_exit_2(tmp_path, smooth):
    r = run("ingest", SAMPLE_LOG, "-o", tmp_path / "d.h5", "--smooth", smooth)
    if smooth == "nan":  # every numeric option refuses nan at parse time (README, exit 2)
        assert r.exit_code == 2 and len(r.stderr.strip().splitlines()) == 1 and "nan" in r.stderr
    else:
        one_line_error(r, 2, "--smooth must be a finite window >= 0 s, got -1.0")


# --- command line: fit-policy and evaluate on the demonstrations they are given ---------------


def test_fit_every_demonstration_excluded_exit_2_no_output(two_demos, tmp_path):
    _, cs = two_demos
    out = tmp_path / "p.h5"
    one_line_error(run("fit-policy", cs, "-o", out, "--exclude", "surface_00", "--exclude", "surface_01"), 2,
                   "every demonstration is excluded; nothing is left to fit")
    assert not out.exists()


def test_evaluate_held_out_when_the_policy_has_none_exit_2(two_demos, tmp_path):
    _, cs = two_demos
    policy = tmp_path / "p.h5"
    assert run("-q", "fit-policy", cs, "-o", policy, "--regressors", "linear").exit_code == 0
    one_line_error(run("evaluate", policy, cs, "--demos", "held-out"), 2,
                   "the policy has no held-out demonstrations in this data; use --demos all")


def test_truth_that_does_not_span_the_demonstration():
    from lwcpl_cli.workflow.steps import truth_at

    demo = SimpleNamespace(name="d", t=np.linspace(0.0, 3.0, 4), q=np.zeros((4, 7)))
    truth = SimpleNamespace(demos={"d": SimpleNamespace(t=np.linspace(0.5, 2.0, 5), q=np.zeros((5, 7)))})
    with pytest.raises(UsageError) as exc:
        truth_at(truth, demo)
    assert str(exc.value) == "demo 'd' spans 0.000-3.000 s, outside its truth (0.500-2.000 s)"


# --- library: the circle, the policy, the constraint ---------------------------------------


def test_circle_with_too_few_laps():
    from lwcpl_cli.ingest.circle import NotCircular, fit_circle

    a = np.linspace(0.0, np.pi, 100)  # half a lap of a 5 cm circle
    points = np.c_[0.05 * np.cos(a), 0.05 * np.sin(a), np.zeros_like(a)]
    with pytest.raises(NotCircular) as exc:
        fit_circle(points, min_laps=1)
    assert str(exc.value) == "the path covers only 0.50 laps of its circle (at least 1 needed)"
    assert exc.value.exit_code == 6
    fit_circle(points, min_laps=0.4)  # the same half lap is enough when asked for less


@pytest.fixture(scope="module")
def small_q():
    return np.random.default_rng(0).normal(scale=0.3, size=(50, 7))


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        # the library names its parameters; the CLI maps them to flags
        ({"width": 0.0}, "width must be positive, got 0.0"),
        ({"width": -1.0}, "width must be positive, got -1.0"),
        ({"max_models": 0}, "max_models and the initial model count must be at least 1"),
        ({"initial_models": 0}, "max_models and the initial model count must be at least 1"),
    ],
)
def test_policy_parameters(robot, small_q, kw, message):
    from lwcpl_cli.locally_weighted import LocallyWeightedPolicy

    with pytest.raises(UsageError) as exc:
        LocallyWeightedPolicy(robot, method="dpl", regressors="linear", **kw).fit(small_q, small_q)
    assert str(exc.value) == message


def test_policy_fit_q_and_y_of_different_shapes(robot, small_q):
    from lwcpl_cli.locally_weighted import LocallyWeightedPolicy

    with pytest.raises(EstimationError) as exc:
        LocallyWeightedPolicy(robot, method="dpl", regressors="linear").fit(small_q, small_q[:, :6])
    assert str(exc.value) == "expected q and y of the same shape (K, n), got (50, 7) and (50, 6)"


@pytest.mark.parametrize("where", ["q", "y"])
def test_policy_fit_refuses_nan(robot, small_q, where):
    from lwcpl_cli.locally_weighted import LocallyWeightedPolicy

    q, y = small_q.copy(), small_q.copy()
    (q if where == "q" else y)[3, 2] = np.nan
    with pytest.raises(EstimationError) as exc:
        LocallyWeightedPolicy(robot, method="dpl", regressors="linear").fit(q, y)
    assert str(exc.value) == "training data hold NaN or infinite values"


def test_constraint_q_and_u_of_different_shapes(robot):
    from lwcpl_cli.constraints import estimate_constraint

    with pytest.raises(EstimationError) as exc:
        estimate_constraint(robot, np.zeros((30, 7)), np.ones((30, 6)), name="d")
    assert str(exc.value) == "d: expected q and u of the same shape (K, n), got (30, 7) and (30, 6)"


def test_constraint_wrong_joint_count(robot):
    from lwcpl_cli.constraints import estimate_constraint

    with pytest.raises(EstimationError) as exc:
        estimate_constraint(robot, np.zeros((30, 6)), np.ones((30, 6)), name="d")
    assert str(exc.value) == "d: q has 6 joints, the robot iiwa has 7"


# --- robots ---------------------------------------------------------------------------------


def test_urdf_not_found(tmp_path):
    from lwcpl_cli.robots import load_robot

    missing = tmp_path / "arm.urdf"
    with pytest.raises(UsageError) as exc:
        load_robot(urdf=missing, tip_frame="tool")
    assert str(exc.value) == f"URDF not found: {missing}"


def test_urdf_that_does_not_parse(tmp_path):
    from lwcpl_cli.robots import load_robot

    bad = tmp_path / "arm.urdf"
    bad.write_text('<robot name="arm"><link name=')
    with pytest.raises(UsageError) as exc:
        load_robot(urdf=bad, tip_frame="tool")
    # the rest is pinocchio's own text
    assert str(exc.value).startswith(f"cannot parse URDF {bad}: ")


def test_urdf_without_joint_limits_is_one_stderr_line_with_urdfdoms_reason(tmp_path):
    # urdfdom writes its reasons to fd 2 (not sys.stderr), so only a real process shows them
    import subprocess
    import sys

    bad = tmp_path / "arm.urdf"
    bad.write_text('<robot name="x"><link name="a"/><link name="b"/><joint name="j" type="revolute">'
                   '<parent link="a"/><child link="b"/></joint></robot>')
    run = subprocess.run([sys.executable, "-m", "lwcpl_cli", "ingest", str(SAMPLE_LOG), "-o", str(tmp_path / "ds.h5"),
                          "--urdf", str(bad), "--tip-frame", "b"], capture_output=True, text=True, timeout=120)
    assert run.returncode == 2
    assert run.stderr.splitlines() == [
        f"lwcpl: error: cannot parse URDF {bad}: The file {bad} does not contain a valid URDF model. "
        "(Joint [j] is of type REVOLUTE but it does not specify limits)"]
    assert not (tmp_path / "ds.h5").exists()


def test_artifact_robot_with_other_joint_names(robot):
    from lwcpl_cli.robots import robot_from_description

    desc = robot.describe()
    desc["joint_names"] = list(reversed(robot.joint_names))
    with pytest.raises(ArtifactError) as exc:
        robot_from_description(desc, where="policy.h5")
    assert str(exc.value) == (f"policy.h5: its joint names {list(reversed(robot.joint_names))!r} do not match "
                              f"the iiwa model's {list(robot.joint_names)!r}")
    assert exc.value.exit_code == 4


# --- log decoders ---------------------------------------------------------------------------


def test_unsupported_message_encoding():
    from lwcpl_cli.logs.decoders import DecoderTable
    from lwcpl_cli.logs.errors import UnsupportedEncoding

    with pytest.raises(UnsupportedEncoding) as exc:
        DecoderTable().get("msgpack", None)
    assert str(exc.value) == "message encoding 'msgpack' is not supported; lwcpl decodes cdr, ros1, json, protobuf"


def test_schema_the_decoder_cannot_parse():
    from mcap.records import Schema

    from lwcpl_cli.logs.decoders import DecoderTable
    from lwcpl_cli.logs.errors import UnsupportedEncoding

    schema = Schema(id=1, name="pkg/msg/Thing", encoding="ros2msg", data=b"!! not a message definition")
    with pytest.raises(UnsupportedEncoding) as exc:
        DecoderTable().get("cdr", schema)
    assert re.fullmatch(r"cannot build a cdr decoder for schema 'pkg/msg/Thing': .+", str(exc.value))


def test_schema_encoding_with_no_decoder():
    from mcap.records import Schema

    from lwcpl_cli.logs.decoders import DecoderTable
    from lwcpl_cli.logs.errors import UnsupportedEncoding

    schema = Schema(id=2, name="pkg/msg/Thing", encoding="jsonschema", data=b"{}")  # CDR payloads need ros2msg
    with pytest.raises(UnsupportedEncoding) as exc:
        DecoderTable().get("cdr", schema)
    assert str(exc.value) == "no cdr decoder for schema 'pkg/msg/Thing'"


# --- artifacts: a required attribute or group missing --------------------------------------


@pytest.mark.parametrize(
    ("damage", "message"),
    [
        (lambda f: f.attrs.__delitem__("tip_frame"), "/ lacks attribute 'tip_frame'"),
        (lambda f: f["demos/surface_00"].attrs.__delitem__("rate_hz"), "/demos/surface_00 lacks attribute 'rate_hz'"),
        (lambda f: f.__delitem__("demos"), "missing group /demos"),
        (lambda f: [f["demos"].__delitem__(n) for n in list(f["demos"])], "no group matches /demos/*"),
    ],
    ids=["root attribute", "demo attribute", "group", "no demo group"],
)
def test_dataset_missing_attribute_or_group_exit_4(two_demos, tmp_path, damage, message):
    from lwcpl_cli.artifacts.dataset import read_dataset

    ds = tmp_path / "dataset.h5"
    shutil.copy(two_demos[0], ds)
    with h5py.File(ds, "a") as f:
        damage(f)
    with pytest.raises(ArtifactError) as exc:
        read_dataset(ds)
    assert str(exc.value) == f"{ds}: {message}"
    out = tmp_path / "c.h5"
    one_line_error(run("estimate-constraints", ds, "-o", out), 4, f"{ds}: {message}")
    assert not out.exists()


def test_fit_width_names_the_flag_on_the_command_line(two_demos, tmp_path):
    _, cs = two_demos
    out = tmp_path / "p.h5"
    one_line_error(run("fit-policy", cs, "-o", out, "--width", "0"), 2, "--width must be positive, got 0.0")
    assert not out.exists()
