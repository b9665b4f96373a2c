"""The pipeline steps between artifacts: estimate constraints, fit a policy, evaluate it.

Each step takes and returns in-memory artifacts (Dataset, ConstraintSet, policy) so that the
CLI, the one-shot pipeline and the tests share one implementation.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from lwcpl_cli.artifacts.constraints import ConstraintSet, DemoConstraint, read_constraints
from lwcpl_cli.artifacts.dataset import read_dataset
from lwcpl_cli.artifacts.hdf5 import artifact_kind
from lwcpl_cli import findings as fd
from lwcpl_cli.consistency import CHECK_SETTINGS, FACTOR, FLOOR, Consensus, choose, demonstration_alternatives, projected_residual
from lwcpl_cli.constraint_models import check_model, estimate
from lwcpl_cli.constraints import null_space_projectors, task_matrix, task_vector
from lwcpl_cli.demos import Circle, Dataset, Demo, describe_loss
from lwcpl_cli.distributed import Runner, TaskError, outcome, run_tasks
from lwcpl_cli.errors import ArtifactError, EstimationError, LwcplError, UsageError
from lwcpl_cli.findings import Finding
from lwcpl_cli.geometry import perpendicular_axes
from lwcpl_cli.ingest.log_ingest import IngestOptions, collect_ingested, ingest_items, ingest_logs, ingest_task
from lwcpl_cli.ingest.report import DemoReport, Failure, IngestReport
from lwcpl_cli.kinematics import ToolStates, tool_states
from lwcpl_cli.locally_weighted import FAR_WEIGHT, LocallyWeightedPolicy, WipingContext
from lwcpl_cli.metrics import observed_metrics, truth_metrics
from lwcpl_cli.regressors import CIRCLE_FREE, constraint_regressors, per_sample_circles
from lwcpl_cli.robots import Robot, robot_from_description
from lwcpl_cli.surface_model import angle_deg, normal_from_w_a

if TYPE_CHECKING:
    from lwcpl_cli.artifacts.truth import Truth

Array = NDArray[np.float64]
Progress = Callable[[str], None]


def estimate_dataset(
    ds: Dataset,
    *,
    rank: int | None = None,
    phi_b: str = "flat",
    method: str = "svd",
    trim: float = 0.05,
    model: str = "auto",
    robot: Robot | None = None,
    progress: Progress | None = None,
    failures: list[Failure] | None = None,
    runner: Runner | None = None,
    keep_states: bool = True,
) -> ConstraintSet:
    """Estimate the constraint of every demonstration of ``ds`` (one constraint each).

    Parameters
    ----------
    ds : Dataset
        The demonstrations, each with q and u of shape (K_d, n).
    rank, phi_b, method, trim
        As for :func:`lwcpl_cli.constraints.estimate_constraint`.
    model : {"auto", "closed-form", "surface"}
        The closed form, eq. 25's surface model, or the better of the two by their checks
        (:mod:`lwcpl_cli.constraint_models`).
    robot : Robot, optional
        The robot of ``ds``; None loads the one it records.
    progress : callable, optional
        Called with each demonstration's name before it is estimated.
    failures : list of Failure, optional
        With a list (``--keep-going``), a demonstration whose estimate fails is recorded there
        and left out; when every one fails, the first error is raised. Without, it raises.
    runner : Runner, optional
        Where the estimates run, one task per demonstration (:mod:`lwcpl_cli.distributed`;
        default: here, in order).
    keep_states : bool
        Whether each DemoConstraint carries the tool states its estimate computed (for a fit
        that follows). They are never written; without them a fit recomputes them. False
        when only the artifact is wanted: on a runner a third of each result is not sent.

    Returns
    -------
    ConstraintSet
        One :class:`DemoConstraint` per demonstration (that did not fail), in ``ds``'s order, with its estimate
        (Ñ (K_d, n, n), ns_u and ts_u (K_d, n), ...).
    """
    check_model(model)
    robot = robot or robot_from_description(ds.robot, where="dataset")
    task = partial(_estimate_demo, robot=robot, params={"model": model, "rank": rank, "phi_b": phi_b, "method": method, "trim": trim},
                   progress=progress if runner is None else None, keep_states=keep_states)
    outcomes = run_tasks(task, ds.demos, runner, label="estimate", stop_on_error=failures is None, batch=True)
    return collect_estimates(ds, outcomes, failures, phi_b=phi_b, method=method, model=model)


def ingest_and_estimate(
    paths: Sequence[str | Path],
    robot: Robot,
    options: IngestOptions | None = None,
    *,
    rank: int | None = None,
    phi_b: str = "flat",
    method: str = "svd",
    trim: float = 0.05,
    model: str = "auto",
    failures: list[Failure] | None = None,
    runner: Runner | None = None,
    keep_states: bool = True,
) -> tuple[Dataset, IngestReport, ConstraintSet]:
    """:func:`lwcpl_cli.ingest.log_ingest.ingest_logs`, then :func:`estimate_dataset` of its
    dataset: the same dataset, report and constraints, bit for bit.

    With a ``runner``, one task per log reads it and estimates its demonstrations where they
    were read: a demonstration travels once (back to the client, for the dataset) instead of
    three times, and the scheduler handles one task per log instead of two. A log that fails
    to ingest is handled as by ``ingest_logs`` (``options.keep_going``); a demonstration
    whose estimate fails as by ``estimate_dataset`` (``failures``).

    Parameters
    ----------
    paths : sequence of str or Path
        The logs, as for ``ingest_logs``.
    robot : Robot
        The robot whose joint states the logs hold.
    options : IngestOptions, optional
        As for ``ingest_logs`` (None: the defaults).
    rank, phi_b, method, trim, model
        As for :func:`estimate_dataset`.
    failures : list of Failure, optional
        With a list (``--keep-going``), a demonstration whose estimate fails is recorded there.
    runner : Runner, optional
        Where the logs are read and estimated, one task each (default: here, in order).
    keep_states : bool
        As for :func:`estimate_dataset`.

    Returns
    -------
    dataset : Dataset
        One Demo per log (or segment), as ``ingest_logs`` returns it.
    report : IngestReport
        Per log: what was dropped, cropped, lost or fitted, and the failures.
    constraints : ConstraintSet
        One DemoConstraint per demonstration that did not fail, in the dataset's order.
    """
    params = {"model": model, "rank": rank, "phi_b": phi_b, "method": method, "trim": trim}
    opts = (options or IngestOptions()).check()
    if runner is None:
        ds, report = ingest_logs(paths, robot, opts)
        return ds, report, estimate_dataset(ds, rank=rank, phi_b=phi_b, method=method, trim=trim, model=model, robot=robot,
                                            failures=failures, keep_states=keep_states)
    ds, report, outcomes = read_and_estimate(paths, robot, opts, params, runner, keep_states=keep_states)
    return ds, report, collect_estimates(ds, outcomes, failures, phi_b=phi_b, method=method, model=model)


def read_and_estimate(paths: Sequence[str | Path], robot: Robot, options: IngestOptions, params: dict[str, Any],
                      runner: Runner | None, *, keep_states: bool = True) -> tuple[Dataset, IngestReport, list[Any]]:
    """The dataset and report of ``ingest_logs`` and each demonstration's estimate outcome (a
    DemoConstraint or a TaskError), one task per log (:func:`ingest_and_estimate`); ``params``
    as :func:`estimate_dataset`'s keywords (model, rank, phi_b, method, trim), ``keep_states``
    as its keyword."""
    check_model(params["model"])
    opts = options.check()
    items = ingest_items(paths)
    estimate = partial(_estimate_demo, robot=robot, params=params, progress=None, keep_states=keep_states)
    task = partial(_ingest_estimate_log, ingest=ingest_task(robot, opts), estimate=estimate)
    outcomes = run_tasks(task, items, runner, label="ingest+estimate", stop_on_error=not opts.keep_going, batch=True)
    read = [got if isinstance(got, TaskError) else [(d, r) for d, r, _ in got] for got in outcomes]
    ds, report = collect_ingested(items, read, robot)
    return ds, report, [e for got in outcomes if not isinstance(got, TaskError) for _, _, e in got]


def _ingest_estimate_log(item: tuple[str | Path, str], ingest: Callable[[Any], list[tuple[Demo, DemoReport]]],
                         estimate: Callable[[Demo], DemoConstraint]) -> list[tuple[Demo, DemoReport, Any]]:
    """One log's demonstrations, their reports and their estimates (each a DemoConstraint or a TaskError)."""
    return [(d, r, outcome(estimate, d)) for d, r in ingest(item)]


