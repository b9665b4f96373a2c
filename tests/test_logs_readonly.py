"""Reading a log never writes: `info` and `ingest` on every format from a read-only folder,
and on the shared real logs, leave every file as it was; a FIFO or device is refused at once.

The tests may run as root, where ``chmod a-w`` stops nothing: the real check is that the
folder's listing and every file's sha256 are unchanged afterwards.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import sqlite3
import stat
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest
from test_logs_helpers import REAL_LOGS, demo_log
from typer.testing import CliRunner

from lwcpl_cli.cli.app import app
from lwcpl_cli.logs.bag_source import Db3Source, sqlite_uri
from lwcpl_cli.logs.reader import open_log
from lwcpl_cli.logs.writers import write_log

runner = CliRunner()
FORMATS = {"demo.mcap": "mcap-ros2", "demo.bag": "bag", "db3_bag": "rosbag2-db3", "mcap_bag": "rosbag2-mcap"}


def snapshot(root: Path) -> dict[str, tuple[str, int]]:
    """{relative path: (sha256 or 'dir', mode)} of everything under ``root``, ``root`` included."""
    out: dict[str, tuple[str, int]] = {".": ("dir", root.stat().st_mode)}
    for p in sorted(root.rglob("*")):
        rel = str(p.relative_to(root))
        out[rel] = ("dir", p.stat().st_mode) if p.is_dir() else (hashlib.sha256(p.read_bytes()).hexdigest(), p.stat().st_mode)
    return out


def _chmod_tree(root: Path, writable: bool) -> None:
    for p in [root, *root.rglob("*")]:
        mode = p.stat().st_mode
        os.chmod(p, mode | stat.S_IWUSR if writable else mode & ~(stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH))


def _to_wal(db3: Path) -> None:
    """Put a rosbags-written storage file in WAL mode, as rosbag2's recorder writes them."""
    con = sqlite3.connect(db3)
    assert con.execute("PRAGMA journal_mode=WAL").fetchone()[0] == "wal"
    con.close()
    assert sorted(p.name for p in db3.parent.iterdir()) == sorted(["metadata.yaml", db3.name])


@pytest.fixture(scope="module")
def readonly_logs(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    root = tmp_path_factory.mktemp("ro") / "logs"
    root.mkdir()
    log = demo_log()
    for name, fmt in FORMATS.items():
        write_log(root / name, log, format=fmt)
    _to_wal(root / "db3_bag" / "db3_bag.db3")
    _chmod_tree(root, writable=False)
    yield root
    _chmod_tree(root, writable=True)


@pytest.mark.parametrize("name", list(FORMATS))
def test_info_and_ingest_leave_a_readonly_folder_unchanged(tmp_path: Path, readonly_logs: Path, name: str) -> None:
    before = snapshot(readonly_logs)
    log = readonly_logs / name
    r = runner.invoke(app, ["info", str(log), "--json"])
    assert r.exit_code == 0, r.output
    assert '"/joint_states"' in r.stdout
    r = runner.invoke(app, ["ingest", str(log), "-o", str(tmp_path / "ds.h5")])
    assert r.exit_code == 0, r.output
    assert snapshot(readonly_logs) == before
    if name == "db3_bag":  # a WAL-mode database: plain mode=ro would have made -shm and -wal here
        assert sorted(p.name for p in log.iterdir()) == ["db3_bag.db3", "metadata.yaml"]


def test_the_sqlite_uri_is_read_only_and_immutable(tmp_path: Path) -> None:
    db = tmp_path / "odd name?#%.db3"
    sqlite3.connect(db).close()
    uri = sqlite_uri(db)
    assert uri.endswith("?mode=ro&immutable=1") and "%3F" in uri and "%23" in uri
    con = sqlite3.connect(uri, uri=True)
    with pytest.raises(sqlite3.OperationalError, match="readonly"):
        con.execute("CREATE TABLE t (x)")
    con.close()


def _wal_bag(folder: Path) -> tuple[Path, sqlite3.Connection, int]:
    """A db3 being recorded: committed rows only in its WAL, the recorder's connection open."""
    bag = write_log(folder / "live", demo_log(wrench=False), format="rosbag2-db3")
    db = bag / "live.db3"
    _to_wal(db)
    con = sqlite3.connect(db)
    con.execute("PRAGMA wal_autocheckpoint=0")
    con.execute("INSERT INTO messages (topic_id, timestamp, data) SELECT topic_id, timestamp + 100000000000, data FROM messages")
    con.commit()
    n = con.execute("SELECT COUNT(*) FROM messages").fetchone()[0]
    assert (db.with_name("live.db3-wal")).stat().st_size > 0
    return db, con, n


def _count(db: Path) -> int:
    src = Db3Source(db)
    try:
        return sum(1 for _ in src.iter_messages(decode=False))
    finally:
        src.close()


def test_a_db3_being_recorded_is_read_with_its_wal(tmp_path: Path) -> None:
    db, con, n = _wal_bag(tmp_path)
    try:
        assert "immutable" not in sqlite_uri(db)
        listing = sorted(p.name for p in db.parent.iterdir())
        assert _count(db) == n == 2000  # the rows only the WAL holds are read
        assert sorted(p.name for p in db.parent.iterdir()) == listing
    finally:
        con.close()


def test_a_db3_left_with_a_wal_but_no_shm_is_read_from_a_private_copy(tmp_path: Path) -> None:
    (tmp_path / "rec").mkdir()
    db, con, n = _wal_bag(tmp_path / "rec")
    crashed = tmp_path / "crashed"
    crashed.mkdir()
    for suffix in ("", "-wal"):  # what a killed recorder leaves (its -shm gone, e.g. copied without it)
        shutil.copyfile(f"{db}{suffix}", crashed / f"live.db3{suffix}")
    con.close()
    before = snapshot(crashed)
    assert _count(crashed / "live.db3") == n == 2000
    assert snapshot(crashed) == before


@pytest.mark.skipif(not REAL_LOGS.is_dir(), reason="../shared/real_logs not present")
def test_info_and_ingest_leave_the_real_logs_unchanged(tmp_path: Path) -> None:
    logs = sorted(REAL_LOGS.glob("rosbag2_tests/*")) + sorted(REAL_LOGS.glob("rosbagjs/*.bag"))
    assert logs
    before = snapshot(REAL_LOGS)
    for log in logs:
        r = runner.invoke(app, ["info", str(log)])
        assert r.exit_code == 0, (log, r.output)
        r = runner.invoke(app, ["ingest", str(log), "-o", str(tmp_path / "ds.h5")])
        assert r.exit_code == 2 and ("no sensor_msgs/JointState" in r.stderr or "holds no messages" in r.stderr), (log, r.output)
    assert snapshot(REAL_LOGS) == before


def _lwcpl(*args: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "lwcpl_cli", *args], capture_output=True, text=True, timeout=timeout)


