"""`lwcpl ingest` on the command line: success, and every bad input as one line, a documented
exit code and nothing left behind."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from test_logs_helpers import demo_log
from typer.testing import CliRunner

from lwcpl_cli.artifacts.dataset import read_dataset
from lwcpl_cli.cli.app import app
from lwcpl_cli.logs.writers import write_log

runner = CliRunner()


def run(*args: str):  # type: ignore[no-untyped-def]
    return runner.invoke(app, list(args))


def one_line_error(result, code: int, match: str) -> None:  # type: ignore[no-untyped-def]
    assert result.exit_code == code, result.output
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("lwcpl: error: "), result.stderr
    assert match in lines[0], lines[0]


def leftovers(folder: Path, keep: set[str]) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name not in keep)


@pytest.fixture(scope="module")
def good_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_log(tmp_path_factory.mktemp("logs") / "demo.mcap", demo_log())


def test_ingest_writes_the_dataset_and_reports_json(tmp_path: Path, good_log: Path) -> None:
    out = tmp_path / "ds.h5"
    r = run("ingest", str(good_log), "-o", str(out), "--json")
    assert r.exit_code == 0, r.output
    report = json.loads(r.stdout)
    demo = report["demos"][0]
    assert demo["crop"]["method"] == "force" and abs(demo["crop"]["start_s"] - 1.0) < 0.05
    assert abs(demo["circle"]["radius"] - 0.06) < 1e-4
    ds = read_dataset(out)
    d = ds.demos[0]
    assert ds.joint_names[0] == "lbr_iiwa_joint_1"
    assert d.q.shape == d.u.shape == (800, 7) and d.wrench is not None
    np.testing.assert_allclose(np.diff(d.t), 0.01, atol=1e-9)
    # u = dq/dt: integrating u gives back q
    np.testing.assert_allclose(d.q[0] + np.cumsum(d.u[:-1] * 0.01, axis=0)[-1], d.q[-1], atol=5e-3)
    assert d.source_sha256 and d.circle is not None
    assert leftovers(tmp_path, {"ds.h5"}) == []


def test_ingest_refuses_to_overwrite_without_force(tmp_path: Path, good_log: Path) -> None:
    out = tmp_path / "ds.h5"
    out.write_bytes(b"precious")
    one_line_error(run("ingest", str(good_log), "-o", str(out)), 5, "pass --force")
    assert out.read_bytes() == b"precious"
    assert run("ingest", str(good_log), "-o", str(out), "--force").exit_code == 0


def _bad(tmp_path: Path, log: Path, code: int, match: str, *extra: str) -> None:
    out = tmp_path / "out.h5"
    one_line_error(run("ingest", str(log), "-o", str(out), *extra), code, match)
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_missing_file(tmp_path: Path) -> None:
    _bad(tmp_path, tmp_path / "nope.mcap", 2, "no such log")


def test_not_a_log(tmp_path: Path) -> None:
    p = tmp_path / "notes.mcap"
    p.write_text("hello, I am text\n")
    _bad(tmp_path, p, 2, "not a log")


def test_empty_file(tmp_path: Path) -> None:
    p = tmp_path / "empty.mcap"
    p.write_bytes(b"")
    _bad(tmp_path, p, 2, "empty file")


def test_truncated_before_any_message(tmp_path: Path, good_log: Path) -> None:
    p = tmp_path / "cut.mcap"
    p.write_bytes(good_log.read_bytes()[:60])
    _bad(tmp_path, p, 2, "holds no messages")


def test_truncated_log_completes_with_data_loss_exit_3(tmp_path: Path, good_log: Path) -> None:
    p = tmp_path / "cut.mcap"
    p.write_bytes(good_log.read_bytes()[: int(good_log.stat().st_size * 0.8)])
    out = tmp_path / "ds.h5"
    r = run("ingest", str(p), "-o", str(out))
    assert r.exit_code == 3, r.output
    assert "truncated" in r.stderr and "read " in r.stderr
    assert read_dataset(out).demos[0].n_samples > 100


def test_zero_messages_on_the_joint_topic(tmp_path: Path) -> None:
    log = demo_log()
    empty = write_log(tmp_path / "zero.mcap", type(log)(log.joint_names, log.t_ns[:0], log.position[:0]))
    _bad(tmp_path, empty, 2, "holds no messages")


def test_all_nan(tmp_path: Path) -> None:
    log = demo_log(wrench=False)
    log.position[:] = np.nan
    _bad(tmp_path, write_log(tmp_path / "nan.mcap", log), 6, "hold NaN or inf")


def test_all_nan_with_a_wrench(tmp_path: Path) -> None:
    log = demo_log(wrench=True)
    log.position[:] = np.nan
    _bad(tmp_path, write_log(tmp_path / "nan.mcap", log), 6, "hold NaN or inf")


def test_some_nan_are_dropped_with_a_warning(tmp_path: Path) -> None:
    log = demo_log()
    log.position[::50, 3] = np.nan
    out = tmp_path / "ds.h5"
    r = run("ingest", str(write_log(tmp_path / "nan.mcap", log)), "-o", str(out))
    assert r.exit_code == 0, r.output
    assert "dropped 20 non-finite" in r.stderr


def test_time_going_backwards(tmp_path: Path) -> None:
    log = demo_log(wrench=False)
    assert log.header_ns is not None
    log.header_ns[500:] -= 3_000_000_000  # the stamp clock jumps back 3 s
    _bad(tmp_path, write_log(tmp_path / "back.mcap", log), 6, "time goes backwards by 2.99", "--time-source", "header")


def test_joint_names_that_do_not_match_the_robot(tmp_path: Path) -> None:
    log = demo_log(wrench=False)
    log.joint_names = tuple(f"panda_joint{i}" for i in range(1, 8))
    _bad(tmp_path, write_log(tmp_path / "panda.mcap", log), 2, "do not match robot iiwa: missing lbr_iiwa_joint_1")


def test_missing_joint(tmp_path: Path) -> None:
    log = demo_log(wrench=False)
    log.joint_names, log.position = log.joint_names[:6], log.position[:, :6]
    _bad(tmp_path, write_log(tmp_path / "six.mcap", log), 2, "missing lbr_iiwa_joint_7")


def test_topic_of_the_wrong_type(tmp_path: Path, good_log: Path) -> None:
    _bad(tmp_path, good_log, 2, "--joint-topic /ft_sensor/wrench carries geometry_msgs/msg/WrenchStamped", "--joint-topic", "/ft_sensor/wrench")
    _bad(tmp_path, good_log, 2, "expected WrenchStamped-shaped", "--wrench-topic", "/joint_states")


def test_unknown_topic(tmp_path: Path, good_log: Path) -> None:
    _bad(tmp_path, good_log, 2, "--joint-topic /nope: no such topic", "--joint-topic", "/nope")
    _bad(tmp_path, good_log, 2, "--wrench-topic /nope: no such topic", "--wrench-topic", "/nope")


def test_an_unknown_wrench_topic_is_no_such_topic_not_no_joint_topic(good_log: Path) -> None:
    from lwcpl_cli.ingest.log_ingest import IngestOptions, ingest_log
    from lwcpl_cli.logs.errors import NoJointTopic, NoSuchTopic
    from lwcpl_cli.robots import load_robot

    with pytest.raises(NoSuchTopic, match="wrench_topic /nope: no such topic") as exc:
        ingest_log(good_log, load_robot("iiwa"), IngestOptions(wrench_topic="/nope"))
    assert not isinstance(exc.value, NoJointTopic) and exc.value.params == ("wrench_topic",)


def test_several_joint_topics_need_a_choice(tmp_path: Path, good_log: Path) -> None:
    from test_logs_quirks import messages_of, write_custom

    p = write_custom(tmp_path / "two.mcap", messages_of(demo_log(wrench=False)))
    from mcap.writer import Writer  # a second JointState topic: rewrite with two channels

    from lwcpl_cli.logs import ros

    with open(p, "wb") as fh:
        w = Writer(fh)
        w.start(profile="ros2", library="test")
        sid = w.register_schema(ros.JOINT_STATE, "ros2msg", ros.msgdef(ros.JOINT_STATE, 2)[0].encode())
        a, b = w.register_channel("/arm/joint_states", "cdr", sid), w.register_channel("/joint_states", "cdr", sid)
        from test_logs_quirks import _cdr

        log = demo_log(wrench=False)
        for t, row in zip(log.t_ns.tolist(), log.position.tolist(), strict=True):
            for c in (a, b):
                w.add_message(c, t, _cdr(list(log.joint_names), row, t), t)
        w.finish()
    _bad(tmp_path, p, 2, "several JointState-shaped topics")
    assert run("ingest", str(p), "-o", str(tmp_path / "ok.h5"), "--joint-topic", "/arm/joint_states").exit_code == 0


def test_non_circular_path_is_refused_with_the_reason(tmp_path: Path) -> None:
    log = demo_log(wrench=False)
    _bad(tmp_path, write_log(tmp_path / "whole.mcap", log), 6, "not planar", "--no-crop")


def test_bad_options(tmp_path: Path, good_log: Path) -> None:
    _bad(tmp_path, good_log, 2, "--time-source 'wall'", "--time-source", "wall")
    _bad(tmp_path, good_log, 2, "--rate must be between 10 and 10000 Hz, got 0", "--rate", "0")
    _bad(tmp_path, good_log, 2, "--rate must be between 10 and 10000 Hz, got 1000000000.0", "--rate", "1e9")
    _bad(tmp_path, good_log, 2, "--rate must be between 10 and 10000 Hz, got 5", "--rate", "5")
    _bad(tmp_path, good_log, 2, "--smooth must be a finite", "--smooth", "nan")
    _bad(tmp_path, good_log, 2, "--segments 'some'", "--segments", "some")
    _bad(tmp_path, good_log, 2, "--velocity 'guess'", "--velocity", "guess")


def test_time_window_in_seconds_and_absolute_ns(tmp_path: Path, good_log: Path) -> None:
    r = run("ingest", str(good_log), "-o", str(tmp_path / "a.h5"), "--start", "2", "--end", "7", "--json")
    assert r.exit_code == 0, r.output
    demo = json.loads(r.stdout)["demos"][0]
    assert demo["joint_messages"] == 500
    t0 = 1_700_000_000_000_000_000
    r2 = run("ingest", str(good_log), "-o", str(tmp_path / "b.h5"), "--start", str(t0 + 2_000_000_000), "--end", str(t0 + 7_000_000_000), "--json")
    assert json.loads(r2.stdout)["demos"][0]["joint_messages"] == 500
    _bad(tmp_path, good_log, 2, "no joint-state messages", "--start", "100")


def test_several_logs_one_demo_each(tmp_path: Path, good_log: Path) -> None:
    other = write_log(tmp_path / "demo.bag", demo_log(), format="bag")
    out = tmp_path / "ds.h5"
    assert run("ingest", str(good_log), str(other), "-o", str(out)).exit_code == 0
    assert [d.name for d in read_dataset(out).demos] == ["demo", "demo_2"]


def test_panda_with_finger_joints_dropped(tmp_path: Path) -> None:
    log = demo_log(wrench=False)
    names = tuple(f"panda_joint{i}" for i in range(1, 8)) + ("panda_finger_joint1", "panda_finger_joint2")
    log.joint_names = names[::-1]  # a different order than the model's
    log.position = np.hstack([log.position, np.full((log.position.shape[0], 2), 0.04)])[:, ::-1]
    out = tmp_path / "ds.h5"
    r = run("ingest", str(write_log(tmp_path / "panda.mcap", log)), "-o", str(out), "--robot", "panda", "--no-crop", "--no-circle")
    assert r.exit_code == 0, r.output
    assert "joints not in the robot model dropped: panda_finger_joint1, panda_finger_joint2" in r.stderr
    ds = read_dataset(out)
    assert ds.joint_names == [f"panda_joint{i}" for i in range(1, 8)]
    np.testing.assert_allclose(ds.demos[0].q[500], demo_log(wrench=False).position[500], atol=1e-3)


@pytest.mark.parametrize(("make", "code", "match"), [
    (lambda p: p, 2, "no such log"),
    (lambda p: (p.write_text("x" * 100), p)[1], 2, "not a log"),
    (lambda p: (p.mkdir(), p)[1], 2, "directory without metadata.yaml"),
])
def test_info_bad_inputs(tmp_path: Path, make, code: int, match: str) -> None:  # type: ignore[no-untyped-def]
    one_line_error(run("info", str(make(tmp_path / "thing"))), code, match)


def test_urdf_with_tip_frame(tmp_path: Path) -> None:
    from lwcpl_cli.robots import known_robots

    urdf = known_robots()["panda"].urdf
    log = demo_log(wrench=False)  # a URDF model keeps the chain to the tip frame: the fingers are locked
    log.joint_names = tuple(f"panda_joint{i}" for i in range(1, 8)) + ("panda_finger_joint1", "panda_finger_joint2")
    log.position = np.hstack([log.position, np.full((log.position.shape[0], 2), 0.02)])
    src = write_log(tmp_path / "p.mcap", log)
    out = tmp_path / "ds.h5"
    r = run("ingest", str(src), "-o", str(out), "--urdf", str(urdf), "--tip-frame", "panda_link8", "--no-crop", "--no-circle")
    assert r.exit_code == 0, r.output
    ds = read_dataset(out)
    assert ds.robot["tip_frame"] == "panda_link8" and len(ds.joint_names) == 7
    one_line_error(run("ingest", str(src), "-o", str(out), "--force", "--urdf", str(urdf)), 2, "--tip-frame")