def collect_estimates(ds: Dataset, outcomes: Sequence[Any], failures: list[Failure] | None, *, phi_b: str, method: str,
                      model: str) -> ConstraintSet:
    """The ConstraintSet of :func:`estimate_dataset` from each demonstration's outcome (a
    DemoConstraint or a TaskError, recorded in ``failures``), in ``ds``'s order; without a
    ``failures`` list the first TaskError, in that order, is raised."""
    if failures is None:
        for got in outcomes:
            if isinstance(got, TaskError):
                raise got.error
    out, first = [], None
    for d, got in zip(ds.demos, outcomes, strict=True):
        if isinstance(got, TaskError):
            assert failures is not None  # without a list the first failure was raised
            failures.append(Failure(d.name, got.error.message, got.error.exit_code, got.error.params))
            first = first or got.error
            continue
        out.append(got)
    if not out and first is not None:
        if failures and len(failures) > 1:
            raise first.reworded(f"{first.message} (and {len(failures) - 1} other demonstrations failed: nothing to write)") from first
        raise first
    return ConstraintSet(out, robot=ds.robot, phi_b=phi_b, svd_method=method, model=model)


def _estimate_demo(d: Demo, robot: Robot, params: dict[str, Any], progress: Progress | None,
                   keep_states: bool = True) -> DemoConstraint:
    if progress:
        progress(d.name)
    normal = None if d.circle is None else d.circle.normal
    try:
        # the one kinematics pass, kept when the fit and evaluation reuse it; otherwise the
        # estimate makes its own (the closed form in its workspace)
        states = tool_states(robot, d.q) if keep_states else None
        est = estimate(robot, d.q, d.u, **params, circle_normal=normal, name=f"demo {d.name!r}", states=states)
    except LwcplError as exc:  # a damaged source log is said first
        loss = describe_loss(d)
        if loss and loss not in exc.message:
            raise exc.reworded(f"{loss}; {exc.message}") from exc
        raise
    return DemoConstraint(d.name, d.t, d.q, d.u, est, d.circle, d.source, states=states if keep_states else None)


