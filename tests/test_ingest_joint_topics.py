"""Joints split over several topics: repeated `--joint-topic` merged by joint name and time.

The truth is independent of the merge: the same motion written with every joint on one
topic, ingested the ordinary way. Logs are written by lwcpl_cli.logs.writers.write_logs
from wipe_02 of sample_logs (iiwa joint states and a wrench at 100 Hz).
"""

from __future__ import annotations

import dataclasses
from functools import cache
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from lwcpl_cli.artifacts.dataset import read_dataset
from lwcpl_cli.cli.app import app
from lwcpl_cli.logs.joint_log import read_joint_log
from lwcpl_cli.logs.model import JointLog
from lwcpl_cli.logs.writers import write_log, write_logs

SAMPLE = Path(__file__).resolve().parents[1] / "sample_logs" / "wipe_02.mcap"
A, B = "/arm/upper/joint_states", "/arm/wrist/joint_states"
BOTH = ["--joint-topic", A, "--joint-topic", B]
runner = CliRunner()
EXT = {"mcap-ros2": ".mcap", "bag": ".bag", "rosbag2-db3": "_db3", "rosbag2-mcap": "_mcap"}


@cache
def whole() -> JointLog:
    return read_joint_log(SAMPLE)


def part(cols: list[int], topic: str, *, wrench: bool = False, rows: slice | np.ndarray = slice(None), log: JointLog | None = None,
         names: tuple[str, ...] | None = None, lag_ns: int = 0) -> JointLog:
    """Columns ``cols`` (and rows) of the whole log on ``topic``; ``lag_ns`` delays the log time, not the stamp."""
    log = log or whole()
    t = log.t_ns[rows]
    return dataclasses.replace(
        log, joint_names=names or tuple(log.joint_names[i] for i in cols), position=log.position[rows][:, cols],
        velocity=None if log.velocity is None else log.velocity[rows][:, cols], t_ns=t + lag_ns, header_ns=t, joint_topic=topic,
        wrench=log.wrench if wrench else None, wrench_t_ns=log.wrench_t_ns if wrench else None,
    )


def ingest(path: Path, out: Path, *args: str) -> tuple[int, str]:
    res = runner.invoke(app, ["ingest", str(path), "-o", str(out), *args])
    return res.exit_code, res.stderr


def same_dataset(a: Path, b: Path, atol: float = 1e-12) -> None:
    da, db = read_dataset(a).demos[0], read_dataset(b).demos[0]
    np.testing.assert_allclose(db.t, da.t, rtol=0, atol=1e-9)
    np.testing.assert_allclose(db.q, da.q, rtol=0, atol=atol)
    np.testing.assert_allclose(db.u, da.u, rtol=0, atol=atol)
    np.testing.assert_array_equal(db.wrench, da.wrench)
    np.testing.assert_array_equal(db.segment, da.segment)
    assert db.velocity_source == da.velocity_source


@pytest.mark.parametrize("fmt", sorted(EXT))
def test_split_topics_give_the_single_topic_dataset(tmp_path: Path, fmt: str) -> None:
    one = write_log(tmp_path / f"one{EXT[fmt]}", whole(), format=fmt)
    two = write_logs(tmp_path / f"two{EXT[fmt]}", [part([0, 1, 2, 3], A, wrench=True), part([4, 5, 6], B)], format=fmt)
    assert ingest(one, tmp_path / "one.h5", "-q") == (0, "")
    code, err = ingest(two, tmp_path / "two.h5", "-q", *BOTH)
    assert code == 0, err
    same_dataset(tmp_path / "one.h5", tmp_path / "two.h5")
    # the order of the topics does not matter
    assert ingest(two, tmp_path / "rev.h5", "-q", "--joint-topic", B, "--joint-topic", A)[0] == 0
    same_dataset(tmp_path / "one.h5", tmp_path / "rev.h5")


