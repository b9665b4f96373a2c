"""Writers: every format written, refusal to overwrite, nothing left behind on failure."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from lwcpl_cli.errors import OutputExists, UsageError
from lwcpl_cli.logs.model import JointLog
from lwcpl_cli.logs.writers import FORMATS, write_log

NAMES = tuple(f"lbr_iiwa_joint_{i}" for i in range(1, 8))


def small_log(k: int = 50, wrench: bool = True) -> JointLog:
    rng = np.random.default_rng(0)
    t = 1_700_000_000_000_000_000 + np.arange(k, dtype=np.int64) * 10_000_000
    q = rng.normal(size=(k, 7))
    return JointLog(
        NAMES, t, q, velocity=2 * q, header_ns=t - 5_000_000,
        wrench_t_ns=t + 1 if wrench else None, wrench=rng.normal(size=(k, 6)) if wrench else None,
    )


def test_mcap_ros2_decodes_with_mcap_ros2(tmp_path: Path) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    log = small_log()
    p = write_log(tmp_path / "a.mcap", log)
    with open(p, "rb") as fh:
        msgs = list(make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages(topics=["/joint_states"]))
    assert len(msgs) == 50
    _, _, m, d = msgs[3]
    assert m.log_time == log.t_ns[3]
    assert d.header.stamp.sec * 10**9 + d.header.stamp.nanosec == log.header_ns[3]
    assert list(d.name) == list(NAMES)
    np.testing.assert_array_equal(d.position, log.position[3])
    np.testing.assert_array_equal(d.velocity, log.velocity[3])


@pytest.mark.parametrize("fmt", sorted(FORMATS))
def test_every_format_writes(tmp_path: Path, fmt: str) -> None:
    p = write_log(tmp_path / "log", small_log(), format=fmt)
    assert p.exists()
    assert [x.name for x in tmp_path.iterdir()] == ["log"]


@pytest.mark.parametrize("fmt", ["mcap-ros2", "rosbag2-db3"])
def test_refuses_to_overwrite_without_force(tmp_path: Path, fmt: str) -> None:
    p = write_log(tmp_path / "log", small_log(), format=fmt)
    with pytest.raises(OutputExists, match="pass --force"):
        write_log(p, small_log(), format=fmt)
    write_log(p, small_log(10), format=fmt, force=True)
    assert sorted(x.name for x in tmp_path.iterdir()) == ["log"]


def test_bad_format_and_compression(tmp_path: Path) -> None:
    with pytest.raises(UsageError, match="unknown log format"):
        write_log(tmp_path / "x", small_log(), format="csv")
    with pytest.raises(UsageError, match="unknown MCAP compression"):
        write_log(tmp_path / "x", small_log(), compression="gzip")
    assert list(tmp_path.iterdir()) == []


def test_wrench_without_its_own_times_uses_the_joint_times(tmp_path: Path) -> None:
    from lwcpl_cli.logs.joint_log import read_joint_log

    log = small_log()
    log.wrench_t_ns = None
    back = read_joint_log(write_log(tmp_path / "w.mcap", log, format="mcap-json"))
    np.testing.assert_array_equal(back.wrench_t_ns, log.t_ns)


def test_inconsistent_log_is_refused(tmp_path: Path) -> None:
    log = small_log()
    log.position = log.position[:, :6]
    with pytest.raises(UsageError, match=r"shape \(50, 6\), expected \(50, 7\)"):
        write_log(tmp_path / "x", log)
    assert list(tmp_path.iterdir()) == []
