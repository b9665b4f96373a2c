"""Round trips: every writer/reader pair returns the log, and every container and encoding
gives the same dataset (to float tolerance)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_logs_helpers import demo_log, iiwa

from lwcpl_cli.ingest.log_ingest import IngestOptions, ingest_logs
from lwcpl_cli.logs.joint_log import read_joint_log
from lwcpl_cli.logs.writers import FORMATS, write_log

ALL = sorted(FORMATS)


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    path = write_log(tmp_path_factory.mktemp("ref") / "ref.mcap", demo_log())
    ds, report = ingest_logs([path], iiwa())
    return ds.demos[0], report.demos[0]


@pytest.mark.parametrize("fmt", ALL)
def test_reader_returns_what_the_writer_wrote(tmp_path: Path, fmt: str) -> None:
    log = demo_log()
    back = read_joint_log(write_log(tmp_path / "log", log, format=fmt))
    assert back.joint_names == log.joint_names
    np.testing.assert_array_equal(back.t_ns, log.t_ns)
    np.testing.assert_array_equal(back.header_ns, log.header_ns)
    np.testing.assert_array_equal(back.position, log.position)
    np.testing.assert_array_equal(back.wrench_t_ns, log.wrench_t_ns)
    np.testing.assert_array_equal(back.wrench, log.wrench)
    assert back.wrench_frame == "lwcpl_tool"


@pytest.mark.parametrize("fmt", ALL)
def test_every_format_gives_the_same_dataset(tmp_path: Path, fmt: str, reference) -> None:  # type: ignore[no-untyped-def]
    ref, ref_report = reference
    path = write_log(tmp_path / "log", demo_log(), format=fmt)
    ds, report = ingest_logs([path], iiwa())
    d = ds.demos[0]
    for key in ("t", "q", "u", "wrench"):
        np.testing.assert_allclose(getattr(d, key), getattr(ref, key), rtol=0, atol=1e-12, err_msg=key)
    assert (d.crop_start, d.crop_end) == (ref.crop_start, ref.crop_end)
    assert d.circle is not None and ref.circle is not None
    np.testing.assert_allclose(d.circle.centre, ref.circle.centre, atol=1e-12)
    assert report.demos[0].joint_messages == ref_report.joint_messages == 1000


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_mcap_compressions_round_trip(tmp_path: Path, compression: str) -> None:
    log = demo_log(wrench=False)
    back = read_joint_log(write_log(tmp_path / "c.mcap", log, compression=compression))
    np.testing.assert_array_equal(back.position, log.position)


@pytest.mark.parametrize("compression", ["bz2", "lz4", "none"])
def test_bag_compressions_round_trip(tmp_path: Path, compression: str) -> None:
    log = demo_log(wrench=False)
    back = read_joint_log(write_log(tmp_path / "c.bag", log, format="bag", compression=compression))
    np.testing.assert_array_equal(back.position, log.position)


def test_header_time_source_uses_the_stamps(tmp_path: Path, reference) -> None:  # type: ignore[no-untyped-def]
    ref, _ = reference
    log = demo_log(wrench=False)
    log.header_ns = log.t_ns - 10_000_000 + (np.arange(log.t_ns.size) % 3) * 1_000_000  # lag with jitter
    path = write_log(tmp_path / "h.mcap", log)
    by_header = ingest_logs([path], iiwa(), IngestOptions(time_source="header", crop=False, circle=False))[0].demos[0]
    by_log = ingest_logs([path], iiwa(), IngestOptions(crop=False, circle=False))[0].demos[0]
    assert by_header.q.shape == by_log.q.shape
    assert not np.allclose(by_header.q, by_log.q, atol=1e-9)  # the jitter changed the samples
    np.testing.assert_allclose(by_header.q, by_log.q, atol=2e-3)


@pytest.mark.parametrize("fmt", ALL)
def test_every_format_reads_the_same_time_window(tmp_path: Path, fmt: str) -> None:
    # the window is handed to the reader (indexed MCAP and bags skip what lies outside)
    log = demo_log()
    path = write_log(tmp_path / "log", log, format=fmt)
    start_s, end_s = 2.0, 7.0
    ds, report = ingest_logs([path], iiwa(), IngestOptions(start=start_s, end=end_s, crop=False, circle=False))
    t0 = int(log.t_ns[0])
    inside = (log.t_ns >= t0 + 2_000_000_000) & (log.t_ns < t0 + 7_000_000_000)
    assert report.demos[0].joint_messages == int(inside.sum())
    w_inside = (log.wrench_t_ns >= t0 + 2_000_000_000) & (log.wrench_t_ns < t0 + 7_000_000_000)
    assert report.demos[0].wrench_messages == int(w_inside.sum())
    d = ds.demos[0]
    assert d.t[0] >= 0.0 and d.t[-1] - d.t[0] <= end_s - start_s


@pytest.mark.parametrize("fmt", ALL)
def test_every_source_answers_mismatch(tmp_path: Path, fmt: str) -> None:
    # part of the LogSource protocol: [] for a log with one record of its counts; a rosbag2
    # folder compares metadata.yaml's counts with the storage's
    from lwcpl_cli.logs.reader import open_log

    path = write_log(tmp_path / "log", demo_log(), format=fmt)
    with open_log(path) as source:
        assert source.mismatch() == []
    if fmt.startswith("rosbag2"):
        meta = path / "metadata.yaml"
        text = meta.read_text()
        n = len(demo_log().t_ns)
        assert f"message_count: {n}" in text
        meta.write_text(text.replace(f"message_count: {n}", f"message_count: {n + 5}", 1))
        with open_log(path) as source:
            assert source.mismatch() == [f"/joint_states: metadata {n + 5}, storage {n}"]
