"""Errors of ingest numerics (exit 6: the data cannot support the result)."""

from __future__ import annotations

from lwcpl_cli.errors import EstimationError


class NotCircular(EstimationError):
    """A demonstration's tool path is not a circle (the message says why)."""


class NoContact(EstimationError):
    """No in-contact moving part was found to crop to."""
