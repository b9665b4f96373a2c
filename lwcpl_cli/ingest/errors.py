"""Errors of ingest numerics (exit 6: the data cannot support the result; TooSparse and JointConflict: exit 2)."""

from __future__ import annotations

from lwcpl_cli.errors import EstimationError, LogError


class NotCircular(EstimationError):
    """A demonstration's tool path is not a circle (the message says why)."""


class NoContact(EstimationError):
    """No in-contact moving part was found to crop to."""


class RobotAtRest(EstimationError):
    """The joints do not move beyond encoder noise: no action to learn a constraint from."""


class TooSparse(LogError):
    """The joint states arrive too rarely to smooth, differentiate and crop (exit 2)."""


class JointConflict(LogError):
    """A joint is on two ``--joint-topic`` topics and their values disagree (exit 2: choose one)."""
