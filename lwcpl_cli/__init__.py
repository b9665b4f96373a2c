"""lwcpl: locally weighted constrained projection learning for surface tasks.

The public surface, each name importable from here (``from lwcpl_cli import fit_policy``)::

    robot = load_robot("iiwa")
    ds, report = ingest_logs(["wipe_01.mcap", ...], robot)          # logs → demonstrations
    cs = estimate_dataset(ds, robot=robot)                           # Ñ, ns_u, ts_u per demo
    fit = fit_policy(cs, exclude=["wipe_12"], robot=robot)          # π̃ (LocallyWeightedPolicy)
    ev = evaluate_policy(fit.policy, cs)                             # nCPE, nCCE (nUPE with truth)
    result = replay(fit.policy, robot, ReplayOptions(surface="cylinder"))  # closed loop, PyBullet

Names load on first use (PEP 562), so ``import lwcpl_cli`` costs what the version look-up
costs; the subpackages (:mod:`.logs`, :mod:`.ingest`, :mod:`.artifacts`, :mod:`.sim`,
:mod:`.workflow`) export their own names the same way.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version
from typing import TYPE_CHECKING

from lwcpl_cli._lazy import lazy_exports

try:
    __version__ = version("lwcpl")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

_EXPORTS = {
    # robots and kinematics
    "Robot": ".robots", "load_robot": ".robots", "known_robots": ".robots",
    "ToolStates": ".kinematics", "tool_states": ".kinematics",
    # the estimator and the policy (the paper's two halves)
    "ConstraintEstimate": ".constraints", "estimate_constraint": ".constraints",  # the closed form
    "estimate": ".constraint_models",  # auto: the closed form or eq. 25's surface model, the better of the two
    "LocallyWeightedPolicy": ".locally_weighted", "ReceptiveFields": ".locally_weighted",
    "WipingContext": ".locally_weighted",
    # Table II metrics
    "nupe": ".metrics", "ncpe": ".metrics", "ncce": ".metrics", "truth_metrics": ".metrics",
    "observed_metrics": ".metrics",
    # the steps of the method, as the commands run them
    "ingest_logs": ".ingest.log_ingest", "IngestOptions": ".ingest.log_ingest",
    "estimate_dataset": ".workflow.steps", "fit_policy": ".workflow.steps", "evaluate_policy": ".workflow.steps",
    "FitResult": ".workflow.steps", "Evaluation": ".workflow.steps",
    "run_pipeline": ".workflow.one_shot", "PipelineOptions": ".workflow.one_shot",
    "simulate": ".sim.run", "SimulationResult": ".sim.run",
    "replay": ".sim.replay", "ReplayOptions": ".sim.replay",
    "open_log": ".logs.reader",
    # the domain types
    "Circle": ".demos", "Demo": ".demos", "Dataset": ".demos", "Truth": ".demos", "DemoTruth": ".demos",
    "Finding": ".findings",
    # artifacts
    "read_dataset": ".artifacts.dataset", "write_dataset": ".artifacts.dataset",
    "ConstraintSet": ".artifacts.constraints", "DemoConstraint": ".artifacts.constraints",
    "read_constraints": ".artifacts.constraints", "write_constraints": ".artifacts.constraints",
    "read_policy": ".artifacts.policy", "write_policy": ".artifacts.policy",
    "read_truth": ".artifacts.truth", "derive_truth": ".synth.truth",
    # errors (each carries its exit code)
    "LwcplError": ".errors", "UsageError": ".errors", "ArtifactError": ".errors", "EstimationError": ".errors",
    "LogError": ".errors", "NotFittedError": ".errors", "SimulationError": ".errors",
}

__all__ = ["__version__", *_EXPORTS]
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

if TYPE_CHECKING:  # what the names are, for type checkers and IDEs
    from lwcpl_cli.artifacts.constraints import ConstraintSet, DemoConstraint, read_constraints, write_constraints
    from lwcpl_cli.artifacts.dataset import read_dataset, write_dataset
    from lwcpl_cli.artifacts.policy import read_policy, write_policy
    from lwcpl_cli.artifacts.truth import read_truth
    from lwcpl_cli.constraint_models import estimate
    from lwcpl_cli.constraints import ConstraintEstimate, estimate_constraint
    from lwcpl_cli.demos import Circle, Dataset, Demo, DemoTruth, Truth
    from lwcpl_cli.findings import Finding
    from lwcpl_cli.errors import (
        ArtifactError,
        EstimationError,
        LogError,
        LwcplError,
        NotFittedError,
        SimulationError,
        UsageError,
    )
    from lwcpl_cli.ingest.log_ingest import IngestOptions, ingest_logs
    from lwcpl_cli.kinematics import ToolStates, tool_states
    from lwcpl_cli.locally_weighted import LocallyWeightedPolicy, ReceptiveFields, WipingContext
    from lwcpl_cli.logs.reader import open_log
    from lwcpl_cli.metrics import ncce, ncpe, nupe, observed_metrics, truth_metrics
    from lwcpl_cli.robots import Robot, known_robots, load_robot
    from lwcpl_cli.sim.replay import ReplayOptions, replay
    from lwcpl_cli.sim.run import SimulationResult, simulate
    from lwcpl_cli.workflow.one_shot import PipelineOptions, run_pipeline
    from lwcpl_cli.synth.truth import derive_truth
    from lwcpl_cli.workflow.steps import Evaluation, FitResult, estimate_dataset, evaluate_policy, fit_policy