def summarise_constraints(cs: ConstraintSet) -> list[dict[str, Any]]:
    """One row per demonstration: the model kept, rank, spectrum, checks, normal and its angle to the circle's plane."""
    rows = []
    for d in cs.demos:
        e = d.estimate
        sv = e.singular_values
        w, s = len(sv), e.rank
        surf = e.surface
        normal = None if surf is None else surf.normal
        if normal is None and e.model == "closed-form":
            normal = normal_from_w_a(e.W)
        circle = None if d.circle is None else d.circle.normal
        rows.append({
            "demo": d.name,
            "samples": int(d.q.shape[0]),
            "trimmed": e.trimmed,
            "model": e.model,
            "choice": e.choice,
            "w": w,
            "rank": s,
            "s_auto": e.diagnosis.s_auto,
            "gap_ratio": e.diagnosis.gap_ratio,
            "sigma_above_cut": float(sv[w - s - 1]),
            "sigma_below_cut": float(sv[w - s]) if s > 0 else None,
            "sigma_min": float(sv[-1]),
            "singular_values": sv.tolist(),
            "stability": e.diagnosis.halves_dN,  # the key --json and report.json have always had
            "w_a_min": e.diagnosis.w_a_min,
            "normal": None if normal is None else [float(x) for x in normal],
            "surface_family": None if surf is None else surf.family,
            "surface_offset": None if surf is None else float(surf.offset),
            "circle_normal": None if circle is None else [float(x) for x in circle],
            "normal_vs_circle_deg": None if normal is None or circle is None else angle_deg(normal, circle),
            "checks": e.checks,
            "warnings": list(e.warnings),
            "notes": list(e.diagnosis.notes),
        })
    return rows


def select_demos(names: Sequence[str], exclude: Sequence[str]) -> tuple[list[str], list[str]]:
    """(train, held out): every name not in ``exclude``; unknown names are an error."""
    unknown = [e for e in exclude if e not in names]
    if unknown:
        raise UsageError(f"exclude {', '.join(unknown)}: no such demonstration; demonstrations are {', '.join(names)}", params=("exclude",))
    train = [n for n in names if n not in exclude]
    if not train:
        raise UsageError("every demonstration is excluded; nothing is left to fit")
    return train, [n for n in names if n in exclude]


def _circle_arrays(demos: Sequence[DemoConstraint], regressors: str = "wiping-tilt") -> tuple[Array | None, Array | None]:
    if regressors in CIRCLE_FREE:
        return None, None
    missing = [d.name for d in demos if d.circle is None]
    if missing:
        raise EstimationError(
            f"demonstrations {', '.join(missing)} have no fitted circle (ingested with --no-circle?), which the {regressors} "
            "regressors need (circle centre and radius): fit with --regressors linear, or ingest circular wipes without --no-circle"
        )
    circles = [d.circle for d in demos if d.circle is not None]
    return per_sample_circles([c.centre for c in circles], [c.radius for c in circles], [len(d.q) for d in demos])


def _inliers(d: DemoConstraint) -> NDArray[np.bool_]:
    return d.estimate.inlier if d.estimate.inlier is not None else np.ones(d.q.shape[0], dtype=bool)


@dataclass
class FitResult:
    """The fitted policy; it records its own training and held-out demonstrations and circles.
    ``left_out``: the training demonstrations it did not learn from, each with the Finding code
    of why (``undetermined``: the checks flag it; ``inconsistent``: it disagrees with the others)."""

    policy: LocallyWeightedPolicy
    left_out: dict[str, str] = field(default_factory=dict)

    @property
    def train(self) -> list[str]:
        return self.policy.train_demos_

    @property
    def held_out(self) -> list[str]:
        return self.policy.held_out_


