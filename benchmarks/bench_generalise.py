"""Issue 12: does the learned policy stay on the demonstrated postures of an unseen orientation?

    python benchmarks/bench_generalise.py [--variants before,default,...] [--trials 10] [--table1-trials 10]
                                          [--parts sample,protocol,protocol-loo,table1,...] [--constraints runs/demo/constraints.h5]

For each policy variant (a set of LocallyWeightedPolicy parameters, listed in VARIANTS) it prints:

1. ``sample``: the pipeline's kinematic reproduction on sample_logs (ingested and estimated as
   `lwcpl pipeline` does, or read from ``--constraints``): the policy fitted without wipe_12
   is replayed, u = Ã⁺b̃ + Ñπ̃ from the demonstration's first state for 600 steps at its 100 Hz
   under its estimated constraint (lwcpl_cli.workflow.steps.reproduce, as report.md does); the
   median radius error over the last three quarters and the share of the replay inside the
   receptive fields (largest weight ≥ FAR_WEIGHT = 0.01), for the held-out wipe_12 and the
   training demos wipe_01, wipe_02 shown in the report; the held-out nUPE against
   sample_logs/truth.h5. Then the selection criterion, which never sees wipe_12:
   leave-one-orientation-out over the 11 training orientations (fit on 10, replay the 11th):
   how many stay within ±10 % radius and inside the fields for the whole replay, and the
   median |radius error|. The true policy (sample_logs' generator) replayed the same way is
   printed as the reference twice: given the ingest circle's radius (as the report gives the
   learned policy) and given the radius the demonstrator was asked for (sample_logs/truth.h5).
2. ``protocol``: ``--trials`` benchmark-protocol trials at Nc = 8 (the benchmark's own data,
   trial seeds and split: 7 training orientations, 1 held out), LWCPL with wiping regressors,
   constraints by the closed form (noise-free data); every trajectory of the held-out
   orientation (150 samples from its own random start) replayed kinematically from its start
   for its own length at 50 Hz under the orientation's estimated constraint, joint speeds
   clipped at the trajectory's largest demonstrated speed: how many trials stay within ±10 %
   of the *demonstrated* radius (median over the last three quarters, the demonstration's own
   over the same samples; all the trial's trajectories) and inside the fields. The true π
   replayed so reproduces its demonstrations to 1e-14 (the reference row). The earlier
   measure (12 s from the first start, against the commanded r = 5 cm) is kept as a column:
   the protocol's true π does not wipe r under its constraint (its demonstrations run at
   0.7–6.6 r), so it scored the protocol, not the learning (benchmarks/results/README.md).
   ``protocol-split``: part 2's replays with π̃'s circle term or its posture term swapped for the true π's
   (which term the misses come from), and per trial the learned posture term on the test states.
   ``protocol-why``: the true π's replays taken apart (demonstrated radii, where its long replay
   settles, what the 1.5 rad/s clip does). ``protocol-loo``: the same measure with each *training* orientation held out in turn
   (fields and policy fitted on the other training ones): a selection figure that never
   sees the test orientation.
3. ``table1``: Table I at Nc = 8 on ``--table1-trials`` trials (the benchmark's trials 0 …,
   same data, fields shared by the methods as in `lwcpl benchmark`): nUPE mean / median
   and nCPE mean of LWCPL wiping and linear, and LWCCL / DPL beside them (units 10⁻²).
   ``table1-loo-wiping`` / ``table1-loo-linear``: the posture-gain ridge chosen per trial
   among SLOPE_RIDGE_GRID by leave-one-orientation-out on the training orientations (error
   on the held-out training orientation's observed ns_ũ), scored beside every fixed value.
4. ``tail``: Table I's worst LWCPL wiping trials (``--tail-trials``, default TAIL_TRIALS) taken
   apart: circle term against posture term, field weights of the test states, the test
   surface's angle to the nearest training one, the error's share in the test constraint's
   row space and its spread over samples, and the local models' conditioning.

Variant ``learnt radius`` fits the wiping regressors that learn how the context radius enters
(``wiping-radius`` / ``wiping-tilt-radius``, :func:`lwcpl_cli.regressors.kappa_radius_psi`).

Settings are chosen on part 1's leave-one-orientation-out figure only; the held-out figures
are printed for the record. Timings are process time (the machine may be busy).
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import os
import sys
import time
import warnings
from pathlib import Path
from collections.abc import Iterator
from typing import Any

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from lwcpl_cli.bench import trials as T  # noqa: E402
from lwcpl_cli.constraints import estimate_constraint  # noqa: E402
from lwcpl_cli.kinematics import tool_states  # noqa: E402
from lwcpl_cli.workflow.steps import estimate_dataset, fit_policy, reproduce, truth_at  # noqa: E402
from lwcpl_cli.metrics import truth_metrics  # noqa: E402
from lwcpl_cli import locally_weighted as LW  # noqa: E402
from lwcpl_cli.locally_weighted import (  # noqa: E402
    FAR_WEIGHT,
    SLOPE_RIDGE_GRID,
    LocallyWeightedPolicy,
    fit_receptive_fields,
    kmeans_receptive_fields,
    normal_equations,
)
from lwcpl_cli.robots import load_robot  # noqa: E402
from lwcpl_cli.synth.ground_truth_policy import true_policy  # noqa: E402
from lwcpl_cli.synth.protocol import ProtocolConfig, observe, simulate_protocol  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
BEFORE = {"slope_ridge": 0.0, "prior_weight": 0.0, "ridge_target": "zero", "ridge": 1e-8, "width": 2.0, "min_weight": 0.7,
          "posture_prior": "zero", "context_radius": "measured"}
#: name -> LocallyWeightedPolicy parameters ("default" is whatever the library's defaults are)
VARIANTS: dict[str, dict[str, Any]] = {
    "before": BEFORE,
    "default": {},
    # the library's default from the second to the fourth session (the figures of those sessions' "default" rows)
    "old default (slope 1e-5 zero prior)": {"slope_ridge": 1e-5, "posture_prior": "zero", "context_radius": "measured"},
    "prior 0.01": {**BEFORE, "prior_weight": 0.01},
    "global only": {**BEFORE, "prior_weight": 1e6},
    "ridge→global 1e-2": {**BEFORE, "ridge_target": "global", "ridge": 1e-2},
    "ridge 1e-3": {**BEFORE, "ridge": 1e-3},
    "ridge 1e-1": {**BEFORE, "ridge": 1e-1},
    "width 1.5": {**BEFORE, "width": 1.5},
    "width 3": {**BEFORE, "width": 3.0},
    "min weight 0.9": {**BEFORE, "min_weight": 0.9},
    "slope 1e-6": {**BEFORE, "slope_ridge": 1e-6},
    "slope 1e-5": {**BEFORE, "slope_ridge": 1e-5},
    "slope 1e-4": {**BEFORE, "slope_ridge": 1e-4},
    "slope 1e-3": {**BEFORE, "slope_ridge": 1e-3},
    "slope 1e-5 + prior 0.01": {**BEFORE, "slope_ridge": 1e-5, "prior_weight": 0.01},
    "slope 1e-5 + ridge→global 1e-2": {**BEFORE, "slope_ridge": 1e-5, "ridge_target": "global", "ridge": 1e-2},
    # both ridges of each local model pull towards the global model, whose posture gains are pulled to zero
    "slope 1e-6 → global": {**BEFORE, "slope_ridge": 1e-6, "ridge_target": "global"},
    "slope 1e-5 → global": {**BEFORE, "slope_ridge": 1e-5, "ridge_target": "global"},
    "slope 1e-4 → global": {**BEFORE, "slope_ridge": 1e-4, "ridge_target": "global"},
    # the posture-gain ridge chosen in every fit among SLOPE_RIDGE_GRID by leave-one-orientation-out
    # on the fit's own training orientations (fit-policy --choose-slope-ridge), towards the global model
    "slope chosen by LOO": {"choose_slope_ridge": True},
    # third session, on top of the default: receptive fields by k-means (max_models centres, not grown) with
    # widths from the data (`width` × each cluster's spread per joint, or width / 2 × the nearest-centre distance);
    # 50 centres, the protocol parts' max_models (the growth reaches 27 on sample_logs, 32–50 in the protocol)
    "kmeans spread": {"placement": "kmeans-spread", "width": 2.0, "max_models": 50},
    "kmeans spread ×1": {"placement": "kmeans-spread", "width": 1.0, "max_models": 50},
    "kmeans nearest": {"placement": "kmeans-nearest", "width": 2.0, "max_models": 50},
    "kmeans nearest ×1": {"placement": "kmeans-nearest", "width": 1.0, "max_models": 50},
    # a ridge per local model: relative ridge × median(Σw) / Σw_m, or the least that bounds λ_min / λ_max
    "ridge/count 1e-4": {"ridge_per_model": "count", "ridge": 1e-4},
    "ridge/count 1e-3": {"ridge_per_model": "count", "ridge": 1e-3},
    "ridge/count 1e-2": {"ridge_per_model": "count", "ridge": 1e-2},
    "ridge/cond 1e-6": {"ridge_per_model": "condition", "ridge": 1e-6},
    "ridge/cond 1e-5": {"ridge_per_model": "condition", "ridge": 1e-5},
    "ridge/cond 1e-4": {"ridge_per_model": "condition", "ridge": 1e-4},
    # fourth session, on top of the default: the wiping regressors learn how the context radius enters
    # (wiping → wiping-radius, wiping-tilt → wiping-tilt-radius: Ψ_κ = [c⊥, c(1 − r/‖c‖), −c/‖c‖, −c r/‖c‖],
    # r_eff = r₀ + α r); linear regressors unchanged. "+ γ ridge": γ, the gain on r, also under the posture-gain
    # ridge (slope_columns(radius_gain=True), patched in for this variant only: not a library option)
    "learnt radius": {"learn_radius": True},
    "learnt radius + γ ridge": {"learn_radius": True, "ridge_radius_gain": True},
    # the smallest variant: only a radius offset learnt, α = 1 (Ψ_κ = [c⊥, c(1 − r/‖c‖), −c/‖c‖], r_eff = r + β/k),
    # so a commanded radius still counts; registered here (wiping-offset, wiping-tilt-offset), not a library family
    "learnt offset": {"learn_radius": "offset"},
    # fifth session: the global model's posture gains pulled towards −g·I, g fitted on the same data (the
    # restricted model "pull towards one rest posture at one rate"), instead of towards zero; each local
    # model's gains towards the global model's as before, by the posture-gain ridge
    **{f"pull prior slope {c}": {"posture_prior": "pull", "slope_ridge": float(c)}
       for c in ("1e-5", "1e-4", "1e-3", "1e-2", "3e-2", "1e-1")},
    **{f"zero prior slope {c}": {"posture_prior": "zero", "slope_ridge": float(c)} for c in ("1e-2", "1e-1")},
    # eighth session: the pull prior, and each local model keeps the restricted model's gains −g·I in the
    # output directions its own data hide (posture_prior="pull-hidden", locally_weighted.Observability); the
    # posture-gain ridge (1e-5) as the default's; the default since then ("slope chosen by LOO" is on top of it)
    "pull-hidden": {"posture_prior": "pull-hidden"},
    # ninth session: each training circle's context radius estimated (context_radius="latent", the default
    # since then); this row is the eighth session's default, the radii taken as measured
    "measured radius": {"context_radius": "measured"},
}
FIELD_KEYS = ("width", "min_weight", "placement")
#: variant keys that are not LocallyWeightedPolicy parameters
OWN_KEYS = ("choose_slope_ridge", "learn_radius", "ridge_radius_gain")
STEPS = 600  # protocol replays: 12 s at 50 Hz  # parameters that change the receptive fields


class TruePolicy:
    """The generator's π, with the predict() signature of a learned policy (a reference replay)."""

    def __init__(self, robot: Any, params: Any, fields: Any) -> None:
        self.robot, self.params, self.fields_ = robot, params, fields

    def predict(self, q: Any, context: Any = None, *, centre: Any = None, radius: Any = None, states: Any = None) -> Any:
        q = np.atleast_2d(q)
        st = states if states is not None else tool_states(self.robot, q)
        return true_policy(st, q, centre, radius, self.robot.lower, self.robot.upper, self.params)


