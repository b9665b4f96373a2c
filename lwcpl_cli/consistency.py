"""Which training demonstrations' constraints agree with each other: a robust choice at fit time.

One wrong Ñ poisons the local models around its states, and the per-demonstration checks
(two halves, a rival normal, the Φ_A share) see one demonstration at a time: at 20 % Fig. 3
noise they pass a few normals ~90° off and flag right ones, whose loss costs the policy the
states only they cover. The demonstrations have one thing in common that no single one has:
one unconstrained policy π, of which each shows its own projection. A demonstration whose Ñ
is right is consistent with the policy learned from the others, ns_ũ ≈ Ñ π̃; one whose Ñ is
wrong is not, whatever its own data say.

:func:`choose` learns π̃ from the demonstrations the checks pass (the trusted ones) and scores
every demonstration by its projected residual

    ρ_d = Σ_k ‖ns_ũ,k − Ñ_k π̃(x_k)‖² / Σ_k ‖ns_ũ,k‖²      (over d's samples).

The bar is ``FACTOR`` × a reference ρ of the trusted ones (at least ``FLOOR``), compared like
with like:

- A flagged demonstration's ρ is out of sample (π̃ was learned without it), so its reference
  is the trusted ones' median *leave-one-out* ρ: each trusted one scored by the π̃ the other
  trusted ones teach. Their in-sample ρ is lower by construction (π̃ fitted their own noise
  too), and a right Ñ just above 3× it was left out (seed-0 trial 46 at 20 %: 3.85×). A
  flagged demonstration below the bar is learned from (its Ñ agrees with the others'). The
  leave-one-out fits (one per trusted demonstration) run only when some demonstration is flagged.
- A trusted one's ρ is in sample, so whether any trusted one is above the bar is asked of the
  trusted ones' median in-sample ρ. One above it may be a wrong Ñ or the neighbour of one (a
  wrong Ñ in the fit bends π̃ around its states), so the trusted ones are left out one at a
  time, and the one whose absence lowers the others' mean ρ most is dropped when it is itself
  above the bar of the policy the others teach. That last comparison (its out-of-sample ρ
  against the others' in-sample median) is left as it was: it errs towards dropping, which is
  the safe side for a demonstration the fit already suspects (a wrong Ñ kept poisons the
  policy; a right one lost costs only its states), and a leave-one-out reference there would
  cost a fit per pair of trusted demonstrations.

A flagged demonstration above the bar is not yet lost: ρ mixes "Ñ is wrong" with "π̃
extrapolates poorly to this demonstration's postures", and the second is no fault of its Ñ.
What its checks flagged is a choice its own data could not make: its halves found another
normal, or another basin explains the data nearly as well (the surface model's
``alternatives``, :func:`lwcpl_cli.constraint_models.alternative_normals`). The policy the
trusted ones teach makes that choice: the demonstration is scored with Ñ from each other
normal too (:func:`alternative_residuals`; the same π̃, so its extrapolation error is common to
every candidate), and it is taken back when every one of them is more than ``FACTOR`` × its
own ρ, the same factor that tells a consistent demonstration from an inconsistent one. A
wrong Ñ whose halves or rival found the right normal loses that comparison (the right one
fits the others' policy better); a right one whose half fell into another basin wins it.
Measured on the Fig. 3 protocol with seed 1 (50 trials × 11 training orientations; the
benchmark's seed 0 was not used to choose it): at 20 % noise the flagged right normals taken
back 38 → 41 of 44, the flagged wrong ones (max|Ñ − N| > 0.1) kept 0 → 0 of 4; at 10 %, 6 of 6
as before; at 0 % none is flagged. Why right normals are flagged there: a 300-sample
orientation is two trajectories, and both approaches (where e, hence the P-controllers, vary)
fall into the even blocks of the interleaved halves; the odd half holds only wiping, where
the true normal's rows are noise around a constant (unexplained share 2.16 of 3, median), so
that half's fit slides into another basin (halves 60-90° apart).

It is robust fitting on the training data alone, as a RANSAC consensus set is: no ground
truth, no held-out data.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

import numpy as np
from numpy.typing import NDArray

from lwcpl_cli.constraint_models import kept_alternatives, surface_a
from lwcpl_cli.constraints import ConstraintEstimate, null_space_projectors
from lwcpl_cli.kinematics import ToolStates
from lwcpl_cli.regressors import constraint_regressors

Array = NDArray[np.float64]
P = TypeVar("P")

#: a demonstration is consistent when its ρ is at most FACTOR × the trusted ones' median ρ,
#: or at most FLOOR. Chosen on the Fig. 3 protocol with another seed than the benchmark's
#: (TrialSettings seed 1, 30 trials × 11 training orientations at 0, 10 and 20 % noise;
#: /tmp diagnostics, figures in benchmarks/results/README.md): at 10-20 % the trusted right
#: normals (max|Ñ − N| ≤ 0.1) have ρ ≤ 2× the median, the flagged right ones 0.9-9.9×
#: (24 of 27 ≤ 3×), the wrong ones 4.6× and 55×. Those ratios are to the in-sample median;
#: FACTOR was kept as it was when the flagged ones' reference became the held-out median
FACTOR = 3.0
#: ρ at or below this is consistent whatever the median: noise-free, ρ is the policy's own
#: approximation error (median 5e-4, up to 9× that, measured as above), not a wrong Ñ
FLOOR = 0.02

#: the policy settings FACTOR and FLOOR were calibrated with (the library's defaults of issue 17's
#: sessions): the check fits its policies with these, whatever the run's own, so that a stronger
#: ridge or the posture prior (which bring a wrong Ñ's ρ down towards the others') change the policy
#: that is written, not which demonstrations agree
CHECK_SETTINGS: dict[str, Any] = {"ridge": 1e-8, "slope_ridge": 1e-5, "ridge_target": "global",
                                  "prior_weight": 0.0, "posture_prior": "zero", "ridge_per_model": "fit",
                                  "context_radius": "measured"}


@dataclass
class Consensus(Generic[P]):
    """The demonstrations kept, and why the others were left out or taken back."""

    kept: list[str]
    policy: P
    residual: dict[str, float] = field(default_factory=dict)  # ρ of every demonstration scored
    reference: float = float("nan")  # the trusted ones' median ρ (in sample: π̃ learned with them)
    #: the trusted ones' median leave-one-out ρ, the bar's reference for the flagged ones
    #: (computed only when some demonstration is flagged; NaN otherwise)
    held_out_reference: float = float("nan")
    rescue_bar: float = float("nan")  # the ρ a flagged demonstration had to stay within to be taken back
    dropped: list[str] = field(default_factory=list)  # trusted, but inconsistent with the others
    rescued: list[str] = field(default_factory=list)  # flagged by the checks, but consistent
    #: of the rescued, those above the bar whose other normals the policy rejects: the least ρ
    #: of those normals (see the module docstring)
    arbitrated: dict[str, float] = field(default_factory=dict)


def projected_residual(ns: Array, projectors: Array, pi_hat: Array) -> float:
    """ρ = Σ ‖ns − Ñ π̃‖² / Σ ‖ns‖² over one demonstration's samples (ns, π̃: (K, n); Ñ: (K, n, n))."""
    diff = ns - np.einsum("kij,kj->ki", projectors, pi_hat)
    total = float(np.einsum("ki,ki->", ns, ns))
    return float(np.einsum("ki,ki->", diff, diff)) / total if total > 0 else 0.0


