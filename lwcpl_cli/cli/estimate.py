"""`lwcpl estimate-constraints` (not built yet)."""

from __future__ import annotations

from lwcpl_cli.cli.common import not_built


def estimate_constraints() -> None:
    """Not built yet."""
    raise not_built("estimate-constraints")