def test_the_slowest_topic_sets_the_rate(tmp_path: Path) -> None:
    """The wrist at 50 Hz: the merged grid is 50 Hz (never denser than a topic), and equals
    the single-topic log resampled at 50 Hz, whose grid points are the 50 Hz messages."""
    one = write_log(tmp_path / "one.mcap", whole())
    two = write_logs(tmp_path / "two.mcap", [part([0, 1, 2, 3], A, wrench=True), part([4, 5, 6], B, rows=slice(0, None, 2))])
    assert ingest(one, tmp_path / "one.h5", "-q", "--rate", "50")[0] == 0
    res = runner.invoke(app, ["ingest", str(two), "-o", str(tmp_path / "two.h5"), "--json", *BOTH])
    assert res.exit_code == 0, res.stderr
    assert "upsamples" not in res.stderr
    same_dataset(tmp_path / "one.h5", tmp_path / "two.h5")
    assert read_dataset(tmp_path / "two.h5").demos[0].rate_hz == 50.0


def test_a_lagging_recorder_with_header_time(tmp_path: Path) -> None:
    """The wrist topic logged 3 ms late (log time), stamped when measured: --time-source header
    merges on the stamps and gives the single-topic dataset."""
    one = write_log(tmp_path / "one.mcap", whole())
    two = write_logs(tmp_path / "two.mcap", [part([0, 1, 2, 3], A, wrench=True), part([4, 5, 6], B, lag_ns=3_000_000)])
    assert ingest(one, tmp_path / "one.h5", "-q", "--time-source", "header")[0] == 0
    assert ingest(two, tmp_path / "two.h5", "-q", "--time-source", "header", *BOTH)[0] == 0
    same_dataset(tmp_path / "one.h5", tmp_path / "two.h5")


def test_a_joint_on_both_topics_with_the_same_values(tmp_path: Path) -> None:
    one = write_log(tmp_path / "one.mcap", whole())
    two = write_logs(tmp_path / "two.mcap", [part([0, 1, 2, 3], A, wrench=True), part([3, 4, 5, 6], B)])
    assert ingest(one, tmp_path / "one.h5", "-q")[0] == 0
    assert ingest(two, tmp_path / "two.h5", "-q", *BOTH)[0] == 0
    same_dataset(tmp_path / "one.h5", tmp_path / "two.h5")


def test_a_joint_on_both_topics_with_other_values_is_refused(tmp_path: Path) -> None:
    other = dataclasses.replace(whole(), position=whole().position + np.array([0, 0, 0, 0.01, 0, 0, 0]))
    two = write_logs(tmp_path / "two.mcap", [part([0, 1, 2, 3], A, wrench=True), part([3, 4, 5, 6], B, log=other)])
    code, err = ingest(two, tmp_path / "two.h5", *BOTH)
    assert code == 2
    assert err == (
        f"lwcpl: error: {two}: joint lbr_iiwa_joint_4 is on both {A} and {B}, and they disagree by up to 0.01 rad "
        "(at 0.00 s; at most 0.001 rad is taken as the same measurement): pass only the topic that carries this robot's "
        "lbr_iiwa_joint_4 (a two-arm log whose arms share joint names: one arm per run)\n"
    )
    assert not (tmp_path / "two.h5").exists()


