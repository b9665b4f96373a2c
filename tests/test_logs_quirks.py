"""Quirks of real joint-state logs (see real_logs/README.md), each on a generated file."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
from mcap.writer import IndexType, Writer
from test_logs_helpers import demo_log, iiwa

from lwcpl_cli.ingest.log_ingest import IngestOptions, ingest_logs
from lwcpl_cli.logs import ros
from lwcpl_cli.logs.model import JointLog
from lwcpl_cli.logs.reader import open_log
from lwcpl_cli.logs.writers import write_log

Message = tuple[int, int, list[str], list[float]]  # log ns, stamp ns, names, positions


def _cdr(names: list[str], pos: list[float], stamp: int) -> bytes:
    types = ros.typestore(2).types
    sec, nsec = divmod(stamp, 1_000_000_000)
    header = types["std_msgs/msg/Header"](stamp=types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), frame_id="")
    msg = types[ros.JOINT_STATE](header=header, name=names, position=np.asarray(pos), velocity=np.zeros(0), effort=np.zeros(0))
    return bytes(ros.typestore(2).serialize_cdr(msg, ros.JOINT_STATE))


def write_custom(path: Path, messages: Iterator[Message], *, tail: bytes = b"", summary: bool = True, chunk_size: int = 1 << 20) -> Path:
    """An MCAP with JointState messages as given (names/positions per message)."""
    with open(path, "wb") as fh:
        kw = {} if summary else {"index_types": IndexType.NONE, "repeat_channels": False, "repeat_schemas": False, "use_statistics": False, "use_summary_offsets": False}
        w = Writer(fh, chunk_size=chunk_size, **kw)  # type: ignore[arg-type]
        w.start(profile="ros2", library="test")
        sid = w.register_schema(ros.JOINT_STATE, "ros2msg", ros.msgdef(ros.JOINT_STATE, 2)[0].encode())
        cid = w.register_channel("/joint_states", "cdr", sid)
        for log_ns, stamp, names, pos in messages:
            w.add_message(cid, log_ns, _cdr(names, pos, stamp) + tail, log_ns)
        w.finish()
    return path


def messages_of(log: JointLog, transform: Callable[[int, list[str], list[float]], list[tuple[list[str], list[float]]]] | None = None) -> Iterator[Message]:
    for i, (t, row) in enumerate(zip(log.t_ns.tolist(), log.position.tolist(), strict=True)):
        parts = transform(i, list(log.joint_names), row) if transform else [(list(log.joint_names), row)]
        for names, pos in parts:
            yield t, t, names, pos


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    path = write_log(tmp_path_factory.mktemp("q") / "ref.mcap", demo_log(wrench=False))
    return ingest_logs([path], iiwa())[0].demos[0]


def _same(path: Path, ref, **opts) -> None:  # type: ignore[no-untyped-def]
    d = ingest_logs([path], iiwa(), IngestOptions(**opts))[0].demos[0]
    np.testing.assert_allclose(d.q, ref.q, atol=1e-12)
    np.testing.assert_allclose(d.u, ref.u, atol=1e-9)


def test_trailing_bytes_after_cdr_payload(tmp_path: Path, reference) -> None:  # type: ignore[no-untyped-def]
    _same(write_custom(tmp_path / "tail.mcap", messages_of(demo_log(wrench=False)), tail=b"\x00\x00\x00\x00"), reference)


def test_joint_order_changing_between_messages(tmp_path: Path, reference) -> None:  # type: ignore[no-untyped-def]
    def shuffle(i: int, names: list[str], pos: list[float]) -> list[tuple[list[str], list[float]]]:
        order = np.random.default_rng(i).permutation(len(names))
        return [([names[k] for k in order], [pos[k] for k in order])]

    _same(write_custom(tmp_path / "order.mcap", messages_of(demo_log(wrench=False), shuffle)), reference)


def test_publishers_with_joint_subsets_merge_by_name(tmp_path: Path, reference) -> None:  # type: ignore[no-untyped-def]
    def split(i: int, names: list[str], pos: list[float]) -> list[tuple[list[str], list[float]]]:
        return [(names[:4], pos[:4]), (names[4:] + ["gripper_finger"], pos[4:] + [0.04])]

    path = write_custom(tmp_path / "subsets.mcap", messages_of(demo_log(wrench=False), split))
    _same(path, reference)
    report = ingest_logs([path], iiwa())[1].demos[0]
    assert report.extra_joints == ["gripper_finger"]
    assert report.clean.duplicates == 0


def test_summaryless_mcap_reads_by_streaming_without_loss(tmp_path: Path, reference) -> None:  # type: ignore[no-untyped-def]
    path = write_custom(tmp_path / "nosummary.mcap", messages_of(demo_log(wrench=False)), summary=False)
    with open_log(path) as src:
        assert not src.indexed  # type: ignore[attr-defined]
    _same(path, reference)
    assert ingest_logs([path], iiwa())[1].data_loss == []


@pytest.mark.parametrize(("chunk_size", "salvaged"), [(1 << 20, True), (200_000, False)])
def test_truncated_mcap_keeps_the_messages_before_the_damage(tmp_path: Path, chunk_size: int, salvaged: bool) -> None:
    """Whole chunks before the cut are read; the cut chunk as far as its zstd blocks decode."""
    log = demo_log(wrench=False)
    full = write_custom(tmp_path / "full.mcap", messages_of(log), chunk_size=chunk_size)
    data = full.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.7)])
    ds, report = ingest_logs([cut], iiwa(), IngestOptions(crop=False, circle=False))
    d, r = ds.demos[0], report.demos[0]
    assert 600 < r.joint_messages < 1000  # the whole chunks plus part of the cut one
    assert r.data_loss is not None and "truncated" in r.data_loss
    assert ("recovered from the incomplete chunk" in r.data_loss) == salvaged
    ref = ingest_logs([full], iiwa(), IngestOptions(crop=False, circle=False))[0].demos[0]
    k = d.q.shape[0] - 10  # the smoothing window near the cut sees different data
    np.testing.assert_allclose(d.q[:k], ref.q[:k], atol=1e-12)


def test_duplicates_and_non_finite_are_dropped_and_counted(tmp_path: Path, reference) -> None:  # type: ignore[no-untyped-def]
    log = demo_log(wrench=False)

    def dirty(i: int, names: list[str], pos: list[float]) -> list[tuple[list[str], list[float]]]:
        if i % 100 == 7:
            return [(names, pos), (names, pos)]  # duplicated message
        if i % 100 == 50:
            return [(names, [np.nan] + pos[1:])]
        return [(names, pos)]

    path = write_custom(tmp_path / "dirty.mcap", messages_of(log, dirty))
    r = ingest_logs([path], iiwa())[1].demos[0]
    assert r.clean.duplicates == 10
    assert r.clean.non_finite == 10


def test_several_topics_sharing_one_log_time(tmp_path: Path) -> None:
    log = demo_log()
    log.wrench_t_ns = log.t_ns.copy()  # one tick, one log time for both topics
    ds, report = ingest_logs([write_log(tmp_path / "tick.mcap", log)], iiwa())
    assert report.demos[0].wrench_messages == 1000
    assert ds.demos[0].wrench is not None and ds.demos[0].wrench.shape == (800, 6)
