"""Damaged MCAPs: CRCs checked, a bad chunk skipped and reported by its byte offset, the rest
kept byte for byte, exit 3; one undecodable message counted; truncation wording; file order.

Every log is generated here (multi-chunk, with and without a summary) and damaged by XOR-ing
bytes or cutting the file.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest
from mcap.writer import CompressionType, IndexType, Writer
from test_logs_helpers import demo_log
from typer.testing import CliRunner

from lwcpl_cli.cli.app import app
from lwcpl_cli.logs import ros
from lwcpl_cli.logs.mcap_source import McapSource
from lwcpl_cli.logs.reader import open_log

runner = CliRunner()
NAMES = [f"lbr_iiwa_joint_{i}" for i in range(1, 8)]


def _cdr(pos: list[float], stamp: int) -> bytes:
    types = ros.typestore(2).types
    sec, nsec = divmod(stamp, 1_000_000_000)
    header = types["std_msgs/msg/Header"](stamp=types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), frame_id="")
    msg = types[ros.JOINT_STATE](header=header, name=NAMES, position=np.asarray(pos), velocity=np.zeros(0), effort=np.zeros(0))
    return bytes(ros.typestore(2).serialize_cdr(msg, ros.JOINT_STATE))


def write_mcap(path: Path, *, summary: bool = True, compression: str = "zstd", chunk_size: int = 20_000,
               t_ns: np.ndarray | None = None, payloads: dict[int, bytes] | None = None, data_crc: bool = False) -> Path:
    """The synthetic demonstration's joint states as a multi-chunk MCAP (≈15 chunks)."""
    log = demo_log(wrench=False)
    t = log.t_ns if t_ns is None else t_ns
    with open(path, "wb") as fh:
        kw = {} if summary else {"index_types": IndexType.NONE, "repeat_channels": False, "repeat_schemas": False,
                                 "use_statistics": False, "use_summary_offsets": False}
        w = Writer(fh, chunk_size=chunk_size, compression=CompressionType[compression.upper()], enable_data_crcs=data_crc, **kw)  # type: ignore[arg-type]
        w.start(profile="ros2", library="test")
        sid = w.register_schema(ros.JOINT_STATE, "ros2msg", ros.msgdef(ros.JOINT_STATE, 2)[0].encode())
        cid = w.register_channel("/joint_states", "cdr", sid)
        for i, (ti, row) in enumerate(zip(t.tolist(), log.position.tolist(), strict=True)):
            data = (payloads or {}).get(i) or _cdr(row, ti)
            w.add_message(cid, ti, data, ti, sequence=i)
        w.finish()
    return path


def records(data: bytes) -> list[tuple[int, int, int]]:
    """(opcode, offset, total length) of the data-section records, up to and with DataEnd."""
    pos, out = 8, []
    while pos + 9 <= len(data):
        op, ln = struct.unpack_from("<BQ", data, pos)
        out.append((op, pos, 9 + ln))
        if op == 0x0F:
            break
        pos += 9 + ln
    return out


def chunks(data: bytes) -> list[tuple[int, int]]:
    return [(off, ln) for op, off, ln in records(data) if op == 0x06]


def raw_messages(path: Path) -> tuple[list[tuple[str, int, bytes]], McapSource]:
    with open_log(path) as src:
        assert isinstance(src, McapSource)
        return [(m.topic, m.log_ns, bytes(m.msg)) for m in src.iter_messages(decode=False)], src


def xor(data: bytes, at: int, n: int = 8) -> bytes:
    b = bytearray(data)
    for i in range(n):
        b[at + i] ^= 0xA5
    return bytes(b)


def one_warning(result, code: int, *fragments: str) -> None:  # type: ignore[no-untyped-def]
    assert result.exit_code == code, result.output
    assert "Traceback" not in result.output
    for f in fragments:
        assert f in result.stderr, result.stderr


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> dict[tuple[bool, str], Path]:
    d = tmp_path_factory.mktemp("crc")
    return {(s, c): write_mcap(d / f"{'idx' if s else 'flat'}_{c}.mcap", summary=s, compression=c)
            for s in (True, False) for c in ("zstd", "none")}


