"""One trial of the paper's experiments (Section V): Table I and Fig. 3.

A trial draws its own surfaces, circle centres and initial configurations from
``trial_seed(seed, trial, tag)``, so results depend on (seed, trial) only — never on which
process ran them or in which order. Protocol (fixed before any figure was looked at):

- data: :mod:`lwcpl_cli.synth.protocol` (25 initial configurations per trial, 150 points
  each at 50 Hz, dealt out to the Nc orientations; noise-free unless Fig. 3);
- split: ``max(1, round(0.1 Nc))`` orientations drawn at random for testing (Nc = 8: 7
  train + 1 test, as in the paper), the rest for training;
- constraints: the closed form (``estimate_constraint``, the paper's) and, side by side, the
  other ``estimators`` (``auto`` by default: :mod:`lwcpl_cli.constraint_models`) on each
  training demonstration's observed u; its ns_ũ and Ñ feed LWCPL (projectors Ñ) and LWCCL (1-D projections of
  ns_ũ); DPL regresses the raw u;
- receptive fields: fitted once per (trial, Nc) on the training states and shared by all
  methods ("we use the same field placement"), at most ``max_models`` models;
- metrics: Table II against the true π, ns and N of the test orientations.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from functools import cache
from typing import Any

import numpy as np
from numpy.typing import NDArray

from lwcpl_cli.constraint_models import estimate
from lwcpl_cli.consistency import CHECK_SETTINGS, choose, demonstration_alternatives, projected_residual
from lwcpl_cli.constraints import estimate_constraint
from lwcpl_cli.demos import Dataset, Truth
from lwcpl_cli.kinematics import tool_states
from lwcpl_cli.context_radius import CONTEXT_RADIUS
from lwcpl_cli.locally_weighted import POSTURE_PRIOR, SLOPE_RIDGE, LocallyWeightedPolicy, fit_receptive_fields
from lwcpl_cli.metrics import truth_metrics
from lwcpl_cli.regressors import per_sample_circles
from lwcpl_cli.robots import Robot, load_robot
from lwcpl_cli.synth.protocol import ProtocolConfig, observe, simulate_protocol

Array = NDArray[np.float64]
METHODS = ("lwcpl", "lwccl", "dpl")
REGRESSORS = ("linear", "wiping")
NC_LEVELS = (8, 12, 20)
NOISE_LEVELS = tuple(round(0.02 * i, 2) for i in range(11))  # 0 %, 2 %, ..., 20 %


@dataclass(frozen=True)
class TrialSettings:
    """What every trial of one benchmark run shares."""

    seed: int = 0
    max_models: int = 50
    min_weight: float = 0.7
    ncs: tuple[int, ...] = NC_LEVELS
    noise_levels: tuple[float, ...] = NOISE_LEVELS
    noise_orientations: int = 12
    noise_regressors: tuple[str, ...] = ("wiping",)
    noise_model: str = "projected"
    noise_parts: tuple[str, ...] = ("both", "null")
    configs: int = 25
    points: int = 150
    # constraint estimators scored side by side: the paper's closed form and any of
    # lwcpl_cli.constraint_models.MODELS (auto, surface)
    estimators: tuple[str, ...] = ("closed-form", "auto")
    # the posture prior and posture-gain ridge of every scored policy (the library's defaults unless asked)
    posture_prior: str = POSTURE_PRIOR
    context_radius: str = CONTEXT_RADIUS
    slope_ridge: float = SLOPE_RIDGE


def trial_seed(seed: int, trial: int, tag: int) -> int:
    return int(np.random.SeedSequence([seed, trial, tag]).generate_state(1)[0])


@cache
def _robot() -> Robot:
    return load_robot("iiwa")


def split_orientations(names: list[str], rng: np.random.Generator) -> tuple[list[str], list[str]]:
    """(train, test): max(1, round(0.1 Nc)) test orientations drawn at random."""
    n_test = max(1, int(round(0.1 * len(names))))
    test = set(rng.choice(len(names), size=n_test, replace=False).tolist())
    return [n for i, n in enumerate(names) if i not in test], [n for i, n in enumerate(names) if i in test]


@dataclass
class Training:
    """Stacked training data: q, u, ns_ũ (K, n), Ñ (K, n, n), centres (K, 3), radii (K,)."""

    q: Array
    u: Array
    ns: Array
    N: Array
    centre: Array
    radius: Array
    names: tuple[str, ...] = ()  # the demonstrations stacked, in order
    groups: Array | None = None  # (K,): which of ``names`` each sample comes from (leave-one-orientation-out)
    all_n: dict[str, Array] | None = None  # Ñ of every training demonstration, kept or not


def training_data(robot: Robot, ds: Dataset, names: list[str], estimator: str = "closed-form",
                  settings: TrialSettings | None = None, seed: int = 0) -> Training:
    """The estimator's split of every training demonstration. With ``auto`` or ``surface`` the
    demonstrations whose checks say the constraint is undetermined are left out, as
    ``fit-policy`` does by default (unless that leaves none), and with ``settings`` the choice
    is then revised by the demonstrations' consistency with each other, as ``fit-policy``'s
    for lwcpl (:mod:`lwcpl_cli.consistency`, an LWCPL policy with the wiping regressors and
    the run's fields settings); the closed form is the paper's, without checks."""
    ests = {}
    for name in names:
        d = ds.demo(name)
        if estimator == "closed-form":  # the paper's: the diagnostics are not scored
            ests[name] = estimate_constraint(robot, d.q, d.u, check=False, name=name)
        else:
            ests[name] = estimate(robot, d.q, d.u, model=estimator, circle_normal=d.circle.normal if d.circle else None,
                                  name=name)
    kept = [n for n in names if not (estimator != "closed-form" and ests[n].diagnosis.undetermined)] or list(names)
    if estimator != "closed-form" and settings is not None:
        kept = _consistent(robot, ds, names, kept, ests, settings, seed)
    demos, kept_ests = [ds.demo(n) for n in kept], [ests[n] for n in kept]
    circles = [d.circle for d in demos if d.circle is not None]
    if len(circles) < len(demos):
        raise RuntimeError("a benchmark demonstration has no circle")  # the synthetic protocol always gives one
    centre, radius = per_sample_circles([c.centre for c in circles], [c.radius for c in circles], [len(d.q) for d in demos])
    cat = np.concatenate
    return Training(q=cat([d.q for d in demos]), u=cat([d.u for d in demos]), ns=cat([e.ns_u for e in kept_ests]),
                    N=cat([e.N for e in kept_ests]), centre=centre, radius=radius, names=tuple(kept),
                    groups=np.repeat(np.arange(len(demos)), [len(d.q) for d in demos]),
                    all_n={n: e.N for n, e in ests.items()})


def _consistent(robot: Robot, ds: Dataset, names: list[str], trusted: list[str], ests: dict[str, Any],
                settings: TrialSettings, seed: int) -> list[str]:
    """The training demonstrations consistent with each other (:func:`lwcpl_cli.consistency.choose`)."""
    demos = {n: ds.demo(n) for n in names}

    def fit(chosen: list[str]) -> LocallyWeightedPolicy:
        ds_ = [demos[n] for n in chosen]
        q = np.concatenate([d.q for d in ds_])
        centre, radius = per_sample_circles([d.circle.centre for d in ds_ if d.circle], [d.circle.radius for d in ds_ if d.circle],
                                            [len(d.q) for d in ds_])
        policy = LocallyWeightedPolicy(robot, method="lwcpl", regressors="wiping", min_weight=settings.min_weight,
                                       max_models=settings.max_models, seed=seed, **CHECK_SETTINGS)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # coverage below min_weight is reported, not warned per fit
            return policy.fit(q, np.concatenate([ests[n].ns_u for n in chosen]), np.concatenate([ests[n].N for n in chosen]),
                              centre=centre, radius=radius)

    def predict(policy: LocallyWeightedPolicy, name: str) -> Array:
        d, k = demos[name], len(demos[name].q)
        if d.circle is None:
            raise RuntimeError("a benchmark demonstration has no circle")  # the synthetic protocol always gives one
        return policy.predict(d.q, centre=np.tile(d.circle.centre, (k, 1)), radius=np.full(k, d.circle.radius))

    def residual(policy: LocallyWeightedPolicy, name: str) -> float:
        return projected_residual(ests[name].ns_u, ests[name].N, predict(policy, name))

    def alternatives(policy: LocallyWeightedPolicy, name: str) -> list[float]:
        d = demos[name]  # asked only for a flagged demonstration above the bar: a few a trial
        return demonstration_alternatives(ests[name], tool_states(robot, d.q), d.q, d.u, lambda: predict(policy, name))

    return choose(names, trusted, fit, residual, alternatives=alternatives).kept


def held_out_truth(truth: Truth, names: list[str]) -> dict[str, Array]:
    ds = [truth.demos[n] for n in names]
    out = {key: np.concatenate([getattr(d, key) for d in ds]) for key in ("q", "pi", "ns", "N")}
    out["centre"] = np.concatenate([np.tile(d.circle_centre, (d.n_samples, 1)) for d in ds])
    out["radius"] = np.concatenate([np.full(d.n_samples, d.circle_radius) for d in ds])
    return out


def score(robot: Robot, train: Training, test: dict[str, Array], methods: tuple[str, ...],
          regressors: tuple[str, ...], settings: TrialSettings, seed: int) -> list[dict[str, Any]]:
    """Fit every (method, regressors) on ``train`` and score it on ``test`` (Table II)."""
    fields = fit_receptive_fields(train.q, min_weight=settings.min_weight, max_models=settings.max_models, seed=seed)
    coverage = fields.coverage(train.q)
    states, test_states = tool_states(robot, train.q), tool_states(robot, test["q"])
    rows = []
    for reg in regressors:
        for method in methods:
            y = train.u if method == "dpl" else train.ns
            policy = LocallyWeightedPolicy(robot, method=method, regressors=reg, min_weight=settings.min_weight,
                                           max_models=settings.max_models, fields=fields, seed=seed,
                                           posture_prior=settings.posture_prior, slope_ridge=settings.slope_ridge,
                                           context_radius=settings.context_radius)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # coverage below min_weight is reported, not warned per fit
                policy.fit(train.q, y, train.N if method == "lwcpl" else None,
                           centre=train.centre, radius=train.radius, states=states)
            pi_hat = policy.predict(test["q"], centre=test["centre"], radius=test["radius"], states=test_states)
            metrics = truth_metrics(test["pi"], test["ns"], test["N"], pi_hat)
            rows.append({"method": method, "regressors": reg, **metrics, "models": fields.n_models, "coverage": coverage})
    return rows


def table1_trial(trial: int, settings: TrialSettings) -> list[dict[str, Any]]:
    """All Table I cells of one trial."""
    robot = _robot()
    rows = []
    for nc in settings.ncs:
        seed = trial_seed(settings.seed, trial, nc)
        cfg = ProtocolConfig(orientations=nc, configs=settings.configs, points=settings.points)
        truth = simulate_protocol(robot, cfg, seed)
        ds = observe(truth, 0.0, seed)
        train_names, test_names = split_orientations(list(truth.demos), np.random.default_rng(seed))
        for estimator in settings.estimators:
            train = training_data(robot, ds, train_names, estimator, settings, seed)
            for row in score(robot, train, held_out_truth(truth, test_names), METHODS, REGRESSORS, settings, seed):
                rows.append({"trial": trial, "nc": nc, "estimator": estimator, **row})
    return rows


def noise_trial(trial: int, settings: TrialSettings) -> list[dict[str, Any]]:
    """Fig. 3 for one trial: LWCPL on one rollout observed at every noise level.

    ``noise_parts`` "both" is the paper's experiment (noise on the task and the null-space
    parts); "null" adds it to the null-space part only, which the closed form does not see.
    """
    robot = _robot()
    seed = trial_seed(settings.seed, trial, 1000 + settings.noise_orientations)
    cfg = ProtocolConfig(orientations=settings.noise_orientations, configs=settings.configs, points=settings.points)
    truth = simulate_protocol(robot, cfg, seed)
    train_names, test_names = split_orientations(list(truth.demos), np.random.default_rng(seed))
    test = held_out_truth(truth, test_names)
    rows = []
    for parts in settings.noise_parts:
        for level in settings.noise_levels:
            ds = observe(truth, level, seed, noise_model=settings.noise_model, noise_parts=parts)
            for estimator in settings.estimators:
                train = training_data(robot, ds, train_names, estimator, settings, seed)
                if train.all_n is None:  # training_data keeps every Ñ here
                    raise RuntimeError("training_data kept no estimates")
                err = float(np.median([np.abs(n_hat - truth.demos[name].N).max() for name, n_hat in train.all_n.items()]))
                for row in score(robot, train, test, ("lwcpl",), settings.noise_regressors, settings, seed):
                    rows.append({"trial": trial, "noise_parts": parts, "noise": level, "estimator": estimator,
                                 "N_error_median": err, **row})
    return rows