def carried(cs: ConstraintSet, robot: Robot) -> bool:
    """Whether the tool states the estimate carried on ``cs``'s demonstrations are ``robot``'s."""
    if all(d.states is None for d in cs.demos):  # read from disk: nothing carried
        return False

    def plain(v: Any) -> Any:
        return [x.item() if isinstance(x, np.generic) else x for x in v] if isinstance(v, list | tuple | np.ndarray) else v

    want = robot.describe()
    return all(plain(want[k]) == plain(cs.robot.get(k)) for k in want)


def _states_of(demos: Sequence[DemoConstraint], robot: Robot, carried: bool) -> ToolStates:
    """The demonstrations' tool states, one after another: those the estimate computed (when
    ``carried``: they are of this robot), the others (a constraints artifact read from disk)
    computed here."""
    return ToolStates.concat([d.states if carried and d.states is not None else tool_states(robot, d.q) for d in demos])


UNDETERMINED = ("skip", "learn")


def check_undetermined(value: str) -> str:
    if value not in UNDETERMINED:
        raise UsageError(f"undetermined must be one of {', '.join(UNDETERMINED)}, got {value!r}", params=("undetermined",))
    return value


def fit_policy(cs: ConstraintSet, *, exclude: Sequence[str] = (), robot: Robot | None = None,
               undetermined: str = "skip", choose_slope_ridge: bool = False, **params: Any) -> FitResult:
    """Fit one policy to the training demonstrations of ``cs``.

    The samples the estimator trimmed as task outliers are left out. ``lwcpl`` learns from
    (ns_u, Ñ), ``lwccl`` from ns_u alone, ``dpl`` from u.

    Parameters
    ----------
    cs : ConstraintSet
        Demonstrations with their estimates: q, u, ns_u (K_d, n) and Ñ (K_d, n, n).
    exclude : sequence of str
        Names of the demonstrations held out of the fit (for evaluate); unknown names are a
        UsageError, and so is excluding every one.
    robot : Robot, optional
        The robot of ``cs``; None loads the one it records.
    undetermined : {"skip", "learn"}
        What to do with training demonstrations whose constraint the checks say their data
        do not determine: ``skip`` them (unless that leaves none) or ``learn`` from them. One
        wrong Ñ poisons the local models around its states (measured: the benchmark protocol
        at 10 % noise, 10 trials, LWCPL nUPE mean 0.071 skipping them against 3.07 learning
        from them; 0.0675 without noise). With ``skip`` and ``lwcpl`` the choice is then
        revised by the demonstrations' consistency with each other
        (:func:`lwcpl_cli.consistency.choose`): a flagged one whose Ñ agrees with the policy the
        others teach is learned from (or whose other normals, its halves' and its rival's,
        that policy rejects), a trusted one that disagrees is left out; each with a
        warning. ``FitResult.left_out`` says which were left out and why.
    choose_slope_ridge : bool
        Choose ``slope_ridge`` among ``SLOPE_RIDGE_GRID`` by leave-one-demonstration-out on the
        training demonstrations (each one an orientation; :meth:`LocallyWeightedPolicy.choose_slope_ridge`)
        instead of taking the given one; needs two training demonstrations at least. It is chosen
        once, on the demonstrations kept (the consistency fits use the given one).
        The consistency fits use :data:`lwcpl_cli.consistency.CHECK_SETTINGS` for the ridges and
        the posture prior (its bars were calibrated with them); the policy returned is then fitted
        with the given ones on the demonstrations kept.
    **params
        Keyword arguments of :class:`~lwcpl_cli.locally_weighted.LocallyWeightedPolicy`, every
        one optional: ``method`` ("lwcpl", "lwccl", "dpl"), ``regressors`` ("wiping-tilt",
        "wiping", "linear"; "linear" without circles becomes "linear-no-circle"),
        ``min_weight``, ``initial_models``, ``max_models``, ``width``, ``ridge``, ``seed``,
        ``fields`` (fixed ReceptiveFields), ``prior_weight``, ``ridge_target``,
        ``slope_ridge``. Another name is a TypeError.

    Returns
    -------
    FitResult
        The fitted policy, the training and held-out names, and each demonstration's circle
        ({name: {"centre": [x, y, z], "radius": r}}, metres).
    """
    check_undetermined(undetermined)
    robot = robot or robot_from_description(cs.robot, where="constraints")
    train, held = select_demos(cs.names(), exclude)
    demos = [d for d in cs.demos if d.name in train]
    method = params.get("method", "lwcpl")
    bad = [d.name for d in demos if d.estimate.diagnosis.undetermined] if method != "dpl" else []
    skip = bool(bad) and undetermined == "skip" and len(bad) < len(demos)
    if bad and not skip:
        warnings.warn(
            f"{len(bad)} of {len(demos)} training demonstrations have a constraint their data do not determine "
            f"({', '.join(bad)}: see estimate-constraints); their projections are learned from anyway"
            + (" (every one is)" if undetermined == "skip" else "")
            + " — re-ingest with smoothing or leave them out with --exclude",
            stacklevel=2,
        )
    free = [d.name for d in demos if d.estimate.rank == 0]
    if free and method != "dpl":
        warnings.warn(
            f"{len(free)} of {len(demos)} training demonstrations have no constraint ({', '.join(free)}: rank 0, Ñ = I); "
            "their actions are learned as the unconstrained policy itself",
            stacklevel=2,
        )
    params["regressors"] = _regressors_for(demos, params.get("regressors", "wiping-tilt"))
    by_name = {d.name: d for d in demos}
    own = carried(cs, robot)
    states = {d.name: _states_of([d], robot, own).take(_inliers(d)) for d in demos}  # of the inliers
    circles = {d.name: WipingContext(np.asarray(d.circle.centre, float), float(d.circle.radius))
               for d in cs.demos if d.circle is not None}

    check_settings = {**params, **CHECK_SETTINGS}

    def fit(names: list[str], choose_ridge: bool = False, settings: dict[str, Any] | None = None) -> LocallyWeightedPolicy:
        chosen = [by_name[n] for n in names]
        keep = np.concatenate([_inliers(d) for d in chosen])  # task outliers carry no clean null-space motion
        q = np.concatenate([d.q for d in chosen])[keep]
        y = np.concatenate([d.u if method == "dpl" else d.estimate.ns_u for d in chosen])[keep]
        proj = np.concatenate([d.estimate.N for d in chosen])[keep] if method == "lwcpl" else None
        centre, radius = (None if a is None else a[keep] for a in _circle_arrays(chosen, params["regressors"]))
        st = ToolStates.concat([states[n] for n in names])
        policy = LocallyWeightedPolicy(robot, **(params if settings is None else settings))
        if choose_ridge:
            groups = np.repeat(np.arange(len(chosen)), [len(d.q) for d in chosen])[keep]
            policy.choose_slope_ridge(q, y, proj, groups, centre=centre, radius=radius, states=st)
        return policy.fit(q, y, proj, centre=centre, radius=radius, states=st, demos=names, held_out=held, circles=circles)

    def predict(policy: LocallyWeightedPolicy, name: str) -> Array:
        d, keep = by_name[name], _inliers(by_name[name])
        centre, radius = (None if a is None else a[keep] for a in _circle_arrays([d], params["regressors"]))
        return policy.predict(d.q[keep], centre=centre, radius=radius, states=states[name])

    def residual(policy: LocallyWeightedPolicy, name: str) -> float:
        d, keep = by_name[name], _inliers(by_name[name])
        return projected_residual(d.estimate.ns_u[keep], d.estimate.N[keep], predict(policy, name))

    def alternatives(policy: LocallyWeightedPolicy, name: str) -> list[float]:
        d, keep = by_name[name], _inliers(by_name[name])
        return demonstration_alternatives(d.estimate, states[name], d.q[keep], d.u[keep], lambda: predict(policy, name))

    if choose_slope_ridge and len(demos) < 2:
        raise UsageError("choosing the slope ridge by leave-one-demonstration-out needs two training "
                         "demonstrations at least", params=("choose_slope_ridge",))
    trusted = [n for n in train if n not in bad] if skip else list(train)
    left_out: dict[str, str] = {}
    if method == "lwcpl" and undetermined == "skip" and len(train) >= MIN_CONSENSUS:
        consensus = choose(train, trusted, lambda names: fit(names, settings=check_settings), residual,
                           alternatives=alternatives)
        policy, kept = consensus.policy, consensus.kept
        _warn_consensus(consensus, len(train))
        left_out.update({n: fd.INCONSISTENT for n in consensus.dropped})
        asked = LocallyWeightedPolicy(robot, **params)
        if choose_slope_ridge or any(getattr(asked, k) != v for k, v in CHECK_SETTINGS.items()):
            policy = fit(kept, choose_ridge=choose_slope_ridge)  # the run's own settings, on the demonstrations kept
    else:
        kept = trusted
        policy = fit(kept, choose_ridge=choose_slope_ridge)
    skipped = [n for n in bad if n not in kept] if skip else []
    if skipped:
        warnings.warn(
            f"leaving out {len(skipped)} of {len(demos)} training demonstrations whose constraint their data do not "
            f"determine ({', '.join(skipped)}: see estimate-constraints); --undetermined learn keeps them",
            stacklevel=2,
        )
        left_out.update({n: fd.UNDETERMINED for n in skipped})
    return FitResult(policy, left_out)


