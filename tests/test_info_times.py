"""`lwcpl info`: per-topic start and end, and messages a recorder stamped at log time 0."""

from __future__ import annotations

import json
from pathlib import Path

from mcap.reader import make_reader
from mcap.writer import Writer
from typer.testing import CliRunner

from lwcpl_cli.cli.app import app

SAMPLE = Path(__file__).resolve().parents[1] / "sample_logs" / "wipe_01.mcap"


def _with_latched_at_zero(path: Path) -> None:
    """wipe_01's messages plus one /tf_static message stamped at log time 0, as some recorders do."""
    with SAMPLE.open("rb") as src, path.open("wb") as out:
        reader = make_reader(src)
        w = Writer(out)
        w.start()
        schemas, channels = {}, {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if schema.id not in schemas:
                schemas[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels:
                channels[channel.id] = w.register_channel(channel.topic, channel.message_encoding, schemas[schema.id])
            w.add_message(channels[channel.id], message.log_time, message.data, message.publish_time)
        latched = w.register_channel("/tf_static", "json", w.register_schema("tf", "jsonschema", b"{}"))
        w.add_message(latched, 0, json.dumps({"transforms": []}).encode(), 0)
        w.finish()


def test_log_time_zero_is_warned_and_left_out_of_the_duration(tmp_path: Path) -> None:
    path = tmp_path / "latched.mcap"
    _with_latched_at_zero(path)
    res = CliRunner().invoke(app, ["info", str(path), "--json"])
    assert res.exit_code == 0, res.output
    info = json.loads(res.stdout)
    assert abs(info["duration_s"] - 19.61) < 1e-6  # not 56 years
    assert "/tf_static: its first message has log time 0" in res.stderr
    topics = {t["topic"]: t for t in info["topics"]}
    assert topics["/tf_static"]["first_ns"] == 0
    assert topics["/joint_states"]["first_ns"] == info["start_ns"]


def test_per_topic_start_and_end_are_shown(tmp_path: Path) -> None:
    res = CliRunner().invoke(app, ["info", str(SAMPLE)])
    assert res.exit_code == 0
    row = next(line for line in res.stdout.splitlines() if line.strip().startswith("/joint_states"))
    assert "0.000" in row and "19.610" in row
