"""`ingest --wrench-log`: the F/T recording in a log of its own, paired by log time."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap.writer import Writer
from typer.testing import CliRunner

from lwcpl_cli.artifacts.dataset import read_dataset
from lwcpl_cli.cli.app import app

SAMPLE = Path(__file__).resolve().parents[1] / "sample_logs" / "wipe_02.mcap"
runner = CliRunner()


def _split(path_joints: Path, path_wrench: Path) -> None:
    """wipe_02 as two logs, as two recorders would write them: joint states, and the F/T sensor."""
    with SAMPLE.open("rb") as src, path_joints.open("wb") as fj, path_wrench.open("wb") as fw:
        writers = {"/joint_states": Writer(fj), "/ft_sensor/wrench": Writer(fw)}
        for w in writers.values():
            w.start()
        ids: dict[tuple[str, int], int] = {}
        for schema, channel, message in make_reader(src).iter_messages(log_time_order=False):
            w = writers[channel.topic]
            if (channel.topic, channel.id) not in ids:
                sid = w.register_schema(schema.name, schema.encoding, schema.data)
                ids[(channel.topic, channel.id)] = w.register_channel(channel.topic, channel.message_encoding, sid)
            w.add_message(ids[(channel.topic, channel.id)], message.log_time, message.data, message.publish_time)
        for w in writers.values():
            w.finish()


def test_a_wrench_log_gives_the_dataset_of_the_single_log(tmp_path: Path) -> None:
    joints, wrench = tmp_path / "joints.mcap", tmp_path / "ft.mcap"
    _split(joints, wrench)
    assert runner.invoke(app, ["-q", "ingest", str(SAMPLE), "-o", str(tmp_path / "one.h5")]).exit_code == 0
    res = runner.invoke(app, ["ingest", str(joints), "--wrench-log", str(wrench), "-o", str(tmp_path / "two.h5"), "--json"])
    assert res.exit_code == 0, res.output
    a, b = read_dataset(tmp_path / "one.h5").demos[0], read_dataset(tmp_path / "two.h5").demos[0]
    np.testing.assert_array_equal(a.t, b.t)  # the same crop: contact comes from the paired wrench
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.wrench, b.wrench)
    # without the wrench, ingest crops by motion alone: a different (longer) span
    alone = runner.invoke(app, ["-q", "ingest", str(joints), "-o", str(tmp_path / "alone.h5")])
    assert alone.exit_code == 0 and read_dataset(tmp_path / "alone.h5").demos[0].wrench is None


def test_wrench_log_errors(tmp_path: Path) -> None:
    joints, wrench = tmp_path / "joints.mcap", tmp_path / "ft.mcap"
    _split(joints, wrench)
    res = runner.invoke(app, ["ingest", str(joints), "--wrench-log", str(joints), "-o", str(tmp_path / "x.h5")])
    assert res.exit_code == 2 and "--wrench-log" in res.stderr and "no WrenchStamped-shaped topic" in res.stderr
    res = runner.invoke(app, ["ingest", str(joints), "--wrench-log", str(tmp_path / "none.mcap"), "-o", str(tmp_path / "y.h5")])
    assert res.exit_code == 2 and len(res.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x.h5").exists() and not (tmp_path / "y.h5").exists()
