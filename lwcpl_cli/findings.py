"""Diagnostics as codes with messages.

A :class:`Finding` is a ``str`` (its message: it prints, joins, compares and serialises as
before) that also carries a stable ``code``. Logic and tests look at codes, never at how a
message begins, so rewording a message changes nothing but the text.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

# the constraint estimate's diagnostics (lwcpl_cli.constraints, constraint_models)
NO_CLEAR_GAP = "no-clear-gap"  # no clear gap in the singular values of H
TASK_RANK = "task-rank"  # a weak gap: the regressors' task dimension is used as s
OVER_PARAMETRISED = "over-parametrised"  # more near-zero singular values than constraints
UNDER_PARAMETRISED = "under-parametrised"  # fewer near-zero singular values than constraints
WEAK_ROW = "weak-row"  # a constraint row hardly involves the actions
HALVES_DISAGREE = "halves-disagree"  # two interleaved halves give different Ñ
HALVES_AGREE = "halves-agree"  # a weak gap, but the halves agree on Ñ (a note)
NOT_FLAT = "not-flat"  # the data do not follow the flat-surface model
AMBIGUOUS = "ambiguous"  # another normal explains the data nearly as well
SURFACE_HALVES_DISAGREE = "surface-halves-disagree"  # the surface model's halves disagree
SURFACE_MODEL = "surface-model"  # the surface model's fit (a note)
NO_CONSTRAINT = "no-constraint"  # rank 0: free motion
# fit-policy's choice of training demonstrations (lwcpl_cli.workflow.steps, consistency)
UNDETERMINED = "undetermined"  # left out: the checks say the data do not determine Ñ
INCONSISTENT = "inconsistent"  # left out: Ñ disagrees with the policy the others teach
CONSISTENT = "consistent"  # flagged by the checks, learned from: Ñ agrees with the others


class Finding(str):
    """A diagnostic message (the ``str`` itself) with a stable ``code``."""

    code: str

    def __new__(cls, code: str, message: str) -> Finding:
        self = super().__new__(cls, message)
        self.code = code
        return self

    @property
    def message(self) -> str:
        return str.__str__(self)

    def __repr__(self) -> str:
        return f"Finding({self.code!r}, {self.message!r})"

    def __reduce__(self) -> tuple[Any, ...]:  # pickled by the benchmark's worker processes
        return (Finding, (self.code, self.message))


def codes(findings: Iterable[str]) -> list[str]:
    """The codes of ``findings`` ("" for a plain string, e.g. one read back from an artifact)."""
    return [getattr(f, "code", "") for f in findings]


def has(findings: Iterable[str], *wanted: str) -> bool:
    """Whether any of ``findings`` has one of the codes ``wanted``."""
    return any(c in wanted for c in codes(findings))
