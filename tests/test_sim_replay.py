"""End to end: a policy learned by `fit-policy` from flat-surface demonstrations, replayed by
`lwcpl simulate` on an unseen flat orientation and on a cylinder (issue 5's Must show)."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from lwcpl_cli.artifacts.dataset import write_dataset
from lwcpl_cli.artifacts.hdf5 import provenance
from lwcpl_cli.artifacts.simulation import RUN_DATASETS, read_simulation
from lwcpl_cli.cli.app import app
from lwcpl_cli.errors import ArtifactError, SimulationError
from lwcpl_cli.robots import load_robot
from lwcpl_cli.sim.replay import ReplayOptions, load_sim_policy, replay
from lwcpl_cli.geometry import normal_from_roll_pitch
from lwcpl_cli.synth.protocol import ProtocolConfig, protocol_dataset

runner = CliRunner()
UNSEEN = (12.0, -22.0)  # roll, pitch in degrees of the unseen flat surface


def _cli(*args: str) -> object:
    return runner.invoke(app, [str(a) for a in args])


@pytest.fixture(scope="module")
def learned(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    """dataset (synthetic, 6 flat orientations) -> estimate-constraints -> fit-policy."""
    d = tmp_path_factory.mktemp("sim")
    ds, truth = protocol_dataset(load_robot("iiwa"), ProtocolConfig(orientations=6, configs=10), seed=0)
    write_dataset(d / "dataset.h5", ds, provenance=provenance())
    r = _cli("estimate-constraints", d / "dataset.h5", "-o", d / "constraints.h5")
    assert r.exit_code == 0, r.output
    # the protocol data follow the literal eq. 36 policy: fit them with the literal regressors
    r = _cli("fit-policy", d / "constraints.h5", "-o", d / "policy.h5", "--width", "2", "--max-models", "60",
             "--regressors", "wiping")
    assert r.exit_code == 0, r.output
    normals = np.array([dt.surface_normal for dt in truth.demos.values()])
    return {"dir": d, "policy": d / "policy.h5", "normals": normals, "dataset": d / "dataset.h5"}


def _replay(path: Path, opts: ReplayOptions) -> tuple[object, object]:
    policy, robot = load_sim_policy(path)
    return replay(policy, robot, opts), robot


def _check_must_show(m: dict[str, float], radius: float) -> None:
    assert m["contact_fraction"] >= 0.995
    assert m["alignment_mean_deg"] <= 1.0
    assert abs(m["force_mean"] - m["force_target"]) <= 0.05 * m["force_target"]
    assert abs(m["circle_radius"] - radius) <= 0.10 * radius


def test_unseen_orientation_is_not_in_training(learned: dict) -> None:
    n = normal_from_roll_pitch(*np.radians(UNSEEN))
    angles = np.degrees(np.arccos(np.clip(learned["normals"] @ n, -1, 1)))
    assert angles.min() > 5.0


def test_flat_unseen_orientation_meets_the_figures(learned: dict) -> None:
    res, _ = _replay(learned["policy"], ReplayOptions(roll=UNSEEN[0], pitch=UNSEEN[1], duration=4.0))
    _check_must_show(res.metrics.as_dict(), res.radius)
    assert res.radius == pytest.approx(0.05)  # the demonstrated radius is the default


def test_cylinder_r04_meets_the_figures(learned: dict) -> None:
    res, _ = _replay(learned["policy"], ReplayOptions(surface="cylinder", radius=0.4, duration=4.0))
    _check_must_show(res.metrics.as_dict(), res.radius)


@pytest.mark.parametrize(
    "opts",
    [
        ReplayOptions(surface="cylinder", radius=0.4, roll=40.0, duration=3.0),
        ReplayOptions(surface="sphere", radius=0.4, pitch=-40.0, duration=3.0),
        ReplayOptions(surface="cylinder", radius=0.4, axis=(0.0, 1.0, 0.0), tilt=30.0, duration=3.0),
    ],
    ids=["cylinder-tilted-40", "sphere-tilted-40", "cylinder-axis-y-start-tilt-30"],
)
def test_curved_surfaces_far_from_training(learned: dict, opts: ReplayOptions) -> None:
    res, _ = _replay(learned["policy"], opts)
    _check_must_show(res.metrics.as_dict(), res.radius)


def test_context_from_the_command_line_is_followed(learned: dict) -> None:
    res0, _ = _replay(learned["policy"], ReplayOptions(duration=0.6))
    centre = res0.position[res0.first_contact] + np.array([0.01, 0.0, 0.0])
    res, _ = _replay(learned["policy"], ReplayOptions(duration=4.0, centre=tuple(centre), circle_radius=0.04))
    assert np.allclose(res.centre, centre)
    assert res.metrics.circle_radius == pytest.approx(0.04, rel=0.1)
    assert res.metrics.circle_centre_offset < 0.005


def test_pinv_inverse_keeps_contact_but_shrinks_the_circle(learned: dict) -> None:
    # SIM_NOTES: pinv(J_F) lets alignment rotations slide the tool point; measured here it
    # holds the force but distorts the null-space motion, which is why `right` is the default
    res, _ = _replay(learned["policy"], ReplayOptions(roll=UNSEEN[0], pitch=UNSEEN[1], duration=4.0, inverse="pinv"))
    m = res.metrics
    assert m.contact_fraction >= 0.995 and abs(m.force_mean - 10.0) < 0.5
    assert m.circle_radius < 0.9 * res.radius


def test_never_reaching_the_surface_is_a_simulation_error(learned: dict) -> None:
    with pytest.raises(SimulationError, match=r"never reached the flat surface within 0.5 s \(still"):
        _replay(learned["policy"], ReplayOptions(duration=0.5, standoff=0.2))


def test_out_of_reach_surface_is_a_simulation_error(learned: dict) -> None:
    with pytest.raises(SimulationError, match="out of the robot's reach"):
        _replay(learned["policy"], ReplayOptions(duration=0.5, apex=(2.0, 0.0, 0.3)))


def test_cli_writes_artifact_mcap_and_plot(learned: dict, tmp_path: Path) -> None:
    out, mc, png = tmp_path / "sim.h5", tmp_path / "sim.mcap", tmp_path / "sim.png"
    r = _cli("simulate", learned["policy"], "--surface", "sphere", "--radius", "0.5", "--duration", "1.5",
             "-o", out, "--mcap", mc, "--plot", png, "--json")
    assert r.exit_code == 0, r.output
    report = json.loads(r.stdout)
    rec = read_simulation(out)
    k = rec.n_steps
    assert k == 360 and set(rec.run) == set(RUN_DATASETS)
    assert rec.run["q"].shape == (k, 7) and rec.run["tool_orientation"].shape == (k, 4)
    assert rec.surface["kind"] == "sphere" and rec.surface["radius"] == 0.5
    timing = ("wall_seconds", "real_time_factor")  # printed, not stored: artifacts are reproducible
    assert rec.metrics == pytest.approx({k: v for k, v in report["metrics"].items() if k not in timing})
    assert rec.run["contact"][rec.first_contact:].mean() >= 0.995
    assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"
    _check_mcap(mc, k, rec)


def _check_mcap(path: Path, k: int, rec: object) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    counts: dict[str, int] = {}
    last: dict[str, object] = {}
    with open(path, "rb") as fh:
        for schema, channel, _, msg in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            last[schema.name] = msg
    for topic in ("/joint_states", "/ft_sensor/wrench", "/tool_pose", "/tf", "/alignment_error"):
        assert counts[topic] == k, topic  # per step; the scene's other topics: tests/test_sim_scene.py
    assert {"/tf_static", "/robot_description", "/surface", "/tool_path", "/contact_force"} <= set(counts)
    js = last["sensor_msgs/msg/JointState"]
    assert list(js.position) == pytest.approx(rec.run["q"][-1].tolist())  # type: ignore[attr-defined]
    ws = last["geometry_msgs/msg/WrenchStamped"]
    assert ws.wrench.force.z == pytest.approx(rec.run["wrench"][-1, 2])  # type: ignore[attr-defined]
    ps = last["geometry_msgs/msg/PoseStamped"]
    assert ps.pose.orientation.w == pytest.approx(rec.run["tool_orientation"][-1, 3])  # type: ignore[attr-defined]


def test_same_inputs_give_the_same_artifact(learned: dict, tmp_path: Path) -> None:
    for name in ("a.h5", "b.h5"):
        r = _cli("simulate", learned["policy"], "--surface", "cylinder", "--duration", "0.8", "-o", tmp_path / name, "-q")
        assert r.exit_code == 0, r.output
    a, b = read_simulation(tmp_path / "a.h5"), read_simulation(tmp_path / "b.h5")
    assert all(np.array_equal(a.run[k], b.run[k]) for k in RUN_DATASETS)
    assert a.metrics == b.metrics


def test_cli_gates_exit_1_after_writing(learned: dict, tmp_path: Path) -> None:
    out = tmp_path / "sim.h5"
    r = _cli("simulate", learned["policy"], "--duration", "0.8", "--max-alignment", "0.0001", "-o", out)
    assert r.exit_code == 1 and "simulation gate failed: alignment_mean_deg" in r.stderr
    assert out.exists()


def test_cli_too_high_torque_gain_fails_the_check(learned: dict) -> None:
    r = _cli("simulate", learned["policy"], "--duration", "2", "--kp", "0.01,200,200", "--check", "-q")
    assert r.exit_code == 1 and "simulation gate failed" in r.stderr


def test_cli_refuses_to_overwrite(learned: dict, tmp_path: Path) -> None:
    out = tmp_path / "sim.h5"
    out.write_bytes(b"keep me")
    r = _cli("simulate", learned["policy"], "--duration", "0.5", "-o", out)
    assert r.exit_code == 5 and "pass --force" in r.stderr
    assert out.read_bytes() == b"keep me"


@pytest.mark.parametrize(
    ("args", "code", "message"),
    [
        (["--surface", "torus"], 2, "unknown surface 'torus'; expected one of flat, cylinder, sphere"),
        (["--normal", "0,0"], 2, "--normal expects three comma-separated numbers"),
        (["--normal", "0,0,1", "--roll", "10"], 2, "either as --normal or as --roll/--pitch"),
        (["--inverse", "transpose"], 2, "unknown inverse 'transpose'; expected one of right, pinv"),
        (["--standoff", "0.3", "--duration", "0.3"], 7, "never reached the flat surface"),
    ],
)
def test_cli_bad_input(learned: dict, args: list[str], code: int, message: str) -> None:
    r = _cli("simulate", learned["policy"], *args)
    assert r.exit_code == code, r.output
    assert message in r.stderr and r.stderr.count("\n") == 1


def test_cli_missing_policy_is_a_usage_error(tmp_path: Path) -> None:
    r = _cli("simulate", tmp_path / "nope.h5")
    assert r.exit_code == 2 and "file not found" in r.stderr


def test_cli_refuses_another_schema(learned: dict) -> None:
    r = _cli("simulate", learned["dataset"], "--duration", "0.5")
    assert r.exit_code == 4 and "expected lwcpl.policy" in r.stderr


def test_policy_of_another_robot_is_refused(learned: dict, tmp_path: Path) -> None:
    panda = load_robot("panda")
    p = tmp_path / "panda_policy.h5"
    p.write_bytes(Path(learned["policy"]).read_bytes())
    with h5py.File(p, "r+") as f:
        desc = panda.describe()
        for key in ("robot", "urdf", "urdf_sha256", "tip_frame"):
            f.attrs[key] = desc[key]
        f.attrs["joint_names"] = json.dumps(desc["joint_names"])
    with pytest.raises(ArtifactError, match="learned for robot 'panda'; lwcpl simulate has only the KUKA iiwa"):
        load_sim_policy(p)
    r = _cli("simulate", p, "--duration", "0.5")
    assert r.exit_code == 4 and "learned for robot 'panda'" in r.stderr


def test_replay_far_from_the_receptive_fields_is_reported(learned: dict) -> None:
    from lwcpl_cli.locally_weighted import ReceptiveFields
    from lwcpl_cli.sim.replay import build_config
    from lwcpl_cli.sim.run import simulate

    policy, robot = load_sim_policy(learned["policy"])
    opts = ReplayOptions(roll=UNSEEN[0], pitch=UNSEEN[1], duration=1.0)
    config = build_config(opts, policy, robot)
    inside = simulate(robot, policy, config).metrics.in_fields_fraction
    assert 0.0 < inside <= 1.0
    f = policy.fields_
    policy.fields_ = ReceptiveFields(f.centres + 10 * f.widths, f.widths)  # every centre 10 widths away
    with pytest.warns(UserWarning, match=r"100.0 % of the steps after first contact were far from every receptive field"):
        res = simulate(robot, policy, config)
    assert res.metrics.in_fields_fraction == 0.0