#: fewest training demonstrations whose consistency with each other is checked (with two, the
#: median of the trusted ones is one of the two)
MIN_CONSENSUS = 3


def _warn_consensus(c: Consensus[LocallyWeightedPolicy], total: int) -> None:
    """Say which demonstrations the consistency check left out or took back, and why."""
    bar = max(FACTOR * c.reference, FLOOR)
    if c.dropped:
        warnings.warn(Finding(
            fd.INCONSISTENT,
            f"leaving out {len(c.dropped)} of {total} training demonstrations whose constraint disagrees with the policy the "
            f"others teach ({', '.join(f'{n}: ρ = {c.residual[n]:.3g}' for n in c.dropped)} > {bar:.3g}, {FACTOR:g}× the "
            "median ρ = Σ‖ns_ũ − Ñ π̃‖² / Σ‖ns_ũ‖²); their checks passed; --undetermined learn keeps them",
        ), stacklevel=3)
    within = [n for n in c.rescued if n not in c.arbitrated]
    if within:
        warnings.warn(Finding(
            fd.CONSISTENT,
            f"learning from {len(within)} training demonstrations whose checks flag their constraint but whose Ñ agrees with "
            f"the policy the others teach ({', '.join(f'{n}: ρ = {c.residual[n]:.3g}' for n in within)} ≤ "
            f"{c.rescue_bar:.3g}, {FACTOR:g}× the trusted ones' median ρ left out in turn)",
        ), stacklevel=3)
    if c.arbitrated:
        warnings.warn(Finding(
            fd.CONSISTENT,
            f"learning from {len(c.arbitrated)} training demonstrations whose checks flag their constraint and whose ρ is "
            f"above {c.rescue_bar:.3g}, but whose other normals (their halves', their rival's) the policy the others teach "
            f"rejects ({', '.join(f'{n}: ρ = {c.residual[n]:.3g}, the other normals ≥ {v:.3g}' for n, v in c.arbitrated.items())}"
            f", over {FACTOR:g}× as much)",
        ), stacklevel=3)