class SplitPolicy:
    """π̃'s circle term (Ψ's head columns) and its posture term, one of them swapped for the true π's:
    ``learnt="circle"`` replays the learned circle term with the true posture term, ``"posture"`` the other way."""

    def __init__(self, learned: Any, params: Any, learnt: str) -> None:
        self.learned, self.params, self.learnt = learned, params, learnt
        self.robot, self.fields_ = learned.robot, learned.fields_

    def predict(self, q: Any, context: Any = None, *, centre: Any = None, radius: Any = None, states: Any = None) -> Any:
        from lwcpl_cli.synth.ground_truth_policy import circle_centre_in_tool, kappa, plane_jacobian, tilt_plane_jacobian
        from lwcpl_cli.synth.surface import pinv_rows

        q = np.atleast_2d(q)
        st = states if states is not None else tool_states(self.robot, q)
        fac = self.learned._psi_factors(q, centre, radius, None, st)
        w = self.fields_.weights(q)
        mix = (w / np.maximum(w.sum(axis=1, keepdims=True), 1e-300)) @ self.learned.params_
        h = fac.head.shape[2]
        circle_hat = np.einsum("knh,kh->kn", fac.head, mix[:, :h])
        post_hat = fac.apply(mix) - circle_hat
        jac = (tilt_plane_jacobian if self.params.hold_tilt else plane_jacobian)(st)
        circle = np.einsum("kij,kj->ki", pinv_rows(jac)[:, :, :2],
                           kappa(circle_centre_in_tool(st, centre), radius, self.params))
        post = true_policy(st, q, centre, radius, self.robot.lower, self.robot.upper, self.params) - circle
        return circle_hat + post if self.learnt == "circle" else circle + post_hat


