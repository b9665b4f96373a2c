"""ROS 1 bags rosbags cannot open (cut short, unindexed `.bag.active`) are read as far as they
go, exit 3 with the same warning as MCAP; the messages before the damage are exact."""

from __future__ import annotations

import struct
from pathlib import Path

import pytest
import rosbags.rosbag1.writer as rosbag1_writer
from test_logs_helpers import demo_log
from typer.testing import CliRunner

from lwcpl_cli.artifacts.dataset import read_dataset
from lwcpl_cli.cli.app import app
from lwcpl_cli.logs.bag_salvage import _records
from lwcpl_cli.logs.reader import open_log
from lwcpl_cli.logs.writers import write_log

runner = CliRunner()
MAGIC_LEN = len(b"#ROSBAG V2.0\n")


@pytest.fixture(scope="module")
def bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The demonstration as ROS 1 bags of ≈20 chunks, one per compression."""
    folder = tmp_path_factory.mktemp("bags")
    mp = pytest.MonkeyPatch()
    init = rosbag1_writer.Writer.__init__

    def small_chunks(self, *a, **k):  # type: ignore[no-untyped-def]
        init(self, *a, **k)
        self.chunk_threshold = 20_000

    mp.setattr(rosbag1_writer.Writer, "__init__", small_chunks)
    try:
        return {c: write_log(folder / f"demo_{c}.bag", demo_log(), format="bag", compression=c) for c in ("none", "bz2", "lz4")}
    finally:
        mp.undo()


def by_topic(path: Path) -> tuple[dict[str, list[tuple[int, bytes]]], object]:
    out: dict[str, list[tuple[int, bytes]]] = {}
    with open_log(path) as src:
        for m in src.iter_messages(decode=False):
            out.setdefault(m.topic, []).append((m.log_ns, bytes(m.msg)))
        return out, src.loss


def top_records(data: bytes) -> list[tuple[int, dict[str, bytes], int]]:
    """(offset, header fields, end) of the top-level records after the magic."""
    return [(MAGIC_LEN + off, h, MAGIC_LEN + end) for off, h, _, end in _records(data[MAGIC_LEN:])]


def chunk_starts(data: bytes) -> list[int]:
    return [off for off, h, _ in top_records(data) if h["op"] == b"\x05"]


@pytest.mark.parametrize("compression", ["none", "bz2", "lz4"])
@pytest.mark.parametrize("frac", [0.3, 0.75])
def test_a_cut_bag_keeps_every_message_before_the_cut(tmp_path: Path, bags: dict[str, Path], compression: str, frac: float) -> None:
    good = bags[compression]
    ref, _ = by_topic(good)
    data = good.read_bytes()
    cut = tmp_path / "cut.bag"
    cut.write_bytes(data[: int(len(data) * frac)])
    got, loss = by_topic(cut)
    n = sum(len(v) for v in got.values())
    assert 0.2 * 2000 < n < frac * 2000 + 100
    for topic, msgs in got.items():  # byte-exact, in order, up to the damage
        assert msgs == ref[topic][: len(msgs)]
    # whole chunks before the cut are all there (the last one, cut, as far as it decompresses)
    last_whole = max(s for s in chunk_starts(data) if s < len(cut.read_bytes()))
    assert loss is not None and loss.bytes_intact >= last_whole and loss.cut_reason == "truncated"  # type: ignore[attr-defined]
    assert loss.describe(n).startswith(f"log truncated after byte {loss.bytes_intact}: read {n} messages")  # type: ignore[attr-defined]


def _active(data: bytes, k: int, keep: float) -> bytes:
    """What a killed `rosbag record` leaves: index_pos 0, chunk k still open (sizes 0), cut inside it."""
    header_at = data.index(b"index_pos=") + len(b"index_pos=")
    out = bytearray(data[: header_at] + b"\x00" * 8 + data[header_at + 8 :])
    off, h, end = next(r for r in top_records(data) if r[0] == chunk_starts(data)[k])
    (hlen,) = struct.unpack_from("<I", out, off)
    size_at = bytes(out[off : off + 4 + hlen]).index(b"size=") + len(b"size=")
    out[off + size_at : off + size_at + 4] = b"\x00" * 4
    out[off + 4 + hlen : off + 8 + hlen] = b"\x00" * 4  # data length still 0
    body_end = off + 8 + hlen + int((end - off - 8 - hlen) * keep)
    return bytes(out[:body_end])


def test_an_unindexed_bag_active_is_read_with_its_open_chunk(tmp_path: Path, bags: dict[str, Path]) -> None:
    good = bags["none"]
    ref, _ = by_topic(good)
    p = tmp_path / "rec.bag.active"
    p.write_bytes(_active(good.read_bytes(), k=5, keep=0.5))
    got, loss = by_topic(p)
    n = sum(len(v) for v in got.values())
    before = sum(len(v) for v in by_topic_prefix(good, chunk_starts(good.read_bytes())[5]).values())
    assert n > before  # the open chunk's complete records were read too
    for topic, msgs in got.items():
        assert msgs == ref[topic][: len(msgs)]
    assert loss is not None and "truncated" in loss.describe(n)  # type: ignore[attr-defined]


def by_topic_prefix(good: Path, end: int) -> dict[str, list[tuple[int, bytes]]]:
    """Messages of the whole chunks before byte ``end`` (a cut there, read by the salvage)."""
    tmp = good.with_name("prefix.bag")
    tmp.write_bytes(good.read_bytes()[:end])
    try:
        return by_topic(tmp)[0]
    finally:
        tmp.unlink()


def test_a_bag_that_ends_after_whole_chunks_but_without_index(tmp_path: Path, bags: dict[str, Path]) -> None:
    data = bags["lz4"].read_bytes()
    end = chunk_starts(data)[8]
    header_at = data.index(b"index_pos=") + len(b"index_pos=")
    p = tmp_path / "noindex.bag"
    p.write_bytes(data[:header_at] + b"\x00" * 8 + data[header_at + 8 : end])
    got, loss = by_topic(p)
    n = sum(len(v) for v in got.values())
    assert n > 600 and loss is not None
    text = loss.describe(n)  # type: ignore[attr-defined]
    assert "at a record boundary" in text and "the last 0" not in text


def test_info_and_ingest_of_a_cut_bag_exit_3(tmp_path: Path, bags: dict[str, Path]) -> None:
    data = bags["bz2"].read_bytes()
    cut = tmp_path / "cut.bag"
    cut.write_bytes(data[: int(len(data) * 0.8)])
    r = runner.invoke(app, ["info", str(cut)])
    assert r.exit_code == 3, r.output
    assert "log truncated after byte" in r.stderr and "Traceback" not in r.output
    out = tmp_path / "ds.h5"
    r = runner.invoke(app, ["ingest", str(cut), "-o", str(out), "--no-crop", "--no-circle"])
    assert r.exit_code == 3, r.output
    assert "log truncated after byte" in r.stderr and "read " in r.stderr
    assert read_dataset(out).demos[0].n_samples > 400


def test_a_bag_cut_inside_its_first_chunk_holds_no_messages(tmp_path: Path, bags: dict[str, Path]) -> None:
    data = bags["bz2"].read_bytes()
    cut = tmp_path / "cut.bag"
    cut.write_bytes(data[: chunk_starts(data)[0] + 100])
    r = runner.invoke(app, ["ingest", str(cut), "-o", str(tmp_path / "ds.h5")])
    assert r.exit_code == 2 and "holds no messages" in r.stderr and "truncated" in r.stderr, r.output
