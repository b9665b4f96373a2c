"""`lwcpl info` and `lwcpl ingest` on real logs written by other projects (skipped when absent)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from test_logs_helpers import REAL_LOGS, demo_log
from typer.testing import CliRunner

from lwcpl_cli.cli.app import app
from lwcpl_cli.logs.writers import write_log

runner = CliRunner()
pytestmark = pytest.mark.skipif(not REAL_LOGS.is_dir(), reason="../shared/real_logs not present")

TURTLES = {
    "/rosout": ("rosgraph_msgs/msg/Log", 10),
    "/turtle1/color_sensor": ("turtlesim/msg/Color", 1351),
    "/tf_static": ("tf2_msgs/msg/TFMessage", 1),
    "/turtle2/color_sensor": ("turtlesim/msg/Color", 1344),
    "/turtle1/pose": ("turtlesim/msg/Pose", 1344),
    "/turtle2/pose": ("turtlesim/msg/Pose", 1344),
    "/tf": ("tf/msg/tfMessage", 2688),
    "/turtle2/cmd_vel": ("geometry_msgs/msg/Twist", 208),
    "/turtle1/cmd_vel": ("geometry_msgs/msg/Twist", 357),
}


def info(path: Path) -> dict:  # type: ignore[type-arg]
    r = runner.invoke(app, ["info", str(path), "--json"])
    assert r.exit_code == 0, r.output
    return json.loads(r.stdout)  # type: ignore[no-any-return]


def topics(summary: dict) -> dict[str, tuple[str, int]]:  # type: ignore[type-arg]
    return {t["topic"]: (t["type"], t["count"]) for t in summary["topics"]}


@pytest.mark.parametrize("name", ["example-lz4.bag", "example-bz2.bag"])
def test_compressed_ros1_bags(name: str) -> None:
    s = info(REAL_LOGS / "rosbagjs" / name)
    assert s["container"] == "ros1 bag"
    assert s["messages"] == 8647
    assert topics(s) == TURTLES
    assert 21.6 < s["duration_s"] < 21.8
    pose = next(t for t in s["topics"] if t["topic"] == "/turtle1/pose")
    assert 60 < pose["rate_hz"] < 65 and pose["error"] == ""


def test_unsorted_chunks_come_back_in_time_order() -> None:
    s = info(REAL_LOGS / "rosbagjs" / "example-unsorted-chunks.bag")
    assert topics(s) == {"foo": ("std_msgs/msg/String", 3)}
    assert (s["start_ns"], s["end_ns"]) == (1_000_000_000, 3_000_000_000)
    from lwcpl_cli.logs.reader import open_log

    with open_log(REAL_LOGS / "rosbagjs" / "example-unsorted-chunks.bag") as src:
        times = [m.log_ns for m in src.iter_messages()]
        texts = [m.msg.data for m in src.iter_messages()]
    assert times == sorted(times) and len(texts) == 3


def test_empty_bag_has_zero_duration_not_minus_nine_billion() -> None:
    s = info(REAL_LOGS / "rosbagjs" / "no-messages.bag")
    assert s["messages"] == 0 and s["topics"] == [] and s["duration_s"] == 0.0


@pytest.mark.parametrize("path", ["rosbag2_tests/talker_mcap", "rosbag2_tests/talker_mcap/talker.mcap", "rosbag2_tests/talker_sqlite3", "rosbag2_tests/talker_sqlite3/talker.db3"])
def test_ros2_talker_bags_are_not_read_as_empty(path: str) -> None:
    """The directory's metadata QoS differs from its storage: rosbags would yield 0 messages."""
    s = info(REAL_LOGS / path)
    assert s["messages"] == 20
    assert topics(s) == {
        "/topic": ("std_msgs/msg/String", 10),
        "/rosout": ("rcl_interfaces/msg/Log", 10),
        "/parameter_events": ("rcl_interfaces/msg/ParameterEvent", 0),
    }
    assert 4.5 < s["duration_s"] < 4.6


def test_ros2_cdr_test_bag() -> None:
    s = info(REAL_LOGS / "rosbag2_tests" / "cdr_test_mcap")
    assert topics(s) == {"/test_topic": ("test_msgs/msg/BasicTypes", 3), "/array_topic": ("test_msgs/msg/Arrays", 4)}


ALL_REAL = [
    "rosbagjs/example-lz4.bag", "rosbagjs/example-bz2.bag", "rosbagjs/example-unsorted-chunks.bag",
    "rosbag2_tests/talker_mcap", "rosbag2_tests/talker_sqlite3", "rosbag2_tests/cdr_test_mcap",
]


@pytest.mark.parametrize("path", ALL_REAL)
def test_ingest_of_a_log_without_joint_states_lists_the_topics(tmp_path: Path, path: str) -> None:
    r = runner.invoke(app, ["ingest", str(REAL_LOGS / path), "-o", str(tmp_path / "ds.h5")])
    assert r.exit_code == 2, r.output
    line = r.stderr.strip()
    assert "\n" not in line and "no sensor_msgs/JointState-shaped topic" in line and "topics are:" in line
    assert ("/rosout" in line) or ("/test_topic" in line) or ("foo" in line)
    assert list(tmp_path.iterdir()) == []


def test_ingest_of_the_empty_bag(tmp_path: Path) -> None:
    r = runner.invoke(app, ["ingest", str(REAL_LOGS / "rosbagjs" / "no-messages.bag"), "-o", str(tmp_path / "ds.h5")])
    assert r.exit_code == 2 and "holds no messages" in r.stderr


def test_info_table_of_a_generated_log(tmp_path: Path) -> None:
    p = write_log(tmp_path / "demo.mcap", demo_log())
    r = runner.invoke(app, ["info", str(p)])
    assert r.exit_code == 0
    assert "/joint_states" in r.stdout and "joint_state" in r.stdout and "100.0" in r.stdout
    assert "lbr_iiwa_joint_7" in r.stdout


def test_info_of_a_truncated_log_exits_3(tmp_path: Path) -> None:
    p = write_log(tmp_path / "demo.mcap", demo_log())
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(p.read_bytes()[: int(p.stat().st_size * 0.6)])
    r = runner.invoke(app, ["info", str(cut), "--json"])
    assert r.exit_code == 3
    assert json.loads(r.stdout)["messages"] > 500
    assert "truncated" in r.stderr


@pytest.mark.parametrize("fmt", ["mcap-json", "mcap-protobuf", "mcap-ros1", "rosbag2-db3", "bag"])
def test_info_of_every_format(tmp_path: Path, fmt: str) -> None:
    s = info(write_log(tmp_path / "log", demo_log(), format=fmt))
    by_topic = {t["topic"]: t for t in s["topics"]}
    assert by_topic["/joint_states"]["shape"] == "joint_state" and by_topic["/joint_states"]["count"] == 1000
    assert by_topic["/ft_sensor/wrench"]["shape"] == "wrench"
    assert by_topic["/joint_states"]["joint_names"][0] == "lbr_iiwa_joint_1"
