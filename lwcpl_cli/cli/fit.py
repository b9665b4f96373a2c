"""`lwcpl fit-policy` (not built yet)."""

from __future__ import annotations

from lwcpl_cli.cli.common import not_built


def fit_policy() -> None:
    """Not built yet."""
    raise not_built("fit-policy")
