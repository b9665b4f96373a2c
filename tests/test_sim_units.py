"""Units of lwcpl_cli.sim: surfaces, the eqs. 38-39 controller, metrics, the world, the artifact."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest

from lwcpl_cli.artifacts.simulation import SimulationRecord, read_simulation, write_simulation
from lwcpl_cli.errors import ArtifactError, OutputExists, UsageError
from lwcpl_cli.kinematics import tool_states
from lwcpl_cli.robots import load_robot
from lwcpl_cli.sim.controller import (
    SELECT,
    AlignmentController,
    ControllerSpec,
    INVERSES,
    clip_speed,
    force_error,
    force_task_jacobian,
    tool_axes_jacobian,
)
from lwcpl_cli.sim.metrics import alignment_error_deg, fit_circle
from lwcpl_cli.sim.policy_adapter import CirclePolicy, check_policy_robot
from lwcpl_cli.sim.run import Q_HOME, SimulationConfig, simulate, start_configuration
from lwcpl_cli.geometry import normal_from_roll_pitch, perpendicular_axes
from lwcpl_cli.sim.surfaces import make_surface, quaternion_from_z
from lwcpl_cli.sim.world import SpongeSpec, tool_urdf

ROBOT = load_robot("iiwa")


@pytest.fixture(scope="module")
def states() -> object:
    rng = np.random.default_rng(3)
    return tool_states(ROBOT, Q_HOME + rng.uniform(-0.3, 0.3, (5, 7)))


# --- surfaces -----------------------------------------------------------------------------


@pytest.mark.parametrize("z", [[0, 0, 1], [0, 0, -1], [0.3, -0.5, 0.8], [1, 0, 0]])
def test_quaternion_from_z_turns_z_onto_the_vector(z: list[float]) -> None:
    from scipy.spatial.transform import Rotation

    n = np.asarray(z, float) / np.linalg.norm(z)
    assert Rotation.from_quat(quaternion_from_z(n)).apply([0, 0, 1]) == pytest.approx(n, abs=1e-12)


@pytest.mark.parametrize("roll, pitch", [(12, -22), (0, 0), (90, 0), (-35, 60)])
def test_roll_pitch_normal_is_roll_about_x_then_pitch_about_y(roll: float, pitch: float) -> None:
    from scipy.spatial.transform import Rotation

    want = Rotation.from_euler("xy", [roll, pitch], degrees=True).apply([0, 0, 1])
    assert normal_from_roll_pitch(np.radians(roll), np.radians(pitch)) == pytest.approx(want, abs=1e-15)


def test_roll_pitch_normal_by_hand() -> None:
    # roll 90° about x turns z onto −y; pitch 90° about y turns z onto +x
    assert normal_from_roll_pitch(np.pi / 2, 0.0) == pytest.approx([0, -1, 0], abs=1e-15)
    assert normal_from_roll_pitch(0.0, np.pi / 2) == pytest.approx([1, 0, 0], abs=1e-15)


@pytest.mark.parametrize("v, helper", [([0, 0, 1], 0), ([0.3, -0.5, 0.8], 0), ([1, 0, 0], 0), ([0, 0, -1], 1), ([0.1, 0.95, 0.3], 1)])
def test_perpendicular_axes_are_a_right_handed_frame_with_the_vector(v: list[float], helper: int) -> None:
    v = np.asarray(v, float) / np.linalg.norm(v)
    e1, e2 = perpendicular_axes(v, helper)
    np.testing.assert_allclose(np.stack([e1, e2, v]) @ np.stack([e1, e2, v]).T, np.eye(3), atol=1e-15)
    np.testing.assert_allclose(np.cross(e1, e2), v, atol=1e-15)
    if abs(v[helper]) < 0.9:  # e1 lies in span(helper axis, v): the helper axis tilted with v
        assert np.linalg.det(np.stack([e1, np.eye(3)[helper], v])) == pytest.approx(0.0, abs=1e-15)


def test_curved_surface_normals_and_distances() -> None:
    cyl = make_surface("cylinder", [0.6, 0, 0.3], [0, 0, 1], radius=0.4, axis=[1, 0, 0])
    p = np.array([[0.7, 0.4 * np.sin(0.3), 0.3 - 0.4 + 0.4 * np.cos(0.3) + 0.01]])
    assert cyl.normals_at(p)[0] == pytest.approx([0, np.sin(0.3), np.cos(0.3)], abs=1e-2)
    assert cyl.distance(p)[0] == pytest.approx(0.01, abs=1e-3)
    sph = make_surface("sphere", [0.6, 0, 0.3], [0, 0, 1], radius=0.5)
    assert sph.distance(np.array([[0.6, 0, 0.32]]))[0] == pytest.approx(0.02)
    flat = make_surface("flat", [0, 0, 0], [0, 0, 2])
    assert flat.normal == pytest.approx([0, 0, 1])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"kind": "torus"}, "unknown surface 'torus'; expected one of flat, cylinder, sphere"),
        ({"kind": "flat", "normal": [0, 0, 0]}, "surface normal must not be zero"),
        ({"kind": "sphere", "radius": 0.0}, "expected a surface radius above 0.05 m"),
        ({"kind": "cylinder", "axis": [0, 0, 3]}, "must not be parallel to the surface normal"),
    ],
)
def test_bad_surfaces(kwargs: dict, match: str) -> None:
    args = {"apex": [0.6, 0, 0.3], "normal": [0, 0, 1], **kwargs}
    kind = args.pop("kind")
    with pytest.raises(UsageError, match=match):
        make_surface(kind, **args)


# --- controller (eqs. 38-39) --------------------------------------------------------------


def test_force_task_jacobian_is_eq_39(states: object) -> None:
    for k in range(5):
        rot, jac = states.rotation[k], states.jacobian[k]
        x, y, z = rot.T
        zero = np.zeros(3)
        blocks = np.array([np.r_[z, zero], np.r_[zero, x], np.r_[zero, y]])
        assert force_task_jacobian(rot, jac) == pytest.approx(blocks @ jac, abs=1e-12)


def test_force_error_is_eq_38() -> None:
    w = np.array([0.1, 0.2, 7.0, 0.3, -0.4, 0.5])
    assert force_error(w, 10.0) == pytest.approx([3.0, -0.3, 0.4])


@pytest.mark.parametrize("name", sorted(INVERSES))
def test_both_inverses_are_right_inverses_with_a_null_space(name: str, states: object) -> None:
    rng = np.random.default_rng(0)
    for k in range(5):
        j6 = tool_axes_jacobian(states.rotation[k], states.jacobian[k])
        jf = j6[SELECT]
        inv = INVERSES[name](j6, 1e-6)
        assert jf @ inv == pytest.approx(np.eye(3), abs=1e-6)
        pi = rng.normal(size=7)
        assert jf @ (pi - inv @ (jf @ pi)) == pytest.approx(np.zeros(3), abs=1e-6)


def test_right_inverse_asks_for_no_slide_and_pinv_does(states: object) -> None:
    b = np.array([0.0, 0.5, 0.0])  # a pure alignment rotation about x_T
    j6 = tool_axes_jacobian(states.rotation[0], states.jacobian[0])
    twist_right = j6 @ INVERSES["right"](j6, 1e-6) @ b
    twist_pinv = j6 @ INVERSES["pinv"](j6, 1e-6) @ b
    assert twist_right == pytest.approx(np.r_[0, 0, 0, 0.5, 0, 0], abs=1e-6)
    assert np.linalg.norm(twist_pinv[:2]) > 0.01  # the tool point slides sideways


def test_controller_clips_and_validates() -> None:
    assert np.abs(clip_speed(np.array([3.0, -1.0]), 1.5)).max() == pytest.approx(1.5)
    assert clip_speed(np.array([3.0, -1.0]), 1.5)[1] == pytest.approx(-0.5)
    with pytest.raises(UsageError, match="unknown inverse 'svd'; expected one of right, pinv"):
        ControllerSpec(inverse="svd")
    with pytest.raises(UsageError, match="positive force target"):
        ControllerSpec(force_target=0.0)


def test_d_term_uses_the_error_change() -> None:
    c = AlignmentController(ControllerSpec(kp=(0, 0, 0), kd=(1.0, 0, 0)), dt=0.5)
    c.task(np.zeros(6))
    assert c.task(np.r_[0, 0, 1.0, 0, 0, 0])[0] == pytest.approx(-2.0)


# --- metrics ------------------------------------------------------------------------------


def test_fit_circle_recovers_a_tilted_circle() -> None:
    rng = np.random.default_rng(1)
    n = normal_from_roll_pitch(np.radians(30), np.radians(20))
    e1 = np.cross(n, [0, 1, 0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    th = rng.uniform(0, 2 * np.pi, 200)
    c = np.array([0.5, 0.1, 0.3])
    pts = c + 0.05 * (np.outer(np.cos(th), e1) + np.outer(np.sin(th), e2)) + rng.normal(0, 1e-4, (200, 3))
    fit = fit_circle(pts)
    assert fit.radius == pytest.approx(0.05, abs=2e-4)
    assert fit.centre == pytest.approx(c, abs=2e-4)
    assert abs(fit.normal @ n) == pytest.approx(1.0, abs=1e-4)


def test_alignment_error_is_the_angle_to_the_inward_normal() -> None:
    flat = make_surface("flat", [0, 0, 0], [0, 0, 1])
    a = np.radians(3.0)
    rot = np.array([np.column_stack([[1, 0, 0], [0, -np.cos(a), np.sin(a)], [0, np.sin(a), -np.cos(a)]])])
    assert alignment_error_deg(rot, np.zeros((1, 3)), flat)[0] == pytest.approx(3.0)


# --- world and loop -----------------------------------------------------------------------


def test_sponge_is_19_spheres_whose_outer_points_are_the_tool_point() -> None:
    c = SpongeSpec().centres(ROBOT.tool_offset)
    assert c.shape == (19, 3)
    assert c[:, 2] + SpongeSpec().sphere_radius == pytest.approx(np.full(19, ROBOT.tool_offset[2]))
    assert len(np.unique(np.round(c[:, :2], 9), axis=0)) == 19
    urdf = tool_urdf(ROBOT, SpongeSpec())
    assert urdf.count("<sphere ") == 19 and 'filename="meshes/' not in urdf


def test_force_task_alone_presses_with_the_target_force() -> None:
    s = make_surface("flat", tool_states(ROBOT, Q_HOME[None]).position[0], normal_from_roll_pitch(np.radians(15), np.radians(10)))
    res = simulate(ROBOT, None, SimulationConfig(surface=s, duration=1.5, controller=ControllerSpec(force_target=8.0)))
    tail = res.wrench[-120:]
    assert tail[:, 2].mean() == pytest.approx(8.0, rel=0.02)  # f_z > 0: the tool presses on the surface
    assert np.abs(tail[:, 3:5]).max() < 0.01
    assert res.contact[res.first_contact:].all() and res.contact_points[-1] == 19


def test_sensor_noise_is_seeded_and_the_filter_is_first_order() -> None:
    from lwcpl_cli.sim.world import SensorSpec, World

    s = make_surface("flat", [0.6, 0, 0.0], [0, 0, 1])
    with World(ROBOT, s, sensor=SensorSpec(force_noise=0.5, alpha=0.25), seed=4) as a, World(
        ROBOT, s, sensor=SensorSpec(force_noise=0.5, alpha=0.25), seed=4
    ) as b:
        ya = [a._measure(np.r_[0, 0, 10.0, 0, 0, 0]) for _ in range(200)]
        yb = [b._measure(np.r_[0, 0, 10.0, 0, 0, 0]) for _ in range(200)]
    fz = np.array(ya)[:, 2]
    assert np.array_equal(ya, yb)
    assert fz[50:].mean() == pytest.approx(10.0, abs=0.15)
    assert fz[50:].std() < 0.5 * 0.5  # filtered: std √(α/(2−α)) ≈ 0.38 of the raw noise


def test_stand_in_policy_wipes_a_tilted_start_into_alignment() -> None:
    s = make_surface("cylinder", tool_states(ROBOT, Q_HOME[None]).position[0], [0, 0, 1], radius=0.3)
    cfg = SimulationConfig(surface=s, duration=3.0, tilt_deg=20.0, settle_s=1.0)
    res = simulate(ROBOT, CirclePolicy(ROBOT, Q_HOME), cfg)
    assert res.metrics.alignment_mean_deg < 1.0
    assert res.metrics.circle_radius == pytest.approx(0.05, rel=0.1)
    q0 = start_configuration(ROBOT, cfg)
    z0 = tool_states(ROBOT, q0[None]).rotation[0, :, 2]
    assert np.degrees(np.arccos(-z0 @ s.normal)) == pytest.approx(20.0, abs=1e-3)


def test_stand_in_policy_is_the_literal_eq36_policy_of_the_synth_oracle(states) -> None:
    """CirclePolicy (built on the core's wiping regressors) against the independent numpy
    oracle of synth/ground_truth_policy: π = J_ρ⁺ κ + N_ρ k_q (q_home − q)."""
    from lwcpl_cli.locally_weighted import WipingContext
    from lwcpl_cli.synth.ground_truth_policy import PolicyParams, circle_centre_in_tool, kappa, plane_jacobian
    from lwcpl_cli.synth.surface import pinv_rows

    q = Q_HOME + np.random.default_rng(3).uniform(-0.3, 0.3, (5, 7))
    centre, radius = states.position[0] + np.array([0.03, -0.02, 0.0]), 0.05
    j = plane_jacobian(states)
    jp = pinv_rows(j)
    kap = kappa(circle_centre_in_tool(states, centre), radius, PolicyParams(omega=1.3, k=2.5))
    gam = 0.7 * (Q_HOME - q)
    want = np.einsum("kij,kj->ki", jp, kap) + gam - np.einsum("kij,kjl,kl->ki", jp, j, gam)
    policy = CirclePolicy(ROBOT, Q_HOME, omega=1.3, k=2.5, k_q=0.7)
    ctx = WipingContext(centre=centre, radius=radius)
    np.testing.assert_allclose(policy.predict(q, ctx), want, atol=1e-6)
    one = type(states)(states.position[:1], states.rotation[:1], states.jacobian[:1])
    np.testing.assert_allclose(policy.predict(q[:1], ctx, states=one), want[:1], atol=1e-6)
    assert np.abs(want).max() > 0.1  # not a trivially small comparison
    assert not policy.predict(q, None).any()


def test_policy_of_another_tool_offset_is_refused() -> None:
    other = load_robot("iiwa", tool_offset=(0, 0, 0.15))
    with pytest.raises(ArtifactError, match=r"tool offset \[0.0, 0.0, 0.15\] m"):
        check_policy_robot(CirclePolicy(other, Q_HOME), ROBOT)


# --- artifact -----------------------------------------------------------------------------


def _record() -> SimulationRecord:
    s = make_surface("flat", tool_states(ROBOT, Q_HOME[None]).position[0], [0, 0, 1])
    res = simulate(ROBOT, None, SimulationConfig(surface=s, duration=0.6))
    return res.to_record(ROBOT, "none")


def test_simulation_artifact_round_trip(tmp_path: Path) -> None:
    rec = _record()
    write_simulation(tmp_path / "s.h5", rec)
    back = read_simulation(tmp_path / "s.h5")
    for key, value in rec.run.items():
        assert np.array_equal(back.run[key], value), key
    assert back.surface == rec.surface and back.metrics == pytest.approx(rec.metrics)
    assert back.controller["inverse"] == "right" and back.first_contact == rec.first_contact
    want = ROBOT.describe()  # every key of the robot description, the URDF path too
    assert {k: np.asarray(v).tolist() for k, v in back.robot.items()} == want and want["urdf"]
    with pytest.raises(OutputExists, match="pass --force"):
        write_simulation(tmp_path / "s.h5", rec)


def test_simulation_artifact_is_validated(tmp_path: Path) -> None:
    write_simulation(tmp_path / "s.h5", _record())
    with h5py.File(tmp_path / "s.h5", "r+") as f:
        del f["run/wrench"]
    with pytest.raises(ArtifactError, match="lacks dataset 'wrench'"):
        read_simulation(tmp_path / "s.h5")
    with h5py.File(tmp_path / "s.h5", "r+") as f:
        f.attrs["schema_version"] = 99
    with pytest.raises(ArtifactError, match="schema_version 99"):
        read_simulation(tmp_path / "s.h5")


def test_fraction_inside_the_receptive_fields_counts_steps_after_first_contact() -> None:
    from lwcpl_cli.sim.metrics import compute_metrics

    s = make_surface("flat", np.zeros(3), [0, 0, 1])
    k = 40
    rot = np.tile(np.diag([1.0, -1.0, -1.0]), (k, 1, 1))  # tool z pointing down onto the surface
    ang = np.linspace(0, 4 * np.pi, k)
    pos = np.stack([0.05 * np.cos(ang), 0.05 * np.sin(ang), np.zeros(k)], axis=1)
    rec = {"t": np.arange(k) * 0.1, "position": pos, "rotation": rot, "wrench": np.tile([0, 0, 10.0, 0, 0, 0], (k, 1)),
           "contact": np.ones(k, bool)}
    support = np.where(np.arange(k) < 30, 0.5, 1e-3)  # the last 10 steps are far from every field
    kw = dict(first=10, force_target=10.0, centre=np.zeros(3), radius=0.05, settle_s=0.0, wall_seconds=1.0)
    assert compute_metrics(rec, s, support=support, **kw).in_fields_fraction == pytest.approx(20 / 30)
    assert compute_metrics(rec, s, **kw).in_fields_fraction is None  # a policy without fields


def test_stand_in_policy_has_no_fields_to_leave() -> None:
    s = make_surface("flat", tool_states(ROBOT, Q_HOME[None]).position[0], [0, 0, 1])
    res = simulate(ROBOT, CirclePolicy(ROBOT, Q_HOME), SimulationConfig(surface=s, duration=0.5))
    assert res.metrics.in_fields_fraction is None