@pytest.fixture()
def fifo(tmp_path: Path) -> Path:
    p = tmp_path / "log.mcap"
    os.mkfifo(p)
    return p


@pytest.mark.parametrize("command", ["info", "ingest"])
def test_a_fifo_is_refused_at_once(tmp_path: Path, fifo: Path, command: str) -> None:
    args = [command, str(fifo)] + (["-o", str(tmp_path / "ds.h5")] if command == "ingest" else [])
    r = runner.invoke(app, args)  # in process: opening the FIFO would block this test forever
    assert r.exit_code == 2, r.output
    lines = r.stderr.strip().splitlines()
    assert lines == [f"lwcpl: error: not a log: {fifo} is a FIFO (named pipe); a log must be a regular file "
                     "(MCAP, ROS 1 .bag, .db3) or a ROS 2 bag directory"]
    assert not (tmp_path / "ds.h5").exists()


def test_a_fifo_with_a_writer_is_refused_too(tmp_path: Path, fifo: Path) -> None:
    good = write_log(tmp_path / "good.mcap", demo_log())

    def feed() -> None:
        try:
            with open(fifo, "wb") as fh:  # blocks until a reader opens the FIFO
                fh.write(good.read_bytes())
        except OSError:
            pass

    writer = threading.Thread(target=feed, daemon=True)
    writer.start()
    r = _lwcpl("info", str(fifo))
    assert r.returncode == 2 and "is a FIFO (named pipe)" in r.stderr, r.stderr
    with open(fifo, "rb"):  # let the writer finish
        pass
    writer.join(5)


def test_a_fifo_as_the_storage_of_a_ros2_bag_is_refused(tmp_path: Path) -> None:
    bag = write_log(tmp_path / "bag", demo_log(), format="rosbag2-mcap")
    (bag / "bag.mcap").unlink()
    os.mkfifo(bag / "bag.mcap")
    r = runner.invoke(app, ["info", str(bag)])
    assert r.exit_code == 2 and "is a FIFO (named pipe)" in r.stderr, r.output


def test_a_character_device_is_refused() -> None:
    with pytest.raises(Exception, match="is a character device"):
        with open_log("/dev/null"):
            pass