def choose(names: Sequence[str], trusted: Sequence[str], fit: Callable[[list[str]], P],
           residual: Callable[[P, str], float], factor: float = FACTOR,
           alternatives: Callable[[P, str], list[float]] | None = None) -> Consensus[P]:
    """The consistent demonstrations among ``names`` (see the module docstring).

    ``fit(names)`` learns a policy from those demonstrations; ``residual(policy, name)`` is one
    demonstration's ρ under it. ``trusted`` empty: every demonstration is trusted.

    A wrong Ñ among the trusted ones shapes π̃ too, and can show up as a high ρ of a neighbour
    rather than its own: when a trusted demonstration is above the bar, each trusted one is
    left out in turn and the one whose absence brings the others' mean ρ down most is
    dropped if it is itself above the bar of that policy (it disagrees with the others, not
    they with it); repeated while a trusted one is above the bar, at most a third of them.
    Flagged demonstrations are compared with the trusted ones' median leave-one-out ρ (one fit
    per trusted demonstration, only when some are flagged). One fit when none is flagged and
    every trusted one is within the bar, more otherwise.

    ``alternatives(policy, name)``, when given, is the ρ of a flagged demonstration under each
    other normal its checks raised (its halves', its rival basin's; empty when none): one
    above the bar is taken back when every one of them is more than ``factor`` × its own ρ.
    """
    names = list(names)
    base = [n for n in names if n in set(trusted)] or names
    policy = fit(base)
    rho = {n: residual(policy, n) for n in names}
    dropped: list[str] = []
    loo_rho: list[float] | None = None  # each trusted one's ρ under the others' policy, when already fitted
    for _ in range(len(base) // 3):
        ref = float(np.median([rho[n] for n in base]))
        if all(rho[n] <= _bar(ref, factor) for n in base):
            break
        trials = []
        for j in base:
            others = [n for n in base if n != j]
            p_j = fit(others)
            rho_j = {n: residual(p_j, n) for n in names}
            trials.append((float(np.mean([rho_j[n] for n in others])), j, p_j, rho_j))
        _, j, p_j, rho_j = min(trials, key=lambda t: t[0])
        ref_j = float(np.median([rho_j[n] for n in base if n != j]))
        if rho_j[j] <= _bar(ref_j, factor):
            loo_rho = [t[3][t[1]] for t in trials]  # base is unchanged: its leave-one-out fits are these
            break  # the demonstration above the bar is not an outlier of the others' policy
        base = [n for n in base if n != j]
        dropped.append(j)
        policy, rho = p_j, rho_j
    ref = float(np.median([rho[n] for n in base]))
    flagged = [n for n in names if n not in base and n not in dropped]
    if not flagged:
        loo = float("nan")
    elif loo_rho is not None and len(base) >= 2:
        loo = float(np.median(loo_rho))
    else:
        loo = _held_out_reference(base, fit, residual)
    bar = _bar(ref if np.isnan(loo) else loo, factor)
    arbitrated = _arbitrate([n for n in flagged if rho[n] > bar], rho, policy, alternatives, factor)
    kept = [n for n in names if n in base or (n in flagged and (rho[n] <= bar or n in arbitrated))]
    out = Consensus(kept=kept, policy=policy, residual=rho, reference=ref, dropped=dropped,
                    rescued=[n for n in kept if n not in base], held_out_reference=loo, rescue_bar=bar,
                    arbitrated=arbitrated)
    if kept != base:
        out.policy = fit(kept)
    return out


def _arbitrate(above: list[str], rho: dict[str, float], policy: P,
               alternatives: Callable[[P, str], list[float]] | None, factor: float) -> dict[str, float]:
    """The flagged demonstrations above the bar whose other normals the trusted ones' policy
    rejects (each one's ρ more than ``factor`` × the demonstration's own): name -> the least."""
    asked = {n: alternatives(policy, n) for n in above} if alternatives is not None else {}
    return {n: float(min(alt)) for n, alt in asked.items() if alt and min(alt) > factor * rho[n]}


def demonstration_alternatives(est: ConstraintEstimate, states: ToolStates, q: Array, u: Array,
                               pi_hat: Callable[[], Array]) -> list[float]:
    """:func:`alternative_residuals` of one demonstration (q, u: (K, n), its ``states``) under the
    other normals its estimate's surface fit raised (:func:`kept_alternatives`; empty when none);
    ``pi_hat()`` gives π̃ at its samples, asked only when there is a normal to score."""
    normals = kept_alternatives(est)
    if not normals:
        return []
    phi_a, _ = constraint_regressors(states, q, "flat")
    return alternative_residuals(u, phi_a, normals, pi_hat())


def alternative_residuals(u: Array, phi_a: Array, normals: Sequence[Array], pi_hat: Array) -> list[float]:
    """ρ of one demonstration (u, π̃: (K, n); Φ_A: (K, 9, n)) with Ñ from each of ``normals``
    (the surface model's A(x) of that normal), ns_ũ = Ñ u as the estimate's."""
    out = []
    for n in normals:
        proj = null_space_projectors(surface_a(phi_a, np.asarray(n, float)))
        out.append(projected_residual(np.einsum("kij,kj->ki", proj, u), proj, pi_hat))
    return out


def _held_out_reference(base: list[str], fit: Callable[[list[str]], P],
                        residual: Callable[[P, str], float]) -> float:
    """The trusted ones' median ρ, each scored by the policy the other trusted ones teach: the
    like of a flagged demonstration's ρ, which π̃ was learned without. NaN with fewer than two."""
    if len(base) < 2:
        return float("nan")
    return float(np.median([residual(fit([m for m in base if m != n]), n) for n in base]))


def _bar(reference: float, factor: float) -> float:
    return max(factor * reference, FLOOR)
