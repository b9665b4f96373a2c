"""Damaged bytes anywhere in a log of any format give a clean answer, never an exception:
`info` and the reader either succeed (exit 0), refuse with a LogError (exit 2) or report the
loss (exit 3). 8 bytes are XOR-ed at fixed pseudo-random places, and the file is cut."""

from __future__ import annotations

import random
from pathlib import Path

import pytest
from test_logs_helpers import demo_log

from lwcpl_cli.errors import LwcplError
from lwcpl_cli.logs.joint_log import read_joint_log
from lwcpl_cli.logs.summary import summarize
from lwcpl_cli.logs.writers import write_log

FORMATS = ["mcap-ros2", "bag", "rosbag2-db3", "rosbag2-mcap"]
TRIALS = 12


def _storage(path: Path) -> Path:
    return path if path.is_file() else next(p for p in sorted(path.iterdir()) if p.name != "metadata.yaml")


@pytest.mark.parametrize("fmt", FORMATS)
@pytest.mark.parametrize("damage", ["xor", "cut"])
def test_damage_anywhere_is_a_clean_answer(tmp_path: Path, fmt: str, damage: str) -> None:
    path = write_log(tmp_path / ("log.mcap" if fmt == "mcap-ros2" else "log.bag" if fmt == "bag" else "log"), demo_log(), format=fmt)
    target = _storage(path)
    orig = target.read_bytes()
    rng = random.Random(f"{fmt}-{damage}")
    outcomes = set()
    for _ in range(TRIALS):
        at = rng.randrange(len(orig))
        if damage == "xor":
            b = bytearray(orig)
            for k in range(min(8, len(b) - at)):
                b[at + k] ^= rng.randrange(1, 256)
            target.write_bytes(bytes(b))
        else:
            target.write_bytes(orig[:at])
        for read in (summarize, read_joint_log):
            try:
                read(path)
                outcomes.add("ok")
            except LwcplError as exc:  # a clean, one-line refusal
                assert exc.exit_code in (2, 3, 6) and "\n" not in exc.message, exc.message
                outcomes.add(type(exc).__name__)
    if (fmt, damage) == ("rosbag2-db3", "cut"):  # SQLite refuses a cut database file: no page-level recovery here
        assert outcomes == {"NotALog"}
    else:
        assert "ok" in outcomes  # most damage is read past (and reported), not refused


def _by_topic(path: Path) -> tuple[dict[str, list[tuple[int, bytes]]], object]:
    from lwcpl_cli.logs.reader import open_log

    out: dict[str, list[tuple[int, bytes]]] = {}
    with open_log(path) as src:
        for m in src.iter_messages(decode=False):
            out.setdefault(m.topic, []).append((m.log_ns, bytes(m.msg)))
        return out, src.loss


def test_a_damaged_chunk_in_an_indexed_ros1_bag_keeps_what_came_before(tmp_path: Path) -> None:
    import rosbags.rosbag1.writer as rw
    from test_logs_salvage import chunk_starts

    mp = pytest.MonkeyPatch()
    init = rw.Writer.__init__

    def small(self, *a, **k):  # type: ignore[no-untyped-def]
        init(self, *a, **k)
        self.chunk_threshold = 20_000

    mp.setattr(rw.Writer, "__init__", small)
    try:
        good = write_log(tmp_path / "good.bag", demo_log(), format="bag", compression="lz4")
    finally:
        mp.undo()
    ref, _ = _by_topic(good)
    data = good.read_bytes()
    at = chunk_starts(data)[6] + 300  # inside the lz4 frame of the 7th chunk; the index stays intact
    bad = tmp_path / "bad.bag"
    bad.write_bytes(data[:at] + bytes(b ^ 0x5A for b in data[at : at + 8]) + data[at + 8 :])
    got, loss = _by_topic(bad)
    n = sum(len(v) for v in got.values())
    assert 400 < n < 2000
    for topic, msgs in got.items():
        assert msgs == ref[topic][: len(msgs)]
    assert loss is not None and "reading stopped after log time" in loss.describe(n)  # type: ignore[attr-defined]


def test_an_impossible_log_time_in_a_chunk_without_crc_is_skipped(tmp_path: Path) -> None:
    """rosbags writes MCAP chunks without CRCs: a damaged time cannot be caught by a CRC."""
    import struct

    bag = write_log(tmp_path / "bag", demo_log(wrench=False), format="rosbag2-mcap")
    storage = _storage(bag)
    data = bytearray(storage.read_bytes())
    # the 100th message record: opcode 0x05, length, channel id (2), sequence (4), log time (8)
    first = data.index(b"\x05", data.index(b"\x06", 8) + 60)
    pos, seen = first, 0
    while seen < 100:
        pos += 9 + struct.unpack_from("<Q", data, pos + 1)[0]
        seen += 1
    assert data[pos] == 0x05
    data[pos + 9 + 2 + 4 + 7] = 0xFF  # the top byte of the log time
    storage.write_bytes(bytes(data))
    got, loss = _by_topic(bag)
    assert len(got["/joint_states"]) == 999
    assert loss is not None and "skipped 1 messages with an impossible log time" in loss.describe(999)  # type: ignore[attr-defined]


def test_damaged_rows_of_a_db3_are_skipped_and_counted(tmp_path: Path) -> None:
    import sqlite3

    bag = write_log(tmp_path / "bag", demo_log(wrench=False), format="rosbag2-db3")
    db = sqlite3.connect(_storage(bag))
    db.execute("UPDATE messages SET topic_id = 99 WHERE id = 10")
    db.execute("UPDATE messages SET topic_id = CAST(x'ff00fe' AS TEXT) WHERE id = 20")
    db.commit()
    db.close()
    got, loss = _by_topic(bag)
    assert len(got["/joint_states"]) == 998
    assert loss is not None and "skipped 2 damaged message rows" in loss.describe(998)  # type: ignore[attr-defined]