@pytest.mark.parametrize("summary", [True, False], ids=["indexed", "no-summary"])
@pytest.mark.parametrize("compression", ["zstd", "none"])
def test_a_damaged_chunk_is_skipped_and_the_rest_kept_byte_for_byte(tmp_path: Path, logs, summary: bool, compression: str) -> None:  # type: ignore[no-untyped-def]
    good = logs[(summary, compression)]
    ref, _ = raw_messages(good)
    data = good.read_bytes()
    cs = chunks(data)
    assert len(cs) >= 10
    off, ln = cs[3]
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(xor(data, off + ln // 2))
    got, src = raw_messages(bad)
    # the lost chunk's messages are a contiguous run: everything before and after it is exact
    k = next(i for i in range(len(got)) if got[i] != ref[i])
    lost = len(ref) - len(got)
    assert 40 < lost < 100
    assert got == ref[:k] + ref[k + lost :]
    loss = src.loss
    assert loss is not None and [d.offset for d in loss.damaged] == [off] and loss.damaged[0].length == ln
    if summary:  # the index says what the chunk held
        assert loss.damaged[0].messages == lost
    text = loss.describe(len(got))
    assert f"skipped the chunk at byte {off} ({ln} of {bad.stat().st_size} bytes" in text
    assert "CRC mismatch" in text or "does not decompress" in text


def test_without_crc_checks_the_flip_goes_through(tmp_path: Path, logs) -> None:  # type: ignore[no-untyped-def]
    """Why the check matters: one flipped bit in an uncompressed chunk changes a joint angle silently."""
    good = logs[(True, "none")]
    data = good.read_bytes()
    off, ln = chunks(data)[3]
    # flip one bit inside a float64 of a message payload: the last 8 bytes before the next record
    at = off + ln - 200
    bad = tmp_path / "flip.mcap"
    bad.write_bytes(data[:at] + bytes([data[at] ^ 0x10]) + data[at + 1 :])
    with open_log(bad) as src:
        assert sum(1 for _ in src.iter_messages(decode=False)) < 1000 and src.loss is not None
    unchecked = McapSource(bad, validate_crcs=False)
    try:
        assert sum(1 for _ in unchecked.iter_messages(decode=False)) == 1000 and unchecked.loss is None
    finally:
        unchecked.close()


def test_zstd_xor_gives_exit_3_not_70_in_info_and_ingest(tmp_path: Path, logs) -> None:  # type: ignore[no-untyped-def]
    good = logs[(True, "zstd")]
    data = good.read_bytes()
    off, ln = chunks(data)[5]
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(xor(data, off + ln // 2))
    r = runner.invoke(app, ["info", str(bad)])
    one_warning(r, 3, f"skipped the chunk at byte {off}", "read 9")
    r = runner.invoke(app, ["ingest", str(bad), "-o", str(tmp_path / "ds.h5"), "--no-crop", "--no-circle"])
    one_warning(r, 3, f"skipped the chunk at byte {off}")
    assert (tmp_path / "ds.h5").is_file()


def test_every_chunk_of_an_indexed_file_damaged_in_turn(tmp_path: Path, logs) -> None:  # type: ignore[no-untyped-def]
    """Header, compressed body or tail of any chunk: skipped alone, never an exception."""
    good = logs[(True, "zstd")]
    ref, _ = raw_messages(good)
    data = good.read_bytes()
    for off, ln in chunks(data):
        for at in (off + 9 + 20, off + 9 + 45, off + ln - 12):  # crc/size fields, the zstd frame, its end
            bad = tmp_path / "bad.mcap"
            bad.write_bytes(xor(data, at))
            got, src = raw_messages(bad)
            assert src.loss is not None and [d.offset for d in src.loss.damaged] == [off], (off, at)
            assert set(got) <= set(ref) and len(got) == len(ref) - src.loss.damaged[0].messages


def test_damage_in_the_first_chunk_of_a_summaryless_file_loses_its_channel(tmp_path: Path, logs) -> None:  # type: ignore[no-untyped-def]
    data = logs[(False, "zstd")].read_bytes()
    off, ln = chunks(data)[0]
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(xor(data, off + ln // 2))
    got, src = raw_messages(bad)
    assert got == []
    assert src.loss is not None
    text = src.loss.describe(0)
    assert f"skipped the chunk at byte {off}" in text and "the channel's definition was in a damaged part" in text


def test_one_undecodable_message_is_counted_not_fatal(tmp_path: Path) -> None:
    path = write_mcap(tmp_path / "garbage.mcap", payloads={300: b"\x00\x01\x00\x00garbage", 301: b"\x00"})
    with open_log(path) as src:
        msgs = list(src.iter_messages())
        assert len(msgs) == 998
        loss = src.loss
    assert loss is not None and loss.undecodable == {"/joint_states": 2}
    assert "skipped 2 messages that do not decode (2 on /joint_states; first: " in loss.describe(998)
    r = runner.invoke(app, ["ingest", str(path), "-o", str(tmp_path / "ds.h5"), "--no-crop", "--no-circle"])
    one_warning(r, 3, "skipped 2 messages that do not decode")


def test_a_topic_that_never_decodes_is_broken_not_data_loss(tmp_path: Path) -> None:
    path = write_mcap(tmp_path / "broken.mcap", payloads=dict.fromkeys(range(1000), b"\x00\x01\x00\x00no"))
    r = runner.invoke(app, ["info", str(path), "--json"])
    assert r.exit_code == 0, r.output
    assert "do not decode" in r.stdout  # the topic is listed as undecodable
    r = runner.invoke(app, ["ingest", str(path), "-o", str(tmp_path / "ds.h5")])
    assert r.exit_code == 2 and "no sensor_msgs/JointState-shaped topic" in r.stderr, r.output


def test_a_damaged_summary_is_read_by_streaming_without_loss(tmp_path: Path, logs) -> None:  # type: ignore[no-untyped-def]
    good = logs[(True, "zstd")]
    ref, _ = raw_messages(good)
    data = good.read_bytes()
    data_end = next(off + ln for op, off, ln in records(data) if op == 0x0F)
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(xor(data, data_end + 40, 2))  # inside the summary's first record
    got, src = raw_messages(bad)
    assert not src.indexed and got == ref and src.loss is None
    assert any("summary section fails its CRC" in w for w in src.warnings)
    r = runner.invoke(app, ["info", str(bad)])  # nothing is lost: exit 0, with the warning
    assert r.exit_code == 0 and "the summary section fails its CRC (the index is damaged, not the data)" in r.stderr, r.output


def test_data_section_crc_catches_damage_outside_chunks(tmp_path: Path) -> None:
    """A chunk's message index lies outside every chunk: only the data-section CRC covers it."""
    data = write_mcap(tmp_path / "dcrc.mcap", data_crc=True).read_bytes()
    mi = next(off for op, off, _ in records(data) if op == 0x07)
    bad = tmp_path / "bad.mcap"
    # drop the footer so the file is read by streaming, then damage a message index
    cut = next(off for op, off, _ in records(data) if op == 0x0F) + 13
    bad.write_bytes(xor(data, mi + 20, 1)[:cut])
    got, src = raw_messages(bad)
    assert len(got) == 1000
    assert src.loss is not None and "fails its CRC although every chunk passes its own" in src.loss.describe(1000)


def test_truncation_wording(tmp_path: Path, logs) -> None:  # type: ignore[no-untyped-def]
    data = logs[(False, "zstd")].read_bytes()
    recs = records(data)
    data_end = recs[-1][1]
    cut = tmp_path / "cut.mcap"
    # mid-record: says "truncated", never an exception's class name
    cut.write_bytes(data[: recs[4][1] + 5])
    _, src = raw_messages(cut)
    assert src.loss is not None
    text = src.loss.describe(1)
    assert text.startswith(f"log truncated after byte {recs[4][1]}: ") and "error" not in text.lower()
    # exactly at the end of the data (before the data-end record): no "last 0 bytes"
    cut.write_bytes(data[:data_end])
    got, src = raw_messages(cut)
    assert len(got) == 1000 and src.loss is not None
    text = src.loss.describe(1000)
    assert "the last 0" not in text and "at a record boundary, but was never finished (no data-end record or index)" in text
    # after the data-end record: every message is there, nothing is lost
    cut.write_bytes(data[: data_end + recs[-1][2]])
    got, src = raw_messages(cut)
    assert len(got) == 1000 and src.loss is None
    r = runner.invoke(app, ["info", str(cut)])
    assert r.exit_code == 0, r.output


def _jump_times() -> np.ndarray:
    t = demo_log(wrench=False).t_ns.copy()
    t[600:] -= 5_000_000_000  # the clock jumps back 5 s at sample 600 (6 s)
    return t


@pytest.mark.parametrize("summary", [True, False], ids=["indexed", "no-summary"])
def test_clock_jump_backwards_reads_in_file_order(tmp_path: Path, summary: bool) -> None:
    t = _jump_times()
    path = write_mcap(tmp_path / "jump.mcap", summary=summary, t_ns=t)
    got, _ = raw_messages(path)
    assert [m[1] for m in got] == t.tolist()  # record order, not log-time order


def test_clock_jump_backwards_same_verdict_with_and_without_summary(tmp_path: Path) -> None:
    t = _jump_times()
    results = []
    for summary in (True, False):
        path = write_mcap(tmp_path / f"jump_{summary}.mcap", summary=summary, t_ns=t)
        r = runner.invoke(app, ["ingest", str(path), "-o", str(tmp_path / f"ds_{summary}.h5"), "--no-crop", "--no-circle"])
        results.append((r.exit_code, r.stderr.replace(str(path), "LOG")))
    assert results[0] == results[1]
    assert results[0][0] == 6 and "backwards" in results[0][1], results[0]


def test_clock_jump_backwards_in_a_db3_reads_in_recorded_order(tmp_path: Path) -> None:
    """rosbag2 sqlite3 storage: insertion order (as recorded), not sorted by timestamp."""
    from rosbags.rosbag2 import StoragePlugin, Writer as Rosbag2Writer

    t = _jump_times()
    log = demo_log(wrench=False)
    bag = tmp_path / "jump_db3"
    w = Rosbag2Writer(bag, version=9, storage_plugin=StoragePlugin.SQLITE3)
    w.open()
    conn = w.add_connection("/joint_states", ros.JOINT_STATE, typestore=ros.typestore(2))
    for ti, row in zip(t.tolist(), log.position.tolist(), strict=True):
        w.write(conn, ti, _cdr(row, ti))
    w.close()
    with open_log(bag) as src:
        assert [m.log_ns for m in src.iter_messages(decode=False)] == t.tolist()
    mcap = write_mcap(tmp_path / "jump.mcap", t_ns=t)
    codes = [runner.invoke(app, ["ingest", str(p), "-o", str(tmp_path / f"{p.stem}.h5"), "--no-crop", "--no-circle"]) for p in (bag, mcap)]
    assert codes[0].exit_code == codes[1].exit_code == 6, [c.output for c in codes]
    assert "backwards" in codes[0].stderr


def test_attachments_in_a_summaryless_file_are_passed_over_with_the_crc_kept(tmp_path: Path) -> None:
    path = tmp_path / "att.mcap"
    with open(path, "wb") as fh:
        w = Writer(fh, chunk_size=20_000, enable_data_crcs=True, index_types=IndexType.NONE, repeat_channels=False,
                   repeat_schemas=False, use_statistics=False, use_summary_offsets=False)
        w.start(profile="ros2", library="test")
        sid = w.register_schema(ros.JOINT_STATE, "ros2msg", ros.msgdef(ros.JOINT_STATE, 2)[0].encode())
        cid = w.register_channel("/joint_states", "cdr", sid)
        log = demo_log(wrench=False)
        for i, (ti, row) in enumerate(zip(log.t_ns.tolist(), log.position.tolist(), strict=True)):
            w.add_message(cid, ti, _cdr(row, ti), ti, sequence=i)
            if i == 500:
                w.add_attachment(ti, ti, "calib.bin", "application/octet-stream", bytes(range(256)) * 8000)
        w.finish()
    got, src = raw_messages(path)
    assert not src.indexed and len(got) == 1000 and src.loss is None
    bad = tmp_path / "bad.mcap"
    data = path.read_bytes()
    at = data.index(bytes(range(256)) * 4) + 1000
    bad.write_bytes(data[:at] + bytes([data[at] ^ 1]) + data[at + 1 :])  # a flipped bit in the attachment
    got, src = raw_messages(bad)
    assert len(got) == 1000 and src.loss is not None and "fails its CRC although every chunk passes" in src.loss.describe(1000)


def test_ingest_says_when_it_read_a_damaged_summary_by_streaming(tmp_path: Path) -> None:
    """ingest warns as info does: the data are read in full (exit 0), the index was damaged."""
    good = Path(__file__).resolve().parents[1] / "sample_logs" / "wipe_01.mcap"
    data = good.read_bytes()
    data_end = next(off + ln for op, off, ln in records(data) if op == 0x0F)
    bad = tmp_path / "wipe_01.mcap"
    bad.write_bytes(xor(data, data_end + 40, 2))
    r = runner.invoke(app, ["ingest", str(bad), "-o", str(tmp_path / "ds.h5")])
    assert r.exit_code == 0, r.output
    assert "the summary section fails its CRC (the index is damaged, not the data)" in r.stderr
    ref = runner.invoke(app, ["ingest", str(good), "-o", str(tmp_path / "ref.h5")])
    assert ref.exit_code == 0
    from lwcpl_cli.artifacts.dataset import read_dataset

    a, b = read_dataset(tmp_path / "ds.h5").demos[0], read_dataset(tmp_path / "ref.h5").demos[0]
    np.testing.assert_array_equal(a.q, b.q)