def replay_figures(robot: Any, policy: Any, W: Any, q0: Any, centre: Any, normal: Any, radius: float, steps: int,
                   dt: float, phi_b: str = "flat", radii: bool = False) -> Any:
    """(median radius error over the last three quarters, share of the replay inside the fields[, radii])."""
    rep = reproduce(robot, policy, W, q0, centre=centre, radius=radius, steps=steps, dt=dt, phi_b=phi_b)
    p = tool_states(robot, rep).position - centre
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    r = np.linalg.norm(p - np.outer(p @ n, n), axis=1)
    out = (float(np.median(r[steps // 4 :]) / radius - 1.0), float(np.mean(policy.fields_.support(rep) >= FAR_WEIGHT)))
    return (*out, r) if radii else out


# --- part 1: sample_logs ---------------------------------------------------------------


def sample_constraints(robot: Any, path: str | None) -> Any:
    if path:
        from lwcpl_cli.artifacts.constraints import read_constraints

        return read_constraints(path)
    from lwcpl_cli.ingest.log_ingest import IngestOptions, ingest_logs

    logs = sorted((ROOT / "sample_logs").glob("*.mcap"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds, _ = ingest_logs(logs, robot, IngestOptions())
        return estimate_dataset(ds, robot=robot)


def _demo_replay(robot: Any, policy: Any, cs: Any, name: str, context: float | None = None) -> tuple[float, float]:
    """The report's replay figures of demo ``name``; ``context``: the radius given to the policy (default: the
    ingest circle's, as the report does); the error is always against the ingest circle's (the demonstrated) radius."""
    d = next(x for x in cs.demos if x.name == name)
    dt = float(np.median(np.diff(d.t)))
    k = min(600, d.q.shape[0])
    if context is None:
        return replay_figures(robot, policy, d.estimate.W, d.q[0], d.circle.centre, d.circle.normal, d.circle.radius, k,
                              dt, cs.phi_b)
    e, inside = replay_figures(robot, policy, d.estimate.W, d.q[0], d.circle.centre, d.circle.normal, context, k, dt,
                               cs.phi_b)
    return (1.0 + e) * context / d.circle.radius - 1.0, inside


def _regressors(reg: str, params: dict[str, Any]) -> str:
    """The regressors a variant fits in place of ``reg``: the radius-learning family of a wiping one."""
    learn = params.get("learn_radius")
    if not learn or not reg.startswith("wiping"):
        return reg
    if learn == "offset":
        _register_offset_family()
        return f"{reg}-offset"
    return f"{reg}-radius"


def _register_offset_family() -> None:
    """wiping-offset / wiping-tilt-offset: the radius family without its γ column (α = 1), registered in
    this process when variant ``learnt offset`` is fitted (never at import: the library's tables stay its own)."""
    from lwcpl_cli import regressors as R

    def kappa_offset(c_rho: Any, radius: Any) -> Any:
        return R.kappa_radius_psi(c_rho, radius)[:, :, :3]

    for name, build in (("wiping-offset", R._plane_factors), ("wiping-tilt-offset", R._tilt_factors)):
        factors = functools.partial(build, kappa=kappa_offset)
        R.PSI_FACTORS[name] = factors
        R.PSI[name] = lambda f, factors=factors: factors(f).dense()
        R.CIRCLE_COLUMNS[name] = 3


@contextlib.contextmanager
def _radius_gain(params: dict[str, Any]) -> Iterator[None]:
    """With ``ridge_radius_gain``: the posture-gain ridge also on γ, the radius family's gain on r."""
    if not params.get("ridge_radius_gain"):
        yield
        return
    plain = LW.slope_columns
    LW.slope_columns = functools.partial(plain, radius_gain=True)  # type: ignore[assignment]
    try:
        yield
    finally:
        LW.slope_columns = plain


def _fit(cs: Any, robot: Any, exclude: list[str], params: dict[str, Any]) -> Any:
    kw = {k: v for k, v in params.items() if k not in OWN_KEYS or k == "choose_slope_ridge"}
    if params.get("learn_radius"):
        kw["regressors"] = _regressors("wiping-tilt", params)  # fit_policy's default, as `lwcpl pipeline`'s
    with warnings.catch_warnings(), _radius_gain(params):
        warnings.simplefilter("ignore")
        return fit_policy(cs, exclude=exclude, robot=robot, **kw).policy


def part_sample(robot: Any, cs: Any, variants: list[str], loo: bool) -> None:
    from lwcpl_cli.artifacts.truth import read_truth
    from lwcpl_cli.synth.truth import derive_truth
    from lwcpl_cli.synth.human import HumanConfig

    truth = derive_truth(read_truth(ROOT / "sample_logs" / "truth.h5"))
    held, shown = "wipe_12", ("wipe_01", "wipe_02")
    train = [n for n in cs.names() if n != held]
    print("\n## 1. sample_logs: kinematic reproduction (policy fitted without wipe_12)\n")
    ref = TruePolicy(robot, HumanConfig().params, _fit(cs, robot, [held], {}).fields_)
    asked = {n: float(truth.demos[n].circle_radius) for n in cs.names()}
    for label, ctx in (("the ingest circle's radius as the context, as the report gives the learned policy", False),
                       ("the radius the demonstrator was asked for (sample_logs/truth.h5) as the context", True)):
        figs = [_demo_replay(robot, ref, cs, n, asked[n] if ctx else None) for n in (held, *shown)]
        print(f"reference, the true π replayed alike with {label}: "
              + ", ".join(f"{n} {100 * e:+.1f} %" for n, (e, _) in zip((held, *shown), figs, strict=True)))
        if loo:
            errs = [_demo_replay(robot, ref, cs, n, asked[n] if ctx else None)[0] for n in train]
            print(f"  LOO: {sum(abs(e) <= 0.1 for e in errs)}/{len(errs)} within ±10 %, median |error| "
                  f"{100 * np.median(np.abs(errs)):.1f} %")
    print("\n| variant | wipe_12 radius error | wipe_12 inside fields | wipe_12 nUPE | wipe_01 / wipe_02 radius error "
          "| the same given their estimated radii, as the report does (latent context radius) "
          "| LOO (11 training orientations): within ±10 % / inside all replay / both / median abs error | CPU s |")
    print("|---|---|---|---|---|---|---|---|")
    for v in variants:
        t0 = time.process_time()
        params = VARIANTS[v]
        pol = _fit(cs, robot, [held], params)
        e12, in12 = _demo_replay(robot, pol, cs, held)
        d12 = next(x for x in cs.demos if x.name == held)
        m = truth_metrics(**_truth_args(truth, d12, pol))
        tr = [_demo_replay(robot, pol, cs, n)[0] for n in shown]
        circles = {x.name: x.circle for x in cs.demos}
        given = [_demo_replay(robot, pol, cs, n, pol.latent_radius(circles[n].centre, circles[n].radius))[0]
                 if len(pol.context_radii_) else e for n, e in zip(shown, tr, strict=True)]
        loo_s = "–"
        if loo:
            res = [_demo_replay(robot, _fit(cs, robot, [held, j], params), cs, j) for j in train]
            within = sum(abs(e) <= 0.1 for e, _ in res)
            inside = sum(i >= 1.0 for _, i in res)
            both = sum(abs(e) <= 0.1 and i >= 1.0 for e, i in res)
            loo_s = (f"{within}/{len(res)} / {inside}/{len(res)} / **{both}/{len(res)}** / "
                     f"{100 * np.median([abs(e) for e, _ in res]):.1f} %")
        print(f"| {v} | {100 * e12:+.1f} % | {100 * in12:.0f} % | {m['nUPE']:.4f} | "
              f"{100 * tr[0]:+.1f} % / {100 * tr[1]:+.1f} % | {100 * given[0]:+.1f} % / {100 * given[1]:+.1f} % | {loo_s} | {time.process_time() - t0:.0f} |", flush=True)


def _truth_args(truth: Any, d: Any, pol: Any) -> dict[str, Any]:
    t = truth_at(truth, d)
    pi_hat = pol.predict(d.q, centre=d.circle.centre, radius=d.circle.radius)
    return {"pi": t["pi"], "ns": t["ns"], "projectors": t["N"], "pi_hat": pi_hat}


# --- parts 2 and 3: the benchmark protocol -----------------------------------------------


#: the benchmark's seed (0); ``--trial-seed`` sets another for validation data
TRIAL_SEED = [0]
#: the protocol's layout ("split", the benchmark's); ``--layout shared`` runs every orientation from every start
LAYOUT = ["split"]


def protocol_trial(robot: Any, trial: int, nc: int = 8) -> dict[str, Any]:
    """The benchmark's Table I data of one trial at ``nc`` (same seeds, same split)."""
    seed = T.trial_seed(TRIAL_SEED[0], trial, nc)
    truth = simulate_protocol(robot, ProtocolConfig(orientations=nc, layout=LAYOUT[0]), seed)
    ds = observe(truth, 0.0, seed)
    train_names, test_names = T.split_orientations(list(truth.demos), np.random.default_rng(seed))
    train = T.training_data(robot, ds, train_names, "closed-form")
    return {"seed": seed, "truth": truth, "ds": ds, "train": train, "states": tool_states(robot, train.q),
            "test": T.held_out_truth(truth, test_names), "test_names": test_names}


def _policy(robot: Any, method: str, reg: str, params: dict[str, Any], fields: Any, seed: int, tr: Any, states: Any) -> Any:
    kw = {"max_models": 50, **{k: v for k, v in params.items() if k not in (*FIELD_KEYS, *OWN_KEYS)}}
    pol = LocallyWeightedPolicy(robot, method=method, regressors=_regressors(reg, params), fields=fields, seed=seed, **kw)
    y = tr.u if method == "dpl" else tr.ns
    proj = tr.N if method == "lwcpl" else None
    with warnings.catch_warnings(), _radius_gain(params):
        warnings.simplefilter("ignore")
        if params.get("choose_slope_ridge"):  # leave-one-orientation-out on the training orientations
            pol.choose_slope_ridge(tr.q, y, proj, tr.groups, centre=tr.centre, radius=tr.radius, states=states)
        return pol.fit(tr.q, y, proj, centre=tr.centre, radius=tr.radius, states=states)


def _fields(params: dict[str, Any], q: Any, seed: int) -> Any:
    placement = params.get("placement", "grow")
    if placement != "grow":
        return kmeans_receptive_fields(q, models=50, widths=placement.split("-")[1], width=params.get("width", 2.0),
                                       seed=seed)
    return fit_receptive_fields(q, min_weight=params.get("min_weight", 0.7), width=params.get("width", 2.0),
                                max_models=50, seed=seed)


def protocol_replays(robot: Any, policy: Any, demo: Any, W: Any, points: int) -> list[tuple[float, float]]:
    """(radius error against the demonstrated radius, share inside the fields) of every trajectory of ``demo``.

    Each trajectory (``points`` samples from its own random start) is replayed from its first state
    for its own length at the demonstration's rate, under the held-out demonstration's estimated
    constraint, with joint speeds clipped at that trajectory's largest demonstrated speed (the
    protocol's rollout has no clip: the true π then replays its demonstration to 1e-14). The error is
    the median radius of the replay over its last three quarters against the demonstration's own
    median radius over the same samples."""
    c, r0 = demo.circle.centre, demo.circle.radius
    n = np.asarray(demo.circle.normal, float) / np.linalg.norm(demo.circle.normal)

    def radius(q: Any) -> Any:
        p = tool_states(robot, q).position - c
        return np.linalg.norm(p - np.outer(p @ n, n), axis=1)

    dt = float(demo.t[1] - demo.t[0])
    out = []
    for lo in range(0, demo.q.shape[0] - points + 1, points):
        seg = slice(lo, lo + points)
        top = float(np.abs(demo.u[seg]).max())
        rep = reproduce(robot, policy, W, demo.q[lo], centre=c, radius=r0, steps=points, dt=dt, max_speed=top)
        shown = float(np.median(radius(demo.q[seg])[points // 4 :]))
        out.append((float(np.median(radius(rep)[points // 4 :])) / shown - 1.0,
                    float(np.mean(policy.fields_.support(rep) >= FAR_WEIGHT))))
    return out


def part_protocol(robot: Any, data: list[dict[str, Any]], variants: list[str]) -> None:
    points = ProtocolConfig().points
    print(f"\n## 2. benchmark protocol, Nc = 8, {len(data)} trials: the held-out orientation replayed kinematically\n")
    print(f"Each of the held-out orientation's trajectories ({points} samples at 50 Hz from its own start) replayed "
          "from its start for its length under the orientation's closed-form constraint, joint speeds clipped at "
          "the trajectory's largest demonstrated speed; radius error = median replayed radius / median demonstrated "
          "radius − 1 over the last three quarters. A trial is within ±10 % when all its trajectories are. "
          "'old measure': 12 s from the first start against the commanded r = 5 cm (what the protocol's true π "
          "under its constraint does not wipe: its demonstrations run at 0.7–6.6 r).")
    replays = []
    for d in data:
        name = d["test_names"][0]
        demo = d["ds"].demo(name)
        est = estimate_constraint(robot, demo.q, demo.u, check=False, name=name)
        replays.append((demo, est.W))
    print("\n| variant | trials within ±10 % (all trajectories) | trajectories within ±10 % | trials inside the fields "
          "all along | worst radius error per trial (%) | old measure: trials within ±10 % of r | CPU s |")
    print("|---|---|---|---|---|---|---|")
    rows: list[tuple[str, Any]] = [("true π (reference)", None), *((v, VARIANTS[v]) for v in variants)]
    for v, params in rows:
        t0 = time.process_time()
        worst, traj, ins, old = [], [], [], []
        for d, (demo, W) in zip(data, replays, strict=True):
            tr = d["train"]
            fields = _fields(params or {}, tr.q, d["seed"])
            pol = (TruePolicy(robot, ProtocolConfig().params, fields) if params is None
                   else _policy(robot, "lwcpl", "wiping", params, fields, d["seed"], tr, d["states"]))
            res = protocol_replays(robot, pol, demo, W, points)
            errs = [e for e, _ in res]
            traj += errs
            worst.append(max(errs, key=abs))
            ins.append(min(i for _, i in res))
            old.append(replay_figures(robot, pol, W, demo.q[0], demo.circle.centre, demo.circle.normal,
                                      demo.circle.radius, STEPS, 0.02)[0])
        print(f"| {v} | {sum(abs(e) <= 0.1 for e in worst)}/{len(worst)} | {sum(abs(e) <= 0.1 for e in traj)}/{len(traj)} | "
              f"{sum(i >= 1.0 for i in ins)}/{len(ins)} | {' '.join(f'{100 * e:+.1f}' for e in worst)} | "
              f"{sum(abs(e) <= 0.1 for e in old)}/{len(old)} | {time.process_time() - t0:.0f} |", flush=True)


def part_protocol_split(robot: Any, data: list[dict[str, Any]], variants: list[str]) -> None:
    """Part 2's replays with one of π̃'s two terms (circle, posture) replaced by the true π's: which term
    the held-out misses come from; then, per trial, what the learned posture term does on the test states."""
    points, params = ProtocolConfig().points, ProtocolConfig().params
    print(f"\n## 2d. benchmark protocol, part 2's replays with π̃'s circle or posture term swapped for the true one "
          f"({len(data)} trials)\n")
    print("| variant | replayed | trials within ±10 % | trajectories within ±10 % | worst radius error per trial (%) |")
    print("|---|---|---|---|---|")
    modes = (("π̃", None), ("learnt circle + true posture", "circle"), ("true circle + learnt posture", "posture"))
    per_trial: dict[str, list[str]] = {}
    for v in variants:
        pols = [_policy(robot, "lwcpl", "wiping", VARIANTS[v], _fields(VARIANTS[v], d["train"].q, d["seed"]), d["seed"],
                        d["train"], d["states"]) for d in data]
        worst_of: dict[str, list[float]] = {}
        for label, mode in modes:
            worst, traj = [], []
            for d, pol in zip(data, pols, strict=True):
                demo = d["ds"].demo(d["test_names"][0])
                W = estimate_constraint(robot, demo.q, demo.u, check=False, name=demo.name).W
                errs = [e for e, _ in protocol_replays(robot, pol if mode is None else SplitPolicy(pol, params, mode),
                                                       demo, W, points)]
                traj += errs
                worst.append(max(errs, key=abs))
            worst_of[label] = worst
            print(f"| {v} | {label} | {sum(abs(e) <= 0.1 for e in worst)}/{len(worst)} | "
                  f"{sum(abs(e) <= 0.1 for e in traj)}/{len(traj)} | {' '.join(f'{100 * e:+.1f}' for e in worst)} |", flush=True)
        per_trial[v] = [f"| {v} | {t} | " + " / ".join(f"{100 * worst_of[label][t]:+.1f}" for label, _ in modes)
                        + " | " + _posture_on_test(robot, pol, d, params) + " |"
                        for t, (d, pol) in enumerate(zip(data, pols, strict=True))]
    print("\nPer trial: worst radius error (%) of π̃ / learnt circle + true posture / true circle + learnt posture; the "
          "learned posture term's error on the test orientation's states (true circle term beside it): its nCPE "
          "‖Ñ(π̃ − π)‖² / ‖Ñπ‖², the tool-plane velocity it adds along c_ρ/‖c_ρ‖ (towards the circle's centre: "
          "the circle shrinks), mean over the samples / median tool-plane speed of Ñπ, the median of the largest "
          "|q − home| / posture_scale (the true pull's tanh saturates beyond 1) and the median largest field weight\n")
    print("| variant | trial | worst error π̃ / circle learnt / posture learnt | posture nCPE | radial push | saturation | field weight |")
    print("|---|---|---|---|---|---|---|")
    for rows in per_trial.values():
        print("\n".join(rows), flush=True)


def _posture_on_test(robot: Any, pol: Any, d: dict[str, Any], params: Any) -> str:
    """The learned posture term on the trial's test states: nCPE, radial push, saturation, field weight (cells)."""
    from lwcpl_cli.regressors import circle_in_tool_plane, tool_plane_jacobian

    test = d["test"]
    st = tool_states(robot, test["q"])
    e = SplitPolicy(pol, params, "posture").predict(test["q"], centre=test["centre"], radius=test["radius"], states=st)
    ns_e = np.einsum("kij,kj->ki", test["N"], e - test["pi"])
    ns_pi = np.einsum("kij,kj->ki", test["N"], test["pi"])
    jac = tool_plane_jacobian(st)
    c = circle_in_tool_plane(st, test["centre"])
    radial = np.einsum("kan,kn,ka->k", jac, ns_e, c / np.linalg.norm(c, axis=1, keepdims=True))
    speed = np.median(np.linalg.norm(np.einsum("kan,kn->ka", jac, ns_pi), axis=1))
    sat = np.abs(test["q"] - np.asarray(params.home)).max(axis=1) / params.posture_scale
    return (f"{np.sum(ns_e**2) / np.sum(ns_pi**2):.4f} | {np.mean(radial) / speed:+.3f} | {np.median(sat):.2f} | "
            f"{np.median(pol.fields_.weights(test['q']).max(axis=1)):.2f}")


def part_protocol_why(robot: Any, data: list[dict[str, Any]]) -> None:
    """Why the old protocol measure failed the true π: per trial, the held-out orientation's demonstrated
    radii, where the true π's long replay settles, and what the 1.5 rad/s clip does to its replays."""
    points = ProtocolConfig().points
    print(f"\n## 2c. benchmark protocol, the true π's replays of the held-out orientation ({len(data)} trials)\n")
    print("| trial | demonstrated radius / r per trajectory | 60-s replay from the first start: median radius / r over "
          "its last 20 s | worst radius error of the trajectory replays with the 1.5 rad/s clip / with the demonstrated "
          "speeds | largest demonstrated joint speed, rad/s |")
    print("|---|---|---|---|---|")
    for t, d in enumerate(data):
        name = d["test_names"][0]
        demo = d["ds"].demo(name)
        W = estimate_constraint(robot, demo.q, demo.u, check=False, name=name).W
        truth = TruePolicy(robot, ProtocolConfig().params, _fields({}, d["train"].q, d["seed"]))
        c, r0 = demo.circle.centre, demo.circle.radius
        n = np.asarray(demo.circle.normal, float) / np.linalg.norm(demo.circle.normal)

        def radius(q: Any) -> Any:
            p = tool_states(robot, q).position - c  # noqa: B023  (used within this iteration only)
            return np.linalg.norm(p - np.outer(p @ n, n), axis=1)  # noqa: B023

        shown = [float(np.median(radius(demo.q[lo : lo + points])[points // 4 :])) / r0
                 for lo in range(0, demo.q.shape[0] - points + 1, points)]
        long = reproduce(robot, truth, W, demo.q[0], centre=c, radius=r0, steps=3000, dt=0.02)
        clipped = []
        for lo in range(0, demo.q.shape[0] - points + 1, points):
            rep = reproduce(robot, truth, W, demo.q[lo], centre=c, radius=r0, steps=points, dt=0.02, max_speed=1.5)
            clipped.append(float(np.median(radius(rep)[points // 4 :])) / (shown[lo // points] * r0) - 1.0)
        exact = [e for e, _ in protocol_replays(robot, truth, demo, W, points)]
        print(f"| {t} | {' '.join(f'{x:.2f}' for x in shown)} | {np.median(radius(long)[2000:]) / r0:.2f} | "
              f"{100 * max(clipped, key=abs):+.1f} % / {100 * max(exact, key=abs):+.1e} % | "
              f"{np.abs(demo.u).max():.2f} |", flush=True)


def part_protocol_loo(robot: Any, data: list[dict[str, Any]], variants: list[str]) -> None:
    """Part 2's measure as a selection figure that never sees the test orientation: in every trial each
    training orientation is held out in turn (fields and policy fitted on the other training ones)."""
    points = ProtocolConfig().points
    print(f"\n## 2b. benchmark protocol, leave-one-orientation-out on the training orientations ({len(data)} trials × 7)\n")
    print("| variant | orientations within ±10 % (all trajectories) | trajectories within ±10 % | median abs error | CPU s |")
    print("|---|---|---|---|---|")
    held: list[list[tuple[Any, Any, Any, Any]]] = []
    for d in data:
        names = list(d["train"].names)
        rows = []
        for j in names:
            others = [n for n in names if n != j]
            sub = T.training_data(robot, d["ds"], others, "closed-form")
            demo = d["ds"].demo(j)
            W = estimate_constraint(robot, demo.q, demo.u, check=False, name=j).W
            rows.append((sub, tool_states(robot, sub.q), demo, W))
        held.append(rows)
    rows_v: list[tuple[str, Any]] = [("true π (reference)", None), *((v, VARIANTS[v]) for v in variants)]
    for v, params in rows_v:
        t0 = time.process_time()
        worst, traj = [], []
        for d, rows in zip(data, held, strict=True):
            for sub, states, demo, W in rows:
                fields = _fields(params or {}, sub.q, d["seed"])
                pol = (TruePolicy(robot, ProtocolConfig().params, fields) if params is None
                       else _policy(robot, "lwcpl", "wiping", params, fields, d["seed"], sub, states))
                errs = [e for e, _ in protocol_replays(robot, pol, demo, W, points)]
                traj += errs
                worst.append(max(errs, key=abs))
        print(f"| {v} | {sum(abs(e) <= 0.1 for e in worst)}/{len(worst)} | {sum(abs(e) <= 0.1 for e in traj)}/{len(traj)} | "
              f"{100 * np.median(np.abs(traj)):.1f} % | {time.process_time() - t0:.0f} |", flush=True)


def part_table1(robot: Any, data: list[dict[str, Any]], variants: list[str], baselines: bool) -> None:
    print(f"\n## 3. Table I subset: Nc = 8, trials 0–{len(data) - 1} (units 10⁻²; benchmark's 100-trial figures in "
          "benchmarks/results/benchmark.md)\n")
    print("| variant | method | regressors | nUPE mean | nUPE median | nCPE mean | nCCE mean | CPU s |")
    print("|---|---|---|---|---|---|---|---|")
    methods = ("lwcpl", "lwccl", "dpl") if baselines else ("lwcpl",)
    for v in variants:
        params = VARIANTS[v]
        for reg in ("wiping", "linear"):
            for method in methods:
                t0 = time.process_time()
                rows = []
                for d in data:
                    tr, test = d["train"], d["test"]
                    fields = _fields(params, tr.q, d["seed"])
                    pol = _policy(robot, method, reg, params, fields, d["seed"], tr, d["states"])
                    pi_hat = pol.predict(test["q"], centre=test["centre"], radius=test["radius"])
                    rows.append(truth_metrics(test["pi"], test["ns"], test["N"], pi_hat))
                u = {k: np.array([r[k] for r in rows]) * 100 for k in ("nUPE", "nCPE", "nCCE")}
                print(f"| {v} | {method} | {reg} | {u['nUPE'].mean():.2f} | {np.median(u['nUPE']):.2f} | "
                      f"{u['nCPE'].mean():.2f} | {u['nCCE'].mean():.3f} | {time.process_time() - t0:.0f} |", flush=True)


def part_table1_loo(robot: Any, data: list[dict[str, Any]], regressors: str) -> None:
    """Per trial: the leave-one-orientation-out error of each posture-gain ridge of SLOPE_RIDGE_GRID on the
    training orientations (LocallyWeightedPolicy.slope_ridge_errors: each orientation's observed ns_ũ against
    Ñ π̃ of the models solved without it, same fields), the one chosen, and every one's test nUPE."""
    print(f"\n## 3b. Table I subset, LWCPL {regressors}: posture-gain ridge chosen per trial by leave-one-orientation-out "
          f"on the training orientations (grid {', '.join(f'{c:g}' for c in SLOPE_RIDGE_GRID)}; ridge target global)\n")
    print("| trial | LOO relative error per grid value | chosen | test nUPE per grid value (10⁻²) |")
    print("|---|---|---|---|")
    t0 = time.process_time()
    fixed: dict[float, list[float]] = {c: [] for c in SLOPE_RIDGE_GRID}
    auto = []
    for t, d in enumerate(data):
        tr, test = d["train"], d["test"]
        fields = _fields({}, tr.q, d["seed"])
        probe = LocallyWeightedPolicy(robot, method="lwcpl", regressors=regressors, max_models=50, fields=fields,
                                      seed=d["seed"])
        loo = probe.choose_slope_ridge(tr.q, tr.ns, tr.N, tr.groups, centre=tr.centre, radius=tr.radius,
                                       states=d["states"])
        for c in SLOPE_RIDGE_GRID:
            pol = _policy(robot, "lwcpl", regressors, {"slope_ridge": c}, fields, d["seed"], tr, d["states"])
            pi_hat = pol.predict(test["q"], centre=test["centre"], radius=test["radius"])
            fixed[c].append(100 * truth_metrics(test["pi"], test["ns"], test["N"], pi_hat)["nUPE"])
        auto.append(fixed[probe.slope_ridge][-1])
        print(f"| {t} | {' '.join(f'{loo[c]:.3g}' for c in SLOPE_RIDGE_GRID)} | {probe.slope_ridge:g} | "
              f"{' '.join(f'{fixed[c][-1]:.2f}' for c in SLOPE_RIDGE_GRID)} |", flush=True)
    print("\n| slope ridge | nUPE mean | nUPE median |\n|---|---|---|")
    for c in SLOPE_RIDGE_GRID:
        print(f"| {c:g} | {np.mean(fixed[c]):.2f} | {np.median(fixed[c]):.2f} |")
    print(f"| chosen by LOO | {np.mean(auto):.2f} | {np.median(auto):.2f} |\n\n"
          f"{time.process_time() - t0:.0f} s of CPU for this part")


#: the posture-gain ridges the pooled leave-one-orientation-out figure compares (part 3c)
POOLED_GRID = (0.0, 1e-5, 1e-4, 1e-3, 1e-2, 3e-2, 0.1, 0.3, 1.0)


def part_table1_loo_pooled(robot: Any, data: list[dict[str, Any]], regressors: str) -> None:
    """One setting for all fits, chosen on training orientations only: for each posture prior and
    posture-gain ridge, the leave-one-orientation-out error (as part 3b's, each training orientation's
    observed ns_ũ against Ñ π̃ of the models solved without it, the trial's own fields) summed over the
    trials; the trials' test nUPE beside it for the record."""
    print(f"\n## 3c. Table I subset, LWCPL {regressors}: posture prior and posture-gain ridge by the leave-one-"
          f"orientation-out error summed over {len(data)} trials (training orientations only)\n")
    print("| posture prior | slope ridge | summed LOO relative error | test nUPE mean | test nUPE median | CPU s |")
    print("|---|---|---|---|---|---|")
    for prior in ("zero", "pull"):
        loo = {c: 0.0 for c in POOLED_GRID}
        test_e: dict[float, list[float]] = {c: [] for c in POOLED_GRID}
        t0 = time.process_time()
        for d in data:
            tr, test = d["train"], d["test"]
            fields = _fields({}, tr.q, d["seed"])
            probe = LocallyWeightedPolicy(robot, method="lwcpl", regressors=regressors, max_models=50, fields=fields,
                                          seed=d["seed"], posture_prior=prior)
            errs = probe.slope_ridge_errors(tr.q, tr.ns, tr.N, tr.groups, POOLED_GRID, centre=tr.centre,
                                            radius=tr.radius, states=d["states"])
            for c in POOLED_GRID:
                loo[c] += errs[c]
                pol = _policy(robot, "lwcpl", regressors, {"slope_ridge": c, "posture_prior": prior}, fields, d["seed"],
                              tr, d["states"])
                pi_hat = pol.predict(test["q"], centre=test["centre"], radius=test["radius"])
                test_e[c].append(100 * truth_metrics(test["pi"], test["ns"], test["N"], pi_hat)["nUPE"])
        best = min(loo, key=lambda c: (loo[c], c))
        for c in POOLED_GRID:
            mark = " (least)" if c == best else ""
            print(f"| {prior} | {c:g}{mark} | {loo[c]:.4f} | {np.mean(test_e[c]):.2f} | {np.median(test_e[c]):.2f} | "
                  f"{time.process_time() - t0:.0f} |", flush=True)


#: part 5's fits: (label, method, which data): the learned one, then the references
FLOOR_FITS = (("LWCPL held out (Table I's cell)", "lwcpl", "train"),
              ("LWCPL in sample (every orientation)", "lwcpl", "every"),
              ("LWCPL on the test orientation alone", "lwcpl", "own"),
              ("π seen whole (DPL on the true π)", "dpl", "whole"))


def floor_data(robot: Any, d: dict[str, Any]) -> dict[str, Any]:
    """Part 5's training sets for one trial: ``train`` (the benchmark's), ``every`` orientation (the test one
    included), the test orientation's ``own`` data alone, and the training states with the true π (``whole``)."""
    import copy

    whole = copy.copy(d["train"])
    whole.u = np.concatenate([d["truth"].demos[n].pi for n in whole.names])
    return {"train": d["train"], "whole": whole,
            "every": T.training_data(robot, d["ds"], list(d["truth"].demos), "closed-form"),
            "own": T.training_data(robot, d["ds"], d["test_names"], "closed-form")}


def part_floor(robot: Any, trials: list[int], nc: int = 8) -> None:
    """References for Table I's cells, each scored on the held-out orientation against the truth: LWCPL
    fitted on every orientation, the test one included, or on the test orientation alone (generalising not
    asked of it), and the same regressors fitted on the true π seen whole (as DPL, no projection). Each
    fit grows its own fields on its own data, as Table I does."""
    print(f"\n## 5. Table I, Nc = {nc}: the learned fit and its references ({len(trials)} trials, layout "
          f"{LAYOUT[0]}, units 10⁻²)\n")
    print("| regressors | fit | nUPE mean / median | nCPE mean / median | trials with nCPE below the held-out fit's | CPU s |")
    print("|---|---|---|---|---|---|")
    data = [protocol_trial(robot, t, nc) for t in trials]
    sets = [floor_data(robot, d) for d in data]
    for reg in ("wiping", "linear"):
        held: Any = None
        for label, method, which in FLOOR_FITS:
            t0 = time.process_time()
            got = []
            for d, s in zip(data, sets, strict=True):
                tr, test = s[which], d["test"]
                states = d["states"] if which in ("train", "whole") else tool_states(robot, tr.q)
                pol = _policy(robot, method, reg, {}, _fields({}, tr.q, d["seed"]), d["seed"], tr, states)
                m = truth_metrics(test["pi"], test["ns"], test["N"],
                                  pol.predict(test["q"], centre=test["centre"], radius=test["radius"]))
                got.append((100 * m["nUPE"], 100 * m["nCPE"]))
            r = np.array(got)
            held = r if held is None else held
            below = "–" if r is held else f"{int((r[:, 1] < held[:, 1]).sum())}/{len(r)}"
            print(f"| {reg} | {label} | {r[:, 0].mean():.2f} / {np.median(r[:, 0]):.2f} | "
                  f"{r[:, 1].mean():.2f} / {np.median(r[:, 1]):.2f} | {below} | {time.process_time() - t0:.0f} |",
                  flush=True)


#: Table I's five worst LWCPL wiping trials at Nc = 8 (benchmark.json, 100 trials) and five others
TAIL_TRIALS = (87, 81, 88, 31, 6, 92, 0, 1, 4, 9)


def part_tail(robot: Any, trials: list[int]) -> None:
    """Where Table I's LWCPL wiping error lies on the test orientation, trial by trial (library defaults)."""
    from lwcpl_cli.metrics import nupe
    from lwcpl_cli.synth.ground_truth_policy import circle_centre_in_tool, kappa, plane_jacobian
    from lwcpl_cli.synth.surface import pinv_rows

    params = ProtocolConfig().params
    home = np.asarray(params.home)
    print("\n## 4. Table I's heavy tail: LWCPL wiping, Nc = 8, the benchmark's trials (units 10⁻² for nUPE)\n")
    print("nUPE with the learned circle term and the true posture term / the true circle term and the learned posture "
          "term; the test states' largest field weight (median / min); angle from the test surface's normal to the "
          "nearest training one; share of the error in the test constraint's row space; share carried by the 10 % "
          "worst samples; correlation of the per-sample error with the largest |q − home| / 0.3 (the posture pull's "
          "saturation) and with the field weight; median over the local models of λ_min / λ_max of the normal matrix\n")
    print("| trial | nUPE | learned circle + true posture | true circle + learned posture | field weight | angle ° "
          "| row space | worst 10 % | corr. saturation | corr. weight | λ_min/λ_max | models |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for t in trials:
        d = protocol_trial(robot, t)
        tr, test = d["train"], d["test"]
        fields = _fields({}, tr.q, d["seed"])
        pol = _policy(robot, "lwcpl", "wiping", {}, fields, d["seed"], tr, d["states"])
        st = tool_states(robot, test["q"])
        psi = pol._psi(test["q"], test["centre"], test["radius"], None, st)
        w = fields.weights(test["q"])
        mix = (w / w.sum(axis=1, keepdims=True)) @ pol.params_
        circ_hat = np.einsum("knp,kp->kn", psi[:, :, :2], mix[:, :2])
        post_hat = np.einsum("knp,kp->kn", psi[:, :, 2:], mix[:, 2:])
        circ = np.einsum("kij,kj->ki", pinv_rows(plane_jacobian(st)),
                         kappa(circle_centre_in_tool(st, test["centre"]), test["radius"], params))
        post = test["pi"] - circ
        e = circ_hat + post_hat - test["pi"]
        e_row = e - np.einsum("kij,kj->ki", test["N"], e)
        e2 = np.sum(e**2, axis=1)
        sat = np.abs(test["q"] - home).max(axis=1) / params.posture_scale
        normal = d["truth"].demos[d["test_names"][0]].surface_normal
        angle = min(np.degrees(np.arccos(min(1.0, abs(normal @ d["truth"].demos[n].surface_normal)))) for n in tr.names)
        r = np.matmul(tr.N, pol._psi(tr.q, tr.centre, tr.radius, None, d["states"]))
        ev = np.linalg.eigvalsh(normal_equations(r, tr.ns, fields.weights(tr.q))[0])
        sup = w.max(axis=1)
        print(f"| {t} | {100 * nupe(test['pi'], circ_hat + post_hat):.2f} | {100 * nupe(test['pi'], circ_hat + post):.2f} | "
              f"{100 * nupe(test['pi'], circ + post_hat):.2f} | {np.median(sup):.2f} / {sup.min():.2f} | {angle:.1f} | "
              f"{np.sum(e_row**2) / np.sum(e**2):.3f} | {np.sort(e2)[::-1][: e2.size // 10].sum() / e2.sum():.2f} | "
              f"{np.corrcoef(e2, sat)[0, 1]:+.2f} | {np.corrcoef(e2, sup)[0, 1]:+.2f} | "
              f"{np.median(ev[:, 0] / ev[:, -1]):.1e} | {fields.n_models} |", flush=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variants", default="before,default", help=f"comma list of: {', '.join(VARIANTS)}; or all")
    ap.add_argument("--parts", default="sample,protocol,table1", help="comma list of: sample, protocol, protocol-why (why the old measure failed the true π), protocol-split "
                    "(part 2 with π̃'s circle or posture term swapped for the true one), protocol-loo "
                    "(part 2's measure, leave-one-orientation-out on the training orientations), table1, table1-loo-wiping, "
                    "table1-loo-linear (the posture-gain ridge chosen per trial by leave-one-orientation-out), tail (Table I's "
                    "worst trials taken apart), table1-pooled-wiping, table1-pooled-linear (posture prior and ridge by the "
                    "leave-one-orientation-out error summed over the trials), floor (the fit to the true π seen whole, and LWCPL in sample, beside LWCPL's)")
    ap.add_argument("--trial-seed", type=int, default=0, help="the trials' base seed (0: the benchmark's own)")
    ap.add_argument("--layout", default="split", choices=("split", "shared"), help="the protocol's layout (split: the benchmark's)")
    ap.add_argument("--floor-trials", default="", help="part floor: the trials (default: 0 … --table1-trials − 1)")
    ap.add_argument("--floor-nc", default="8", help="part floor: comma list of orientation counts Nc (default 8)")
    ap.add_argument("--trials", type=int, default=10, help="protocol trials replayed (part 2)")
    ap.add_argument("--table1-trials", type=int, default=10, help="Table I trials (part 3)")
    ap.add_argument("--tail-trials", default=",".join(map(str, TAIL_TRIALS)), help="part tail: the trials to look at")
    ap.add_argument("--baselines", action="store_true", help="part 3: LWCCL and DPL too")
    ap.add_argument("--no-loo", action="store_true", help="part 1 without the leave-one-orientation-out selection figure")
    ap.add_argument("--constraints", help="sample_logs' constraints.h5 from a pipeline run (default: ingest and estimate)")
    args = ap.parse_args(argv)
    variants = list(VARIANTS) if args.variants == "all" else [v.strip() for v in args.variants.split(",")]
    unknown = [v for v in variants if v not in VARIANTS]
    if unknown:
        ap.error(f"unknown variants {unknown}; known: {', '.join(VARIANTS)}")
    parts = args.parts.split(",")
    robot = load_robot("iiwa")
    TRIAL_SEED[0] = args.trial_seed
    LAYOUT[0] = args.layout
    t0 = time.process_time()
    print(f"# bench_generalise: parts {', '.join(parts)}; trial seed {args.trial_seed}, layout {args.layout}; "
          f"variants {', '.join(variants)}; library defaults: "
          + ", ".join(f"{k}={v!r}" for k, v in _defaults().items()))
    if "sample" in parts:
        part_sample(robot, sample_constraints(robot, args.constraints), variants, not args.no_loo)
    n = max(args.trials if {"protocol", "protocol-loo", "protocol-why", "protocol-split"} & set(parts) else 0,
            args.table1_trials if {"table1", "table1-loo-wiping", "table1-loo-linear", "table1-pooled-wiping",
                                       "table1-pooled-linear"} & set(parts) else 0)
    data = [protocol_trial(robot, t) for t in range(n)]
    if "protocol" in parts:
        part_protocol(robot, data[: args.trials], variants)
    if "protocol-split" in parts:
        part_protocol_split(robot, data[: args.trials], variants)
    if "protocol-why" in parts:
        part_protocol_why(robot, data[: args.trials])
    if "protocol-loo" in parts:
        part_protocol_loo(robot, data[: args.trials], variants)
    if "table1" in parts:
        part_table1(robot, data[: args.table1_trials], variants, args.baselines)
    if "tail" in parts:
        part_tail(robot, [int(t) for t in args.tail_trials.split(",")])
    if "floor" in parts:
        for nc in (int(c) for c in args.floor_nc.split(",")):
            part_floor(robot, [int(t) for t in args.floor_trials.split(",")] if args.floor_trials
                       else list(range(args.table1_trials)), nc)
    for reg in ("wiping", "linear"):
        if f"table1-loo-{reg}" in parts:
            part_table1_loo(robot, data[: args.table1_trials], reg)
        if f"table1-pooled-{reg}" in parts:
            part_table1_loo_pooled(robot, data[: args.table1_trials], reg)
    print(f"\n{time.process_time() - t0:.0f} s of CPU in all")
    return 0


def _defaults() -> dict[str, Any]:
    import inspect

    sig = inspect.signature(LocallyWeightedPolicy.__init__)
    keys = ("width", "min_weight", "ridge", "ridge_target", "prior_weight", "slope_ridge", "placement", "ridge_per_model",
            "posture_prior")
    return {k: sig.parameters[k].default for k in keys if k in sig.parameters}


if __name__ == "__main__":
    sys.exit(main())
