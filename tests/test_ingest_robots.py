"""Robots for ingest (issue 11 item 6): named arms of example-robot-data, a URDF reduced to the
chain to its tip frame, the tool offset printed and stored, --joint-map, `info --robots`."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from lwcpl_cli.artifacts.dataset import read_dataset
from lwcpl_cli.cli.app import app
from lwcpl_cli.kinematics import tool_states
from lwcpl_cli.logs.model import JointLog
from lwcpl_cli.logs.writers import write_log
from lwcpl_cli.robots import known_robots, load_robot

runner = CliRunner()
T0 = 1_700_000_000_000_000_000
DOF = {"iiwa": 7, "panda": 7, "kinova": 6, "tiago": 7, "ur5": 6, "ur10": 6, "xarm7": 7, "z1": 6}


def run(*args: str):  # type: ignore[no-untyped-def]
    return runner.invoke(app, list(args))


def _full_model_tool(urdf: Path, tip: str, names: tuple[str, ...], q: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """Tool point from the unreduced URDF (other joints at neutral), by pinocchio directly."""
    import pinocchio as pin

    text = urdf.read_text().replace('type="continuous"', 'type="revolute"')
    model = pin.buildModelFromXML(text)
    data = model.createData()
    qf = pin.neutral(model)
    for name, v in zip(names, q, strict=True):
        qf[model.joints[model.getJointId(name)].idx_q] = v
    pin.framesForwardKinematics(model, data, qf)
    frame = data.oMf[model.getFrameId(tip)]
    return np.asarray(frame.translation + frame.rotation @ offset)


@pytest.mark.parametrize("name", list(DOF))
def test_named_robots_are_their_arms(name: str) -> None:
    r = load_robot(name)
    assert r.nq == DOF[name] and r.tool_offset.tolist() == [0.0, 0.0, 0.1]
    q = np.random.default_rng(0).uniform(-0.5, 0.5, size=r.nq)
    got = tool_states(r, q[None]).position[0]
    spec = known_robots()[name]
    np.testing.assert_allclose(got, _full_model_tool(spec.urdf, r.tip_frame, r.joint_names, q, r.tool_offset), atol=1e-9)


def test_a_urdf_is_reduced_to_the_chain_to_its_tip_frame(tmp_path: Path) -> None:
    urdf = known_robots()["tiago"].urdf.with_name("tiago.urdf")  # with the hand: 50 joints
    r = load_robot(None, urdf=urdf, tip_frame="arm_tool_link")
    assert r.joint_names == ("torso_lift_joint", *(f"arm_{i}_joint" for i in range(1, 8)))
    assert "hand_thumb_joint" in r.locked_joints and "head_1_joint" in r.locked_joints
    assert r.tool_offset.tolist() == [0.0, 0.0, 0.0]  # --urdf: the tip frame is the tool point
    q = np.linspace(0.05, 0.4, 8)
    np.testing.assert_allclose(tool_states(r, q[None]).position[0], _full_model_tool(urdf, "arm_tool_link", r.joint_names, q, np.zeros(3)), atol=1e-9)


def _panda_log(prefix: str) -> JointLog:
    t = np.arange(0, 6.0, 0.01)
    q0 = np.array([0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8])
    q = q0 + 0.2 * np.sin(2 * np.pi * t[:, None] / 4.0 + np.linspace(0, 1, 7))
    fingers = np.full((t.size, 2), 0.02)
    names = tuple(f"{prefix}joint{i}" for i in range(1, 8)) + (f"{prefix}finger_joint1", f"{prefix}finger_joint2")
    return JointLog(names, T0 + np.round(t * 1e9).astype(np.int64), np.hstack([q, fingers]))


def test_joint_map_renames_fr3_joints_for_the_panda(tmp_path: Path) -> None:
    log = _panda_log("fr3_")
    path = write_log(tmp_path / "fr3.mcap", log)
    out = tmp_path / "ds.h5"
    r = run("ingest", str(path), "-o", str(out), "--robot", "panda", "--no-crop", "--no-circle")
    assert r.exit_code == 2 and "--joint-map" in r.stderr and "fr3_joint1" in r.stderr
    r = run("ingest", str(path), "-o", str(out), "--robot", "panda", "--no-crop", "--no-circle", "--joint-map", "fr3_=panda_,gripper=x")
    assert r.exit_code == 0, r.output
    assert "--joint-map: gripper matched no joint" in r.stderr
    assert "robot panda: 7 joints" in r.stdout and "tool offset (0, 0, 0.1) m" in r.stdout
    d = read_dataset(out).demos[0]
    np.testing.assert_allclose(d.q, log.position[:, :7], atol=2e-4)  # smoothed, same joints in order


def test_exact_names_map_too_and_bad_maps_are_usage_errors(tmp_path: Path) -> None:
    log = _panda_log("fr3_")
    path = write_log(tmp_path / "fr3.mcap", log)
    exact = ",".join(f"fr3_joint{i}=panda_joint{i}" for i in range(1, 8))
    r = run("ingest", str(path), "-o", str(tmp_path / "a.h5"), "--robot", "panda", "--no-crop", "--no-circle", "--joint-map", exact)
    assert r.exit_code == 0, r.output
    r = run("ingest", str(path), "-o", str(tmp_path / "b.h5"), "--robot", "panda", "--joint-map", "fr3_")
    assert r.exit_code == 2 and r.stderr.startswith("lwcpl: error: --joint-map 'fr3_': expected old=new")


def test_the_tool_offset_is_stored_and_defaults_to_zero_with_a_urdf(tmp_path: Path) -> None:
    log = _panda_log("panda_")
    path = write_log(tmp_path / "p.mcap", log)
    urdf = known_robots()["panda"].urdf
    out = tmp_path / "ds.h5"
    r = run("ingest", str(path), "-o", str(out), "--urdf", str(urdf), "--tip-frame", "panda_link8", "--no-crop", "--no-circle", "--json")
    assert r.exit_code == 0, r.output
    robot = json.loads(r.stdout)["robot"]
    assert robot["tool_offset"] == [0.0, 0.0, 0.0] and len(robot["joint_names"]) == 7  # fingers are not on the chain
    assert robot["locked_joints"] == ["panda_finger_joint1", "panda_finger_joint2"]
    assert read_dataset(out).robot["tool_offset"].tolist() == [0.0, 0.0, 0.0]
    r = run("ingest", str(path), "-o", str(out), "--force", "--robot", "panda", "--tool-offset", "0.05", "--no-crop", "--no-circle")
    assert r.exit_code == 0 and read_dataset(out).robot["tool_offset"].tolist() == [0.0, 0.0, 0.05]


def test_info_lists_the_robots() -> None:
    r = run("info", "--robots", "--json")
    assert r.exit_code == 0, r.output
    rows = {x["robot"]: x for x in json.loads(r.stdout)["robots"]}
    assert {k: v["dof"] for k, v in rows.items()} == DOF
    assert rows["ur5"]["tip_frame"] == "tool0" and rows["panda"]["locked_joints"] == ["panda_finger_joint1", "panda_finger_joint2"]
    r = run("info")
    assert r.exit_code == 2 and "needs a log (or --robots" in r.stderr
