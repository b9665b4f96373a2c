"""control_msgs/JointTrajectoryControllerState (a TIAGo's arm controller state) as a joint
source: joint_names + the measured point (ROS 2 ``feedback``, ROS 1 ``actual``), in MCAP, a
ROS 1 bag and a ROS 2 bag, gives the same dataset as the same motion logged as JointState."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mcap.writer import Writer as McapWriter
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from test_logs_helpers import demo_log, iiwa

from lwcpl_cli.ingest.log_ingest import IngestOptions, ingest_logs
from lwcpl_cli.logs.decoders import is_joint_state
from lwcpl_cli.logs.reader import open_log
from lwcpl_cli.logs.topics import JOINT, topic_shapes
from lwcpl_cli.logs.writers import write_log

TYPE = "control_msgs/msg/JointTrajectoryControllerState"
TOPIC = "/arm_controller/state"
DEFS = {
    2: """std_msgs/Header header
string[] joint_names
trajectory_msgs/JointTrajectoryPoint reference
trajectory_msgs/JointTrajectoryPoint feedback
trajectory_msgs/JointTrajectoryPoint error
trajectory_msgs/JointTrajectoryPoint output
""",
    1: """Header header
string[] joint_names
trajectory_msgs/JointTrajectoryPoint desired
trajectory_msgs/JointTrajectoryPoint actual
trajectory_msgs/JointTrajectoryPoint error
""",
}
MEASURED = {2: "feedback", 1: "actual"}


def store(ros: int):  # type: ignore[no-untyped-def]
    s = get_typestore(Stores.ROS1_NOETIC if ros == 1 else Stores.ROS2_HUMBLE)
    s.register(get_types_from_msg(DEFS[ros], TYPE))
    return s


def messages(ros: int) -> list[tuple[int, bytes]]:
    """(log ns, serialized) controller states of the demonstration; the desired point is off by 0.1 rad."""
    s = store(ros)
    log = demo_log(wrench=False)
    T, P, H = s.types["builtin_interfaces/msg/Time"], s.types["trajectory_msgs/msg/JointTrajectoryPoint"], s.types["std_msgs/msg/Header"]
    Dur = s.types["builtin_interfaces/msg/Duration"]
    empty = np.zeros(0)
    out = []
    for t, q in zip(log.t_ns.tolist(), log.position, strict=True):
        sec, nsec = divmod(t, 1_000_000_000)
        header = H(seq=0, stamp=T(sec=sec, nanosec=nsec), frame_id="") if ros == 1 else H(stamp=T(sec=sec, nanosec=nsec), frame_id="")

        def point(p: np.ndarray):  # type: ignore[no-untyped-def]
            return P(positions=p, velocities=np.zeros(7), accelerations=empty, effort=empty, time_from_start=Dur(sec=0, nanosec=0))

        other = point(q + 0.1)
        pts = {name: point(q) if name == MEASURED[ros] else other for name in (("desired", "actual", "error") if ros == 1 else ("reference", "feedback", "error", "output"))}
        msg = s.types[TYPE](header=header, joint_names=list(log.joint_names), **pts)
        out.append((t, bytes(s.serialize_ros1(msg, TYPE) if ros == 1 else s.serialize_cdr(msg, TYPE))))
    return out


def write_mcap(path: Path) -> Path:
    with open(path, "wb") as fh:
        w = McapWriter(fh)
        w.start(profile="ros2", library="test")
        sid = w.register_schema(TYPE, "ros2msg", store(2).generate_msgdef(TYPE, ros_version=2)[0].encode())
        cid = w.register_channel(TOPIC, "cdr", sid)
        for t, data in messages(2):
            w.add_message(cid, t, data, t)
        w.finish()
    return path


def write_rosbags(path: Path, ros: int) -> Path:
    if ros == 1:
        from rosbags.rosbag1 import Writer
        w = Writer(path)
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer
        w = Writer(path, version=9, storage_plugin=StoragePlugin.SQLITE3)
    w.open()
    conn = w.add_connection(TOPIC, TYPE, typestore=store(ros))
    for t, data in messages(ros):
        w.write(conn, t, data)
    w.close()
    return path


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    path = write_log(tmp_path_factory.mktemp("js") / "js.mcap", demo_log(wrench=False))
    return ingest_logs([path], iiwa(), IngestOptions(crop=False, circle=False))[0].demos[0]


@pytest.mark.parametrize("fmt", ["mcap-ros2", "ros1-bag", "rosbag2-db3"])
def test_controller_state_is_a_joint_source(tmp_path: Path, reference, fmt: str) -> None:  # type: ignore[no-untyped-def]
    path = {"mcap-ros2": lambda: write_mcap(tmp_path / "cs.mcap"),
            "ros1-bag": lambda: write_rosbags(tmp_path / "cs.bag", 1),
            "rosbag2-db3": lambda: write_rosbags(tmp_path / "cs_db3", 2)}[fmt]()
    with open_log(path) as src:
        shapes = topic_shapes(src)
        assert [(s.channel.topic, s.shape) for s in shapes] == [(TOPIC, JOINT)]
        first = next(iter(src.iter_messages()))
        assert is_joint_state(first.msg) and list(first.msg.name) == list(demo_log().joint_names)
    ds, report = ingest_logs([path], iiwa(), IngestOptions(crop=False, circle=False))
    assert report.demos[0].joint_topic == TOPIC
    # the measured point, not the desired one (0.1 rad off): the same samples as JointState
    np.testing.assert_allclose(ds.demos[0].q, reference.q, atol=1e-12)