def test_topics_that_share_no_time_are_refused(tmp_path: Path) -> None:
    k = len(whole().t_ns)
    two = write_logs(tmp_path / "two.mcap", [part([0, 1, 2, 3], A, wrench=True, rows=slice(0, k // 2)), part([4, 5, 6], B, rows=slice(k // 2, None))])
    code, err = ingest(two, tmp_path / "two.h5", *BOTH)
    assert code == 6
    assert err == (
        f"lwcpl: error: {two}: the joint topics share no time ({A} 0.00–10.39 s, {B} 10.40–20.79 s): no sample has every "
        "joint; record them together, or pass one --joint-topic\n"
    )


def test_a_gap_on_one_topic_cuts_every_joint(tmp_path: Path) -> None:
    """The wrist is silent for 1 s: the merged log is cut there as the single-topic log with that second removed."""
    k = len(whole().t_ns)
    keep = np.r_[0:800, 900:k]
    one_log = dataclasses.replace(whole(), t_ns=whole().t_ns[keep], position=whole().position[keep], header_ns=None,
                                  velocity=None if whole().velocity is None else whole().velocity[keep])
    one = write_log(tmp_path / "one.mcap", one_log)
    two = write_logs(tmp_path / "two.mcap", [part([0, 1, 2, 3], A, wrench=True), part([4, 5, 6], B, rows=keep)])
    assert ingest(one, tmp_path / "one.h5", "-q")[0] == 0
    code, err = ingest(two, tmp_path / "two.h5", *BOTH)
    assert code == 0
    assert f"warning: {two}: {B} has 1 recording gap: every joint topic is cut there" in err.splitlines()
    t = read_dataset(tmp_path / "two.h5").demos[0].t
    assert not ((t > 8.0) & (t < 9.0)).any()  # nothing inside the wrist's silence
    da, db = read_dataset(tmp_path / "one.h5").demos[0], read_dataset(tmp_path / "two.h5").demos[0]
    # the upper arm had samples inside the gap, so its velocities came from them: same crop, same q
    np.testing.assert_allclose(db.t, da.t, atol=1e-9)
    np.testing.assert_allclose(db.q, da.q, atol=1e-12)


def test_spans_not_shared_are_left_out_with_a_warning(tmp_path: Path) -> None:
    two = write_logs(tmp_path / "two.mcap", [part([0, 1, 2, 3], A, wrench=True), part([4, 5, 6], B, rows=slice(300, None))])
    code, err = ingest(two, tmp_path / "two.h5", *BOTH)
    assert code == 0, err
    assert f"warning: {two}: the joint topics share only 3.00–20.79 s ({A} 0.00–20.79 s, {B} 3.00–20.79 s): the rest is left out" in err.splitlines()
    assert read_dataset(tmp_path / "two.h5").demos[0].t[0] >= 3.0


def test_a_topic_without_robot_joints_is_ignored(tmp_path: Path) -> None:
    one = write_log(tmp_path / "one.mcap", whole())
    two = write_logs(tmp_path / "two.mcap", [part(list(range(7)), A, wrench=True), part([0, 1], B, names=("finger_1", "finger_2"))])
    assert ingest(one, tmp_path / "one.h5", "-q")[0] == 0
    code, err = ingest(two, tmp_path / "two.h5", *BOTH)
    assert code == 0
    assert f"warning: {two}: --joint-topic {B} carries none of the robot's joints (it has finger_1, finger_2): ignored" in err.splitlines()
    same_dataset(tmp_path / "one.h5", tmp_path / "two.h5")


def test_bad_joint_topic_lists(tmp_path: Path) -> None:
    two = write_logs(tmp_path / "two.mcap", [part([0, 1, 2, 3], A, wrench=True), part([4, 5, 6], B)])
    code, err = ingest(two, tmp_path / "x.h5", "--joint-topic", A, "--joint-topic", A)
    assert (code, err) == (2, f"lwcpl: error: --joint-topic {A} is given twice; give each joint topic once\n")
    code, err = ingest(two, tmp_path / "x.h5", "--joint-topic", A, "--joint-topic", "/nope")
    assert code == 2 and err.startswith(f"lwcpl: error: --joint-topic /nope: no such topic in {two}; topics are: ")
    # both topics without joints 5-7: an error naming what each topic has
    three = write_logs(tmp_path / "three.mcap", [part([0, 1, 2, 3], A, wrench=True), part([1, 2], B)])
    code, err = ingest(three, tmp_path / "x.h5", *BOTH)
    assert code == 2 and len(err.splitlines()) == 1
    assert "missing lbr_iiwa_joint_5, lbr_iiwa_joint_6, lbr_iiwa_joint_7 on every topic" in err
    assert f"{B} has lbr_iiwa_joint_2, lbr_iiwa_joint_3" in err
    # one topic of two: the error names the other one and how to merge
    code, err = ingest(two, tmp_path / "x.h5", "--joint-topic", A)
    assert code == 2
    assert err.rstrip().endswith(f"{B} carries lbr_iiwa_joint_5, lbr_iiwa_joint_6, lbr_iiwa_joint_7: add it with another --joint-topic to merge the topics")
    # none: the ambiguity says that the option repeats
    code, err = ingest(two, tmp_path / "x.h5")
    assert code == 2 and err.rstrip().endswith("choose one with --joint-topic (repeat it to merge joints split over several topics)")
    assert not (tmp_path / "x.h5").exists()


def test_logged_velocities_are_merged_too(tmp_path: Path) -> None:
    one = write_log(tmp_path / "one.mcap", whole())
    two = write_logs(tmp_path / "two.mcap", [part([0, 1, 2, 3], A, wrench=True), part([4, 5, 6], B)])
    assert ingest(one, tmp_path / "one.h5", "-q", "--velocity", "log")[0] == 0
    assert ingest(two, tmp_path / "two.h5", "-q", "--velocity", "log", *BOTH)[0] == 0
    same_dataset(tmp_path / "one.h5", tmp_path / "two.h5")
    assert read_dataset(tmp_path / "two.h5").demos[0].velocity_source == "log"
    # one topic without velocities: none for the merged stream, and --velocity log says so
    bare = write_logs(tmp_path / "bare.mcap", [part([0, 1, 2, 3], A, wrench=True), dataclasses.replace(part([4, 5, 6], B), velocity=None)])
    code, err = ingest(bare, tmp_path / "bare.h5", "--velocity", "log", *BOTH)
    assert code == 2 and len(err.splitlines()) == 1 and f"({A} + {B})" in err, err


def test_a_two_arm_log(tmp_path: Path) -> None:
    """Two arms publishing the same joint names: both topics at once is refused; one arm per run works,
    and prefixed names on one aggregated topic are taken one arm at a time with --joint-map left_=."""
    log = whole()
    other = dataclasses.replace(log, position=log.position[::-1].copy())  # the right arm moves otherwise
    left, right = part(list(range(7)), "/left/joint_states", wrench=True), part(list(range(7)), "/right/joint_states", log=other)
    two = write_logs(tmp_path / "two.mcap", [left, right])
    code, err = ingest(two, tmp_path / "x.h5", "--joint-topic", "/left/joint_states", "--joint-topic", "/right/joint_states")
    assert code == 2 and err.startswith(f"lwcpl: error: {two}: joint lbr_iiwa_joint_1 is on both /left/joint_states and /right/joint_states")
    one = write_log(tmp_path / "one.mcap", log)
    assert ingest(one, tmp_path / "one.h5", "-q")[0] == 0
    assert ingest(two, tmp_path / "left.h5", "-q", "--joint-topic", "/left/joint_states")[0] == 0
    same_dataset(tmp_path / "one.h5", tmp_path / "left.h5")
    names = tuple(f"{side}_{n}" for side in ("left", "right") for n in log.joint_names)
    both = dataclasses.replace(log, joint_names=names, position=np.hstack([log.position, other.position]),
                               velocity=None if log.velocity is None else np.hstack([log.velocity, other.velocity]))
    agg = write_log(tmp_path / "agg.mcap", both)
    code, err = ingest(agg, tmp_path / "agg.h5", "--joint-map", "left_=")
    assert code == 0, err
    assert f"warning: {agg}: joints not in the robot model dropped: {', '.join(sorted(names[7:]))}" in err.splitlines()
    same_dataset(tmp_path / "one.h5", tmp_path / "agg.h5")


def test_a_topic_whose_samples_are_all_unusable(tmp_path: Path) -> None:
    bad = dataclasses.replace(whole(), position=np.full_like(whole().position, np.nan))
    two = write_logs(tmp_path / "two.mcap", [part([0, 1, 2, 3], A, wrench=True), part([4, 5, 6], B, log=bad)])
    code, err = ingest(two, tmp_path / "two.h5", *BOTH)
    assert code == 6
    assert err == (f"lwcpl: error: {two}: no usable joint-state samples on {B}: of its 2080 messages 0 malformed, "
                   "0 without its joints, 2080 with NaN or inf\n")


def test_a_sparse_topic_is_refused_by_name(tmp_path: Path) -> None:
    two = write_logs(tmp_path / "two.mcap", [part([0, 1, 2, 3], A, wrench=True), part([4, 5, 6], B, rows=slice(0, None, 20))])
    code, err = ingest(two, tmp_path / "two.h5", *BOTH)
    assert code == 2
    assert err.startswith(f"lwcpl: error: {two}: the joint states on {B} arrive at 5 Hz (median interval 0.2 s), below the 10 Hz floor")