def _regressors_for(demos: Sequence[DemoConstraint], regressors: str) -> str:
    """``linear`` without circles becomes ``linear-no-circle`` ([xᵀ 1] ⊗ I), with a warning."""
    missing = [d.name for d in demos if d.circle is None]
    if not missing or regressors != "linear":
        return regressors
    warnings.warn(
        f"{len(missing)} of {len(demos)} training demonstrations have no fitted circle: --regressors linear uses "
        "Ψ = (xᵀ, 1) ⊗ I without the circle centre c_ρ (stored as linear-no-circle)",
        stacklevel=3,
    )
    return "linear-no-circle"


@dataclass
class Evaluation:
    """Metrics per evaluated demonstration and pooled over all of them."""

    demos: list[str]
    per_demo: dict[str, dict[str, float]] = field(default_factory=dict)
    pooled: dict[str, float] = field(default_factory=dict)
    on_training_data: bool = False
    truth_used: bool = False


def choose_eval_demos(cs: ConstraintSet, held_out: Sequence[str], which: str | None) -> tuple[list[str], bool]:
    names = cs.names()
    if which in (None, "held-out"):
        chosen = [n for n in held_out if n in names]
        if chosen:
            return chosen, False
        if which == "held-out":
            raise UsageError("the policy has no held-out demonstrations in this data; use demos all", params=("demos",))
        warnings.warn("the policy was fitted on every demonstration: evaluating on training data", stacklevel=2)
        return names, True
    if which == "all":
        return names, bool(set(names) - set(held_out))
    chosen = [n.strip() for n in which.split(",") if n.strip()]
    unknown = [n for n in chosen if n not in names]
    if unknown:
        raise UsageError(f"demos {', '.join(unknown)}: no such demonstration; demonstrations are {', '.join(names)}", params=("demos",))
    return chosen, bool(set(chosen) - set(held_out))


