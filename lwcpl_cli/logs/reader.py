"""``open_log``: one entry point that picks the backend from the file's first bytes.

===================================== ==========================================
input                                  backend
===================================== ==========================================
file starting with the MCAP magic      :class:`~lwcpl_cli.logs.mcap_source.McapSource`
file starting with ``#ROSBAG V2.0``    :class:`~lwcpl_cli.logs.bag_source.Ros1BagSource`
SQLite file (rosbag2 ``.db3``)         :class:`~lwcpl_cli.logs.bag_source.Db3Source`
directory with ``metadata.yaml``       :class:`~lwcpl_cli.logs.bag_source.Rosbag2Dir`
===================================== ==========================================

Every source has ``container``, ``path``, ``channels()``, ``iter_messages(topics, start_ns,
end_ns, decode)``, ``loss`` (a DataLoss after a damaged read), ``mismatch()`` and
``close()``; ``open_log`` is also a context manager.

Every backend opens its files for reading only (MCAP and ROS 1 bags ``rb``; rosbag2
sqlite3 through an immutable read-only URI, :func:`~lwcpl_cli.logs.bag_source.sqlite_uri`),
and a FIFO, device or socket is refused (NotALog, exit 2) before anything opens it: opening
a FIFO would block until a writer comes, and a log is read more than once.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Generator, Iterator, Sequence
from pathlib import Path
from typing import Protocol

from lwcpl_cli.logs.bag_source import Db3Source, Ros1BagSource, Rosbag2Dir
from lwcpl_cli.logs.errors import LogNotFound, NotALog
from lwcpl_cli.logs.files import require_regular_file
from lwcpl_cli.logs.mcap_source import MAGIC, McapSource
from lwcpl_cli.logs.model import ChannelInfo, DataLoss, RawMessage

ROS1_MAGIC = b"#ROSBAG V2.0\n"
SQLITE_MAGIC = b"SQLite format 3\x00"


class LogSource(Protocol):
    container: str
    path: Path

    @property
    def loss(self) -> DataLoss | None: ...

    def channels(self) -> list[ChannelInfo]: ...

    def iter_messages(
        self, topics: Sequence[str] | None = None, start_ns: int | None = None, end_ns: int | None = None, decode: bool = True
    ) -> Generator[RawMessage, None, None]: ...

    def mismatch(self) -> list[str]:
        """Topics whose counts disagree between two records of the log ('topic: a vs b');
        only a rosbag2 folder has two (metadata.yaml and the storage), the others say []."""
        ...

    def close(self) -> None: ...


def backend_for(path: Path) -> type:
    """The source class for ``path``; raises LogNotFound / NotALog."""
    if not path.exists():
        raise LogNotFound(f"no such log: {path}", path=str(path))
    if path.is_dir():
        if (path / "metadata.yaml").is_file():
            return Rosbag2Dir
        raise NotALog(f"{path} is a directory without metadata.yaml; expected a ROS 2 bag directory or a log file", path=str(path))
    require_regular_file(path)
    with open(path, "rb") as fh:
        head = fh.read(16)
    if head.startswith(MAGIC):
        return McapSource
    if head.startswith(ROS1_MAGIC):
        return Ros1BagSource
    if head.startswith(SQLITE_MAGIC):
        return Db3Source
    what = "an empty file" if not head else f"a file starting with {head[:8]!r}"
    if MAGIC.startswith(head) and head:
        what = "an MCAP file cut off inside its magic"
    raise NotALog(f"not a log: {path} is {what}; expected MCAP, a ROS 1 .bag, or a ROS 2 bag (directory or .db3)", path=str(path))


@contextlib.contextmanager
def open_log(path: str | os.PathLike[str]) -> Iterator[LogSource]:
    """Open a log of any supported container; a context manager that closes it on exit.

    Parameters
    ----------
    path : str or PathLike
        An MCAP file, a ROS 1 bag, or a ROS 2 bag (its folder or its ``.db3``/``.mcap``).

    Yields
    ------
    LogSource
        The channels, summary and messages of the log (``iter_messages`` yields
        (channel id, topic, type, log time ns, payload) in file order).

    Raises
    ------
    LogNotFound, NotALog
        A missing path, or a file that is no supported log (exit 2).
    """
    p = Path(path)
    source: LogSource = backend_for(p)(p)
    try:
        yield source
    finally:
        source.close()
