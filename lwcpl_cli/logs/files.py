"""What every log backend checks before it opens a path."""

from __future__ import annotations

import stat
from pathlib import Path

from lwcpl_cli.logs.errors import NotALog

_KINDS = {stat.S_IFIFO: "a FIFO (named pipe)", stat.S_IFCHR: "a character device", stat.S_IFBLK: "a block device", stat.S_IFSOCK: "a socket"}


def require_regular_file(path: Path) -> None:
    """Refuse a FIFO, device or socket at once (opening one would block or never end); NotALog."""
    mode = path.stat().st_mode
    if not stat.S_ISREG(mode):
        what = _KINDS.get(stat.S_IFMT(mode), "not a regular file")
        raise NotALog(
            f"not a log: {path} is {what}; a log must be a regular file (MCAP, ROS 1 .bag, .db3) or a ROS 2 bag directory",
            path=str(path),
        )
