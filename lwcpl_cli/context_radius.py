"""Each circle's context radius as a latent: the radius its demonstrator was asked for, estimated.

The wiping regressors take the circle's radius r as an input, Ψ_κ = [c⊥, c(1 − r/‖c‖)] (eq. 36). A log
holds only the radius its demonstrator drew (the ingest circle's), and under its constraint the circle
law runs off the radius it is given by a few per cent, differently on every surface (issue 12, fourth
session: sample_logs' twelve demonstrators, all asked 5.00 cm, drew 4.59–5.42 cm). So the drawn radius
is an error-laden regressor, and least squares shrinks the circle gain k towards zero (sample_logs: 6.99
against the generator's 8; 7.59 when fitted with the asked radii).

Treat the asked radius of every circle g as unknown. Ψ_κ is affine in r, so with r_g = r̃_g + δ_g
(r̃_g the drawn radius) the global model's prediction is R_k(r̃) θ + k δ_g d_k, d_k = P_k ∂Ψ_k/∂r's gain
column: linear in θ and in one fixed effect β_g = k δ_g per circle. Each fixed effect touches one
circle's samples only, so it is eliminated in closed form (a Schur complement), θ is solved as the
global model is, and δ_g = β_g / k. The local models are then fitted at the radii r̃_g + δ_g; their
normal equations follow from those at r̃ by a rank-two update of the gain column, with no second pass
over the samples' products. Prediction is unchanged: the radius a user asks for is the context.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from lwcpl_cli.regressors import FactoredPsi

Array = NDArray[np.float64]

#: how the circles' context radii enter the fit: "latent" (each circle's radius estimated, as above) or
#: "measured" (the ingest circles' radii taken as they are, as until issue 12's ninth session)
CONTEXT_RADII = ("latent", "measured")
#: the default, chosen by a rule declared before its validation figures (benchmarks/prototypes/latent_radius.py:
#: three human-mode validation sets and validation seeds 1-3, never seed 0 or sample_logs; issue 12)
CONTEXT_RADIUS = "latent"
#: the regressors whose circle gain k alone multiplies the context radius (Ψ_κ's column 1); the
#: radius-learning families learn r's role themselves and the linear ones do not take r
LATENT_FAMILIES = ("wiping", "wiping-tilt")
#: Ψ's column of the circle gain k
GAIN_COLUMN = 1
#: a circle's radius is estimated only from this many samples on (a demonstration holds hundreds): with a
#: circle per sample, say, the fixed effects would absorb the radial motion they are meant to measure
MIN_CIRCLE_SAMPLES = 20
#: an estimate more than this share off its drawn radius is not credible: the constraints' offsets are a few
#: per cent (sample_logs: within ±9 %), and a weak or misfitted circle gain k makes β/k blow up (k = 0.07:
#: 5.5 → 8.5 cm); such a circle keeps its measured radius, and when most circles do, all do (with a warning)
MAX_SHIFT = 0.25


def circle_groups(centre: Array, radius: Array) -> tuple[NDArray[np.intp], Array, Array]:
    """The samples' circles: (per-sample group (K,), the circles' centres (G, 3), their radii (G,)).
    Samples with the same centre and radius share a circle (a demonstration, or one orientation's)."""
    keys = np.concatenate([centre, radius[:, None]], axis=1)
    # a demonstration's samples are one run of equal rows: find the runs, then the distinct rows among their
    # first rows (np.unique over all K rows sorts them: 8x slower)
    run = np.concatenate([[0], np.cumsum(np.any(keys[1:] != keys[:-1], axis=1))])
    firsts = keys[np.concatenate([[0], np.flatnonzero(np.diff(run)) + 1])]
    unique, of_run = np.unique(firsts, axis=0, return_inverse=True)
    return of_run.reshape(-1)[run], unique[:, :3], unique[:, 3]


@dataclass(frozen=True)
class LatentRadii:
    """The circles' estimated radii and what the local models' normal equations need to follow them."""

    groups: NDArray[np.intp]  # (K,): each sample's circle
    centres: Array            # (G, 3)
    measured: Array           # (G,): the drawn radii the fit was given
    latent: Array             # (G,): the estimated asked radii
    gain: float               # the global model's circle gain k
    products: Array           # (K, P + 2): R_kᵀ d_k, ‖d_k‖², d_kᵀ y_k
    estimated: NDArray[np.bool_]  # (G,): the circles estimated (the others keep their measured radius)

    @property
    def table(self) -> Array:
        """(G', 5): centre, measured radius, latent radius of every estimated circle, as the policy stores them."""
        return np.column_stack([self.centres, self.measured, self.latent])[self.estimated]

    def shift(self) -> Array:
        """δ per sample (K,): latent − measured radius of its circle."""
        return (self.latent - self.measured)[self.groups]


def estimate(r: FactoredPsi, y: Array, gram: Array, rhs: Array, centre: Array, radius: Array,
             solve: Callable[[Array, Array], Array]) -> LatentRadii | None:
    """The circles' latent radii from the projected regressors ``r`` (at the measured radii ``radius`` (K,),
    centres ``centre`` (K, 3); with ``head_dr``), the targets ``y`` (K, n) and the global model's normal
    equations ``gram`` (P, P), ``rhs`` (P,) at the measured radii; ``solve(gram, rhs)`` solves the global
    model as the fit does (its ridges). Only circles of :data:`MIN_CIRCLE_SAMPLES` samples or more are
    estimated (the others keep their measured radius and are not in the table). None when none is, or when
    the global circle gain is not positive (no circle law to read a radius from; with a warning): the
    measured radii stand."""
    if r.head_dr is None:
        raise ValueError("the regressors do not take the context radius")
    groups, centres, measured = circle_groups(centre, radius)
    count = np.bincount(groups, minlength=measured.size)
    if not (count >= MIN_CIRCLE_SAMPLES).any():
        return None
    d = r.head_dr[:, :, GAIN_COLUMN]
    products = np.column_stack([r.transpose_apply(d), np.einsum("ki,ki->k", d, d), np.einsum("ki,ki->k", d, y)])
    order = np.argsort(groups, kind="stable")  # every circle has a sample: the sorted runs start at these
    sums = np.add.reduceat(products[order], np.concatenate([[0], np.cumsum(count)[:-1]]), axis=0)
    cross, size, target = sums[:, :-2], sums[:, -2], sums[:, -1]
    # a circle too small to estimate, or whose samples show no radial direction, keeps its measured radius
    seen = (count >= MIN_CIRCLE_SAMPLES) & (size > 1e-12 * max(float(size.max()), 1e-300))
    if not seen.any():
        return None
    inv = np.where(seen, 1.0 / np.where(seen, size, 1.0), 0.0)
    theta = solve(gram - (cross.T * inv) @ cross, rhs - cross.T @ (inv * target))
    gain = float(theta[GAIN_COLUMN])
    if not gain > 0:
        warnings.warn("the global model's circle gain is not positive: no circle law to read the circles' radii "
                      "from, so their measured radii are used (context_radius 'measured')", stacklevel=4)
        return None
    latent = measured + inv * (target - cross @ theta) / gain
    wild = seen & (np.abs(latent - measured) > MAX_SHIFT * measured)
    if 2 * wild.sum() > seen.sum():  # most of them: the global circle law does not explain these circles
        warnings.warn(f"{int(wild.sum())} of {int(seen.sum())} circles' estimated radii are more than "
                      f"{100 * MAX_SHIFT:.0f} % off their measured ones (circle gain {gain:.3g}): the circle law does "
                      "not fit these data, so every circle keeps its measured radius", stacklevel=4)
        return None
    if wild.any():
        warnings.warn(f"{int(wild.sum())} of {int(seen.sum())} circles' estimated radii are more than "
                      f"{100 * MAX_SHIFT:.0f} % off their measured ones (circle gain {gain:.3g}): those keep their "
                      "measured radius", stacklevel=4)
        seen = seen & ~wild
        latent = np.where(seen, latent, measured)
    return LatentRadii(groups, centres, measured, latent, gain, products, seen)


def follow(gram: Array, rhs: Array, weights: Array, radii: LatentRadii) -> None:
    """Update every model's normal equations ``gram`` (M, P, P) and ``rhs`` (M, P), built at the measured
    radii with ``weights`` (K, M), in place to the latent radii: column GAIN_COLUMN of R_k moves by δ_k d_k,
    so RᵀWR gains e aᵀ + a eᵀ + b eeᵀ and RᵀWy gains c e, with a = Σ w δ Rᵀd, b = Σ w δ² ‖d‖², c = Σ w δ dᵀy."""
    delta = radii.shift()
    p = radii.products
    upd = weights.T @ np.column_stack([delta[:, None] * p[:, :-2], delta**2 * p[:, -2], delta * p[:, -1]])
    a, b, c = upd[:, :-2], upd[:, -2], upd[:, -1]
    gram[:, GAIN_COLUMN, :] += a
    gram[:, :, GAIN_COLUMN] += a
    gram[:, GAIN_COLUMN, GAIN_COLUMN] += b
    rhs[:, GAIN_COLUMN] += c