def evaluate_policy(
    policy: LocallyWeightedPolicy,
    cs: ConstraintSet,
    *,
    truth: Truth | None = None,
    which: str | None = None,
) -> Evaluation:
    """Table II metrics of ``policy`` on demonstrations of ``cs``, and the observed ones.

    Parameters
    ----------
    policy : LocallyWeightedPolicy
        A fitted policy; its ``held_out_`` names the default demonstrations.
    cs : ConstraintSet
        The demonstrations with their estimates (ns_ũ (K_d, n), Ñ (K_d, n, n)).
    truth : Truth, optional
        Ground truth (π, ns_u, N per sample) for nUPE, nCPE and nCCE; without it only the
        observed obs_nCPE and obs_nCCE are computed.
    which : str, optional
        "held-out" (the default: the policy's held-out demonstrations, or every one with a
        warning when it has none), "all", or comma-separated names.

    Returns
    -------
    Evaluation
        The names evaluated, the metrics per demonstration and pooled over their samples
        (floats, normalised by K σ²_π), and whether they were training data.
    """
    names, on_train = choose_eval_demos(cs, policy.held_out_, which)
    ev = Evaluation(names, on_training_data=on_train, truth_used=truth is not None)
    same = carried(cs, policy.robot)
    pooled: dict[str, list[Array]] = {k: [] for k in ("pi", "ns", "N", "ns_hat", "N_hat", "pi_hat")}
    for d in (cs.demos[cs.names().index(n)] for n in names):
        centre, radius = _circle_arrays([d], policy.regressors)
        pi_hat = policy.predict(d.q, centre=centre, radius=radius, states=d.states if same else None)
        m = observed_metrics(d.estimate.ns_u, d.estimate.N, pi_hat)
        parts = {"ns_hat": d.estimate.ns_u, "N_hat": d.estimate.N, "pi_hat": pi_hat}
        if truth is not None:
            t = truth_at(truth, d)
            m |= truth_metrics(t["pi"], t["ns"], t["N"], pi_hat)
            m["N_error_max"] = float(np.abs(t["N"] - d.estimate.N).max())
            parts |= {"pi": t["pi"], "ns": t["ns"], "N": t["N"]}
        ev.per_demo[d.name] = m
        for k, v in parts.items():
            pooled[k].append(v)
    cat = {k: np.concatenate(v) for k, v in pooled.items() if v}
    ev.pooled = observed_metrics(cat["ns_hat"], cat["N_hat"], cat["pi_hat"])
    if truth is not None:
        ev.pooled |= truth_metrics(cat["pi"], cat["ns"], cat["N"], cat["pi_hat"])
        ev.pooled["N_error_max"] = float(np.abs(cat["N"] - cat["N_hat"]).max())
    return ev


def truth_at(truth: Truth, d: DemoConstraint) -> dict[str, Array]:
    """The true π, ns_u and N at the samples of ``d``: matched exactly, or interpolated in time."""
    if d.name not in truth.demos:
        raise UsageError(f"the truth file has no demonstration {d.name!r}; it has {', '.join(truth.demos)}")
    tr = truth.demos[d.name]
    if tr.q.shape == d.q.shape and np.allclose(tr.q, d.q, atol=1e-9):
        return {"pi": tr.pi, "ns": tr.ns, "N": tr.N}
    if d.t[0] < tr.t[0] - 1e-6 or d.t[-1] > tr.t[-1] + 1e-6:
        raise UsageError(f"demo {d.name!r} spans {d.t[0]:.3f}-{d.t[-1]:.3f} s, outside its truth ({tr.t[0]:.3f}-{tr.t[-1]:.3f} s)")
    at = tr.at(d.t)
    return {k: at[k] for k in ("pi", "ns", "N")}


def reproduce(
    robot: Robot,
    policy: LocallyWeightedPolicy,
    W: Array,
    q0: Array,
    *,
    centre: Array,
    radius: float,
    steps: int,
    dt: float,
    phi_b: str = "flat",
    max_speed: float = 1.5,
) -> Array:
    """Replay π̃ under an estimated constraint: u = Ã⁺b̃ + Ñπ̃ integrated from q0, shape (steps, n).

    Ã(x) = W̃_A Φ_A(x) and b̃(x) = W̃_b Φ_b(x) are evaluated at every new state, so this is
    the closed loop the demonstration's own (estimated) task would give. Joint speeds are
    clipped to ``max_speed`` rad/s, as a robot's would be.
    """
    return _reproduce(robot, policy, W, q0, centre=centre, radius=radius, steps=steps, dt=dt, phi_b=phi_b,
                      max_speed=max_speed)[0]


def _reproduce(
    robot: Robot, policy: LocallyWeightedPolicy, W: Array, q0: Array, *, centre: Array, radius: float, steps: int,
    dt: float, phi_b: str, max_speed: float,
) -> tuple[Array, Array]:
    """:func:`reproduce`'s path (steps, n) and its tool positions (steps, 3), from the loop's own kinematics."""
    q = np.asarray(q0, dtype=float).reshape(1, -1).copy()
    path = np.empty((steps, q.shape[1]))
    positions = np.empty((steps, 3))
    for i in range(steps):  # a closed loop: each step needs the state the last one produced
        path[i] = q[0]
        st = tool_states(robot, q)
        positions[i] = st.position[0]
        phi_a, phi_bv = constraint_regressors(st, q, phi_b)
        a, b = task_matrix(W, phi_a), task_vector(W, phi_bv)
        task = np.linalg.lstsq(a[0], b[0], rcond=1e-8)[0]
        pi = policy.predict(q, centre=centre, radius=radius, states=st)
        u = task + null_space_projectors(a)[0] @ pi[0]
        q = q + dt * u * min(1.0, max_speed / max(float(np.abs(u).max()), 1e-12))
    return path, positions


