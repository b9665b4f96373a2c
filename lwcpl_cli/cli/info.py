"""`lwcpl info` (not built yet)."""

from __future__ import annotations

from lwcpl_cli.cli.common import not_built


def info() -> None:
    """Not built yet."""
    raise not_built("info")
