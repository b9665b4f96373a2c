import numpy as np
import pinocchio as pin
import pytest

from lwcpl_cli.errors import UsageError
from lwcpl_cli.kinematics import tool_point_jacobian, tool_states
from lwcpl_cli.robots import load_robot


def test_tool_frame_is_tip_plus_offset(robot):
    q = np.random.default_rng(0).uniform(-1, 1, (5, 7))
    st = tool_states(robot, q)
    data = robot.new_data()
    tip = robot.model.getFrameId(robot.tip_frame)
    for i in range(5):
        pin.framesForwardKinematics(robot.model, data, q[i])
        m = data.oMf[tip]
        np.testing.assert_allclose(st.position[i], m.translation + m.rotation @ [0, 0, 0.10], atol=1e-12)
        np.testing.assert_allclose(st.rotation[i], m.rotation, atol=1e-12)


def test_phi_a_matches_finite_differences(robot):
    q = np.random.default_rng(1).uniform(-1, 1, 7)
    phi = tool_point_jacobian(tool_states(robot, q[None]))[0]

    def f(x):
        s = tool_states(robot, x[None])
        return np.r_[s.position[0], s.rotation[0][:, 0], s.rotation[0][:, 1]]

    eps = 1e-6
    num = np.stack([(f(q + eps * e) - f(q - eps * e)) / (2 * eps) for e in np.eye(7)], axis=1)
    np.testing.assert_allclose(phi, num, atol=1e-8)


def test_panda_is_reduced_to_the_arm():
    panda = load_robot("panda")
    assert panda.joint_names == tuple(f"panda_joint{i}" for i in range(1, 8))


def test_unknown_robot_lists_the_known_ones():
    with pytest.raises(UsageError, match="unknown robot 'ur99'; expected one of iiwa, panda"):
        load_robot("ur99")


def test_urdf_needs_tip_frame(tmp_path):
    with pytest.raises(UsageError, match="--urdf needs --tip-frame"):
        load_robot(None, urdf=tmp_path / "x.urdf")


def test_bad_tip_frame_lists_frames():
    with pytest.raises(UsageError, match="tip frame 'nope' not in model.urdf; frames are universe"):
        load_robot("iiwa", tip_frame="nope")


def test_q_of_another_width_is_a_usage_error_not_an_internal_one(robot):
    from lwcpl_cli.errors import LwcplError, UsageError
    from lwcpl_cli.kinematics import tool_states

    with pytest.raises(UsageError, match="expected q with 7 columns, got 6") as exc:
        tool_states(robot, np.zeros((3, 6)))
    assert isinstance(exc.value, LwcplError) and exc.value.exit_code == 2


def test_an_unknown_demonstration_is_a_usage_error_and_a_key_error():
    from lwcpl_cli.demos import Dataset, Demo, UnknownDemo
    from lwcpl_cli.errors import UsageError

    z = np.zeros((4, 7))
    ds = Dataset([Demo("a", np.arange(4.0), z, z), Demo("b", np.arange(4.0), z, z)], robot={})
    assert ds.demo("b").name == "b"
    with pytest.raises(UnknownDemo, match="no demonstration 'c'; the dataset has a, b") as exc:
        ds.demo("c")
    assert isinstance(exc.value, KeyError) and isinstance(exc.value, UsageError)
    assert str(exc.value) == "no demonstration 'c'; the dataset has a, b"  # not KeyError's quoted repr


@pytest.mark.parametrize("name", ["iiwa", "panda"])
def test_batched_states_are_pinocchios_own_bits(name):
    # many samples take the 12-double view of the tool pose; compare with pinocchio called
    # sample by sample, fresh Data each time (independent of the cached scratch Data)
    robot = load_robot(name)
    q = np.random.default_rng(7).uniform(-3, 3, (200, robot.nq))
    st = tool_states(robot, q)
    data, fid = robot.new_data(), robot.tool_frame_id
    for i in range(0, 200, 13):
        jac = pin.computeFrameJacobian(robot.model, data, q[i], fid, pin.LOCAL_WORLD_ALIGNED)
        pose = data.oMf[fid]
        assert np.array_equal(st.jacobian[i], jac)
        assert np.array_equal(st.rotation[i], pose.rotation)
        assert np.array_equal(st.position[i], pose.translation)
    assert st.rotation.flags.c_contiguous and st.position.flags.c_contiguous
    from lwcpl_cli.kinematics import _pose_view, _scratch

    assert _pose_view(_scratch(robot).oMf[fid]) is not None  # the view path is the one taken above
    # few samples (the copying path) give the same bits as many
    few = tool_states(robot, q[:5])
    for f in ("position", "rotation", "jacobian"):
        assert np.array_equal(getattr(few, f), getattr(st, f)[:5])