@dataclass(frozen=True)
class Reproduction:
    """A demonstrated tool path beside the one π̃ reproduces from its first state under its
    estimated constraint (:func:`reproduce`), both in the demonstrated circle's plane: mm from
    the circle's centre along two in-plane axes, shape (k, 2)."""

    demo: str
    held_out: bool
    demonstrated: Array
    reproduced: Array
    circle_radius: float  # m
    radius_error: float  # median over the last 3/4 of the path of r_reproduced / r_circle − 1, given r_circle
    estimated_radius: float | None  # m: a training circle's radius as the fit estimated it (None: not estimated)
    radius_error_estimated: float | None  # the same error, π̃ given that radius instead
    left_fields_s: float | None  # when the path left the receptive fields (None: never)
    left_at: Array | None  # (2,) mm: where it did


def _replay_circle(robot: Robot, policy: LocallyWeightedPolicy, d: DemoConstraint, circle: Circle, radius: float,
                   k: int, dt: float, phi_b: str) -> tuple[Array, Array, float]:
    """(joint path, tool path − circle centre, median radius error over its last 3/4) of ``k`` steps of π̃
    given the context ``radius``, from the demonstration's first state under its estimated constraint."""
    q_path, p_path = _reproduce(robot, policy, d.estimate.W, d.q[0], centre=circle.centre, radius=radius, steps=k,
                                dt=dt, phi_b=phi_b, max_speed=1.5)
    rel = p_path - circle.centre
    r = np.linalg.norm(rel - np.outer(rel @ circle.normal, circle.normal), axis=1)
    return q_path, rel, float(np.median(r[k // 4 :]) / circle.radius - 1.0)


def reproductions(
    cs: ConstraintSet, policy: LocallyWeightedPolicy, robot: Robot, names: Sequence[str], phi_b: str,
    steps: int = 600,
) -> dict[str, Reproduction]:
    """The report's reproduced paths of demonstrations ``names`` (each needs a circle), π̃ given the
    circle's radius (the drawn one, the only one a log holds); a training demonstration whose circle's
    radius the fit estimated (``context_radius="latent"``) is also reproduced given that one, the radius
    it was learned with. That estimate is fitted on the demonstration's own samples, so its error is a
    consistency check, not a test."""
    out = {}
    same = carried(cs, robot)
    for name in names:
        d = cs.demos[cs.names().index(name)]
        circle = d.circle
        if circle is None:
            raise EstimationError(f"demo {name!r} has no fitted circle to reproduce its path in")
        dt = float(np.median(np.diff(d.t)))
        k = min(steps, d.q.shape[0])
        rep, rel, error = _replay_circle(robot, policy, d, circle, circle.radius, k, dt, phi_b)
        estimated: float | None = None if name in policy.held_out_ else policy.latent_radius(circle.centre, circle.radius)
        if estimated == circle.radius:  # a circle the fit did not estimate
            estimated = None
        error_estimated = None if estimated is None else _replay_circle(robot, policy, d, circle, estimated, k, dt, phi_b)[2]
        demo_p = (d.states.position if d.states is not None and same else tool_states(robot, d.q[:k]).position)[:k]
        normal = np.asarray(circle.normal, float)
        e12 = np.stack(perpendicular_axes(normal / np.linalg.norm(normal)), axis=1)  # (3, 2)
        far = np.flatnonzero(policy.fields_.support(rep) < FAR_WEIGHT)
        out[name] = Reproduction(
            demo=name, held_out=name in policy.held_out_, demonstrated=(demo_p - circle.centre) @ e12 * 1e3,
            reproduced=rel @ e12 * 1e3, circle_radius=float(circle.radius), estimated_radius=estimated,
            radius_error=error, radius_error_estimated=error_estimated,
            left_fields_s=float(far[0] * dt) if far.size else None,
            left_at=rel[far[0]] @ e12 * 1e3 if far.size else None,
        )
    return out


def load_constraints(path: Path, check_robot: Callable[[dict[str, Any]], None] | None = None) -> ConstraintSet:
    """The constraints of ``path``: a constraints artifact as stored, or a dataset estimated
    now (with the defaults of ``estimate-constraints``).

    ``check_robot`` is called with the artifact's robot description before any estimate (to
    refuse data of another robot than, say, a policy's). ArtifactError for any other file.
    """
    kind = artifact_kind(path)
    if kind == "lwcpl.constraints":
        cs = read_constraints(path)
        if check_robot is not None:
            check_robot(cs.robot)
        return cs
    if kind == "lwcpl.dataset":
        ds = read_dataset(path)
        if check_robot is not None:
            check_robot(ds.robot)  # before the estimate, which would take the robot as given
        return estimate_dataset(ds, robot=robot_from_description(ds.robot, where=str(path)))
    raise ArtifactError(f"{path} is {'a ' + kind if kind else 'not an lwcpl'} artifact; expected constraints.h5 or dataset.h5")
