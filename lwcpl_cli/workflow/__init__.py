"""Pipeline orchestration: the steps shared by the CLI, the one-shot pipeline and the tests
(:mod:`.steps`), the one-shot run (:mod:`.one_shot`) and its report (:mod:`.report`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from lwcpl_cli._lazy import lazy_exports

_EXPORTS = {
    "estimate_dataset": ".steps", "fit_policy": ".steps", "evaluate_policy": ".steps", "FitResult": ".steps", "Evaluation": ".steps",
    "run_pipeline": ".one_shot", "PipelineOptions": ".one_shot", "PipelineResult": ".one_shot",
    "write_report": ".report",
}

__all__ = list(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

if TYPE_CHECKING:
    from lwcpl_cli.workflow.one_shot import PipelineOptions, PipelineResult, run_pipeline
    from lwcpl_cli.workflow.report import write_report
    from lwcpl_cli.workflow.steps import Evaluation, FitResult, estimate_dataset, evaluate_policy, fit_policy
