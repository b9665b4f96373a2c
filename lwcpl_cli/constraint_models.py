"""One demonstration's constraint by the closed form, by the surface model, or by the better of the two.

- ``closed-form``: the paper's SVD of H (:func:`lwcpl_cli.constraints.estimate_constraint`).
- ``surface``: eq. 25 fitted directly (:mod:`lwcpl_cli.surface_model`), the b family chosen by
  two-fold cross-validation over interleaved halves (the family whose fit to one half predicts
  the other half better), with the same outlier trimming as the closed form; the halves also
  give the ground-truth-free check (the angle between their normals, their ΔÑ).
- ``auto`` (default): both, then the one whose constraint rows predict held-out samples
  better (two-fold cross-validation over interleaved halves, rows scaled so that their Φ_A
  parts are orthonormal, i.e. the residual A u − b in the units of the actions). The
  closed form is kept when the surface model's held-out residual is more than
  ``CLEARLY_WORSE`` times the closed form's: the data do not follow eq. 25 (a curved
  surface, another task), and a warning says so.

The surface checks also store the other normals the fit's checks raised (``alternatives``:
the two halves' and the rival basin's, those more than ``SAME_DEG`` from the kept one): for a
flagged demonstration, the consistency step at fit time asks the policy the other
demonstrations teach which of them agrees (:mod:`lwcpl_cli.consistency`).

"No constraint": when the closed form's spectrum has no gap (``FREE_GAP``) and no normal explains
the motion (the kept normal's residual is more than ``FREE_CONTRAST`` of a typical
direction's, per b family), the answer is rank 0, Ñ = I.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from lwcpl_cli import findings as fd
from lwcpl_cli.blas import one_blas_thread
from lwcpl_cli.constraints import (
    ConstraintEstimate,
    RankDiagnosis,
    estimate_constraint,
    null_space_projectors,
    phi_a_share,
    r_factor,
    split_with,
    task_inliers,
)
from lwcpl_cli.errors import UsageError
from lwcpl_cli.findings import Finding
from lwcpl_cli.kinematics import ToolStates, tool_states
from lwcpl_cli.regressors import constraint_regressors, h_transpose
from lwcpl_cli.robots import Robot
from lwcpl_cli.surface_model import (
    FAMILIES,
    RIVAL_DEG,
    SAME_DEG,
    SurfaceEstimate,
    SurfaceFit,
    angle_deg,
    family_contrast,
    fit_family,
    normal_from_w_a,
    row_weights,
)

Array = NDArray[np.float64]
Mask = NDArray[np.bool_]

MODELS = ("auto", "closed-form", "surface")
#: the surface model's held-out residual above this many times the closed form's: the data
#: do not follow eq. 25
CLEARLY_WORSE = 3.0
#: no constraint when the kept normal's residual is above FREE_CONTRAST[family] of a typical
#: direction's (square root of the ratio; the restricted family's residual is its unexplained
#: share, surface_model.family_contrast) and H's spectrum has no gap above FREE_GAP.
#: Measured (benchmarks/bench_estimators.py, /tmp diagnostics): free motion (10 random smooth
#: joint paths) restricted contrast 0.996-1.000, gap 1.29-2.01; the Fig. 3 protocol at 20 %
#: noise (1100 training orientations) restricted contrast median 0.45, 99 % ≤ 0.80; human-mode
#: sample_logs (full family) contrast ≤ 0.17
FREE_CONTRAST = {"restricted": 0.95, "full": 0.5}
FREE_GAP = 2.5
#: a rival normal whose residual is below this many times the kept one's makes Ñ ambiguous
RIVAL_RATIO = 1.5
_BLOCKS = 16
#: grid points (besides the whole-data normal) each half's fit starts from: 0, a local check
#: of the whole-data optimum (the whole-data fit itself is multi-start); with grid starts,
#: half the data often finds another basin where all the data do not (measured: most of the
#: false alarms at 15-20 % protocol noise)
HALVES_GRID = 0


def check_model(model: str) -> str:
    if model not in MODELS:
        raise UsageError(f"unknown constraint model {model!r}; expected one of {', '.join(MODELS)}")
    return model


def estimate(
    robot: Robot,
    q: Array,
    u: Array,
    *,
    model: str = "auto",
    rank: int | None = None,
    phi_b: str = "flat",
    method: str = "svd",
    states: ToolStates | None = None,
    trim: float = 0.05,
    circle_normal: Array | None = None,
    name: str = "demonstration",
) -> ConstraintEstimate:
    """The constraint of one demonstration (q, u: shape (K, n)) by ``model`` (see the module docstring).

    ``rank`` 0 forces "no constraint"; any other given rank than 3 needs the closed form.
    ``circle_normal`` (3,), the ingest circle's plane, is one more start for the surface fit.
    """
    check_model(model)
    q = np.asarray(q, dtype=float)
    u = np.asarray(u, dtype=float)
    if rank is not None and not 0 <= rank < robot.nq:
        raise UsageError(f"rank must be between 0 and {robot.nq - 1} (s < n), got {rank}", params=("rank",))
    if rank not in (None, 0, 3) and model == "surface":
        raise UsageError(f"model surface fits the flat task's 3 constraints; rank {rank} needs model closed-form", params=("model", "rank"))
    if model == "closed-form" or rank not in (None, 3):
        # the closed form alone makes its own states and regressors (in its reusable workspaces);
        # q of another width is refused by the kinematics' usage error, as in the other models.
        # Rank 0 comes here for every model: its answer (no constraint) replaces the split
        if states is None and q.ndim == 2 and q.shape[1] != robot.nq:
            tool_states(robot, q)
        cf = estimate_constraint(robot, q, u, rank=rank if rank else None, phi_b=phi_b, method=method, trim=trim,
                                 name=name, states=states, split=rank != 0)
        return _closed_form_only(cf, u, rank, "--model closed-form" if model == "closed-form" else f"--rank {rank}")
    states = states if states is not None else tool_states(robot, q)
    phi_a, phi_b_val = constraint_regressors(states, q, phi_b)  # the surface model's too
    cf = estimate_constraint(robot, q, u, rank=rank if rank else None, phi_b=phi_b, method=method, trim=trim,
                             name=name, regressors=(phi_a, phi_b_val), split=False)
    cf.model = "closed-form"
    h_rows = h_transpose(phi_a, u, phi_b_val)
    cf_normal = normal_from_w_a(cf.W)
    starts = [s for s in (cf_normal, states.z_axis.mean(axis=0), circle_normal) if s is not None]
    with one_blas_thread():
        surf = fit_surface(h_rows, phi_a, trim, starts)
        ratio = cv_ratio(h_rows, surf, cf)
    checks: dict[str, Any] = {
        "closed-form": {"halves_dN": cf.diagnosis.halves_dN, "w_a_min": cf.diagnosis.w_a_min,
                        "normal": None if cf_normal is None else cf_normal.tolist()},
        "surface": {"halves_dN": surf.fit.halves_dN, "halves_deg": surf.fit.halves_deg, "w_a_min": phi_a_share(surf.fit.W, phi_a.shape[1]),
                    "family": surf.family, "normal": surf.normal.tolist(), "residual": surf.fit.residual,
                    "rival_ratio": surf.fit.rival,
                    "alternatives": [n.tolist() for n in alternative_normals(surf.fit)],
                    **{f"{f}_halves_deg": surf.fits[f].halves_deg for f in FAMILIES}},
        "cv_ratio": ratio,
        "contrast": surf.contrast,
        "gap_ratio": cf.diagnosis.gap_ratio,
    }
    if rank is None and cf.diagnosis.gap_ratio < FREE_GAP and surf.contrast > FREE_CONTRAST[surf.family]:
        est = no_constraint(cf, u, f"no gap in the spectrum of H (largest ratio {cf.diagnosis.gap_ratio:.3g} < {FREE_GAP}) and "
                                   f"no normal explains the motion (its residual is {surf.contrast:.2f} of a typical "
                                   f"direction's, > {FREE_CONTRAST[surf.family]})")
        est.checks, est.surface = checks, surf
        return est
    if model == "surface":
        est = surface_estimate(surf, phi_a, phi_b_val, u, cf.diagnosis, cf.W)
        return _with_choice(est, "surface", "--model surface", checks)
    if ratio is not None and ratio > CLEARLY_WORSE:
        cf.diagnosis.warnings.append(Finding(
            fd.NOT_FLAT,
            f"the data do not follow the flat-surface model (eq. 25): its held-out residual is {ratio:.3g}× the closed "
            "form's; keeping the closed form (a curved surface or another task?)",
        ))
        kept = _split(cf, phi_a, phi_b_val, u)
        return _with_choice(kept, "closed-form", f"surface model's held-out residual {ratio:.3g}× the closed form's", checks)
    est = surface_estimate(surf, phi_a, phi_b_val, u, cf.diagnosis, cf.W)
    why = "held-out residual " + ("n/a" if ratio is None else f"{ratio:.3g}× the closed form's")
    return _with_choice(est, "surface", f"{why}; {surf.reason}", checks)


def _closed_form_only(cf: ConstraintEstimate, u: Array, rank: int | None, why: str) -> ConstraintEstimate:
    """The closed form's estimate as the answer (rank 0: no constraint)."""
    cf.model = "closed-form"
    if rank == 0:
        return no_constraint(cf, u, "--rank 0 was given")
    return _with_choice(cf, "closed-form", why)


def _split(cf: ConstraintEstimate, phi_a: Array, phi_b: Array, u: Array) -> ConstraintEstimate:
    """The closed form's split of u, computed once it is kept."""
    est = split_with(cf.W, phi_a, phi_b, u, cf.diagnosis)
    est.inlier, est.model = cf.inlier, cf.model
    return est


def _with_choice(est: ConstraintEstimate, model: str, reason: str, checks: dict[str, Any] | None = None) -> ConstraintEstimate:
    est.model, est.choice = model, reason
    if checks is not None:
        est.checks = checks
    return est


# --- the surface fit with trimming and halves ----------------------------------------------


def _blocks(k: int, blocks: int = _BLOCKS) -> NDArray[np.intp]:
    return (np.arange(k) * blocks) // k


def fit_surface(h_rows: Array, phi_a: Array, trim: float, starts: list[Array]) -> SurfaceEstimate:
    """Both families on their trimmed samples; on the samples both keep, their two interleaved
    halves (agreement of the normals) and the two-fold held-out residual; the family kept."""
    k = h_rows.shape[0]
    r_all = r_factor(h_rows)
    weights = row_weights(r_all)
    fits: dict[str, SurfaceFit] = {}
    inliers: dict[str, Mask] = {}
    full0 = fit_family(r_all, k, "full", weights)
    leave_out = _leave_one_block_out(h_rows) if trim > 0 else []
    for family in FAMILIES:
        first = full0 if family == "full" else fit_family(r_all, k, family, weights, [*starts, full0.normal])
        keep = _trim(h_rows, first, family, weights, trim, leave_out)
        fits[family] = first if keep.all() else fit_family(r_factor(h_rows[keep]), int(keep.sum()), family, weights,
                                                           [first.normal, *starts], grid=0)
        # the search for other basins ran on all samples
        fits[family].rival, fits[family].rival_normal = first.rival, first.rival_normal
        inliers[family] = keep
    common = inliers["restricted"] & inliers["full"]
    halves = _half_factors(h_rows[common])
    held_out = {f: _halves(h_rows[common], phi_a[common], fits[f], weights, halves) for f in FAMILIES}
    for f in FAMILIES:
        fits[f].held_out = held_out[f]
    # the family whose fits to one half predict the other half best: by orders of magnitude on
    # the data measured (benchmarks/bench_estimators.py), where an F-test or the in-sample
    # residual picks the wrong one under heteroscedastic noise
    chosen = min(FAMILIES, key=lambda f: (held_out[f], f != "restricted"))
    other = next(f for f in FAMILIES if f != chosen)
    agree = fits[chosen].halves_deg
    reason = (f"b family {chosen}: held-out residual {held_out[chosen]:.3g} against {held_out[other]:.3g} ({other})"
              + ("" if agree is None else f"; its halves agree on the normal to {agree:.2g}°"))
    fit = fits[chosen]
    keep = inliers[chosen]
    pos = -h_rows[keep, 9:12]  # t_T (the Φ_b columns of H hold −Φ_b)
    offset = float(np.median(pos @ fit.normal))
    r_keep = r_all if keep.all() else r_factor(h_rows[keep])
    return SurfaceEstimate(fit, fits, offset, family_contrast(r_keep, weights, chosen, fit.normal), reason, keep)


def _leave_one_block_out(h_rows: Array, blocks: int = 8) -> list[Array]:
    """R of the samples without each of ``blocks`` contiguous blocks, from the blocks' own R
    (a QR of 7 stacked w × w factors instead of one of 7/8 of the samples)."""
    k, w = h_rows.shape
    if k < 16 * w:
        return []
    parts = [r_factor(h_rows[idx]) for idx in np.array_split(np.arange(k), blocks)]
    return [r_factor(np.vstack([p for i, p in enumerate(parts) if i != j])) for j in range(blocks)]


def _half_factors(h_rows: Array) -> tuple[Mask, Array, Array] | None:
    """(mask of the first half, R of each) for two interleaved halves of 16 blocks."""
    k, w = h_rows.shape
    if k < 4 * w:
        return None
    half = _blocks(k) % 2 == 0
    return half, r_factor(h_rows[half]), r_factor(h_rows[~half])


def _sample_residuals(h_rows: Array, fit: SurfaceFit, weights: Array) -> Array:
    return np.linalg.norm(h_rows @ (fit.W * weights[:, None]).T, axis=1)


def _trim(h_rows: Array, fit: SurfaceFit, family: str, weights: Array, trim: float, leave_out: list[Array]) -> Mask:
    """Task outliers of the most robust of the fits to all samples and to all but one of 8
    blocks (least median residual), as the closed form does; at most ``trim``."""
    k, w = h_rows.shape
    keep = np.ones(k, dtype=bool)
    if trim <= 0:
        return keep
    candidates = [fit]
    for r in leave_out:
        candidates.append(fit_family(r, k - k // 8, family, weights, [fit.normal], grid=0))
    best = min(candidates, key=lambda c: float(np.median(_sample_residuals(h_rows, c, weights))))
    keep = task_inliers(h_rows, best.W * weights[:, None], trim)
    return keep if keep.sum() >= w else np.ones(k, dtype=bool)


def _halves(h_rows: Array, phi_a: Array, fit: SurfaceFit, weights: Array,
            halves: tuple[Mask, Array, Array] | None, probes: int = 100) -> float:
    """Fit ``fit``'s family to two interleaved halves: store the angle between their normals
    and their largest ΔÑ on ``fit``; return the held-out residual (each half's fit on the
    other half, summed squares, row-weighted)."""
    if halves is None:
        return np.inf
    k = h_rows.shape[0]
    half, r_a, r_b = halves
    folds = [fit_family(r, int(rows.sum()), fit.family, weights, [fit.normal], grid=HALVES_GRID)
             for r, rows in ((r_a, half), (r_b, ~half))]
    probe = np.linspace(0, k - 1, min(probes, k)).astype(int)
    proj = [null_space_projectors(surface_a(phi_a[probe], f.normal)) for f in folds]
    fit.halves_deg = angle_deg(folds[0].normal, folds[1].normal)
    fit.halves_normals = (folds[0].normal, folds[1].normal)
    fit.halves_dN = float(np.abs(proj[0] - proj[1]).max())
    # each fold's rows on the other half: ‖W R_other‖ = ‖W H_otherᵀ‖
    return sum(float(np.sum(((f.W * weights[:, None]) @ r.T) ** 2)) for f, r in zip(folds, (r_b, r_a), strict=True))


def alternative_normals(fit: SurfaceFit) -> list[Array]:
    """The other normals the checks raised: the two halves' and the rival basin's, those more
    than ``SAME_DEG`` from ``fit``'s normal and from each other (closer, the fit itself counts
    them as one normal). The consistency step asks the policy the other demonstrations teach
    which of these and ``fit``'s normal their projection agrees with."""
    out: list[Array] = []
    for n in (*(fit.halves_normals or ()), *(() if fit.rival_normal is None else (fit.rival_normal,))):
        if all(angle_deg(n, m) > SAME_DEG for m in (fit.normal, *out)):
            out.append(np.asarray(n, float))
    return out


def kept_alternatives(est: ConstraintEstimate) -> list[Array]:
    """:func:`alternative_normals` of the surface fit that gave ``est`` (stored in its checks,
    so also after a reload); none when another model was kept."""
    if est.model != "surface":
        return []
    return [np.asarray(n, float) for n in (est.checks.get("surface") or {}).get("alternatives") or []]


def surface_a(phi_a: Array, n: Array) -> Array:
    """A(x) = [nᵀ∂t_T/∂q; nᵀ∂x_T/∂q; nᵀ∂y_T/∂q] from Φ_A (K, 9, q), shape (K, 3, q)."""
    return np.einsum("krin,i->krn", phi_a.reshape(phi_a.shape[0], 3, 3, -1), n)


def surface_estimate(surf: SurfaceEstimate, phi_a: Array, phi_b: Array, u: Array, cf_diag: RankDiagnosis,
                     cf_W: Array | None = None) -> ConstraintEstimate:
    """The split of u by the surface model, with the closed form's spectrum kept for reference."""
    fit = surf.fit
    warnings_: list[str] = []
    ambiguous = fit.rival is not None and fit.rival < RIVAL_RATIO
    if ambiguous:
        warnings_.append(Finding(
            fd.AMBIGUOUS,
            f"Ñ is ambiguous: another normal more than {RIVAL_DEG:g}° away explains the data nearly as well (its "
            f"residual is {fit.rival:.3g}× this one's); record a longer or richer demonstration",
        ))
    if fit.halves_dN is not None and fit.halves_dN > 0.1:
        warnings_.append(Finding(
            fd.SURFACE_HALVES_DISAGREE,
            f"Ñ is poorly determined by the surface model too: two interleaved halves give normals {fit.halves_deg:.2g}° "
            f"apart (ΔÑ up to {fit.halves_dN:.2g}); smooth u (ingest --smooth) or record a longer demonstration",
        ))
    notes: list[str] = [Finding(fd.SURFACE_MODEL, f"surface model: normal {np.array2string(fit.normal, precision=4)}, b family {fit.family}, {surf.reason}")]
    diag = replace(cf_diag, s_used=3, warnings=warnings_, notes=notes, halves_dN=fit.halves_dN, w_a_min=None,
                   ambiguous=ambiguous)
    est = split_with(fit.W, phi_a, phi_b, u, diag)
    est.inlier = surf.inlier
    est.surface = surf
    est.closed_form_W = cf_W
    return est


# --- auto: held-out residuals ------------------------------------------------------------


def _action_rows(W: Array) -> Array:
    """W scaled so that its Φ_A part has orthonormal rows: W H is then A u − b in action units."""
    w_a = W[:, :9]
    vals, vecs = np.linalg.eigh(w_a @ w_a.T)
    if vals.min() <= 1e-12 * max(vals.max(), 1e-300):
        return W * np.inf  # a row without Φ_A part: no bound on its action residual
    return (vecs / np.sqrt(vals)) @ vecs.T @ W


def cv_ratio(h_rows: Array, surf: SurfaceEstimate, cf: ConstraintEstimate) -> float | None:
    """Held-out residual of the surface model over the closed form's, two folds of interleaved
    halves on the samples both keep (None when too few samples or the closed form has rank 0)."""
    keep = surf.inlier & (cf.inlier if cf.inlier is not None else True)
    h = h_rows[keep]
    k, w = h.shape
    s = 3
    if k < 4 * w:
        return None
    half = _blocks(k) % 2 == 0
    factors = {True: r_factor(h[half]), False: r_factor(h[~half])}
    weights = row_weights(r_factor(np.vstack(list(factors.values()))))
    err = {"surface": 0.0, "closed-form": 0.0}
    for side in (True, False):
        r_train, r_test = factors[side], factors[not side]
        W_cf = np.linalg.svd(r_train)[2][-s:]  # the closed form's last s right singular vectors
        W_s = fit_family(r_train, int((half == side).sum()), surf.family, weights, [surf.normal], grid=0).W
        err["closed-form"] += float(np.sum((_action_rows(W_cf) @ r_test.T) ** 2))
        err["surface"] += float(np.sum((_action_rows(W_s) @ r_test.T) ** 2))
    if err["closed-form"] <= 0:
        return 1.0 if err["surface"] <= 0 else float("inf")
    return float(np.sqrt(err["surface"] / err["closed-form"]))


def no_constraint(cf: ConstraintEstimate, u: Array, why: str) -> ConstraintEstimate:
    """Rank 0: Ñ = I, ns_ũ = u, ts_ũ = 0."""
    k, n = u.shape
    w = cf.W.shape[1]
    diag = replace(cf.diagnosis, s_used=0, halves_dN=None, w_a_min=None,
                   warnings=[Finding(fd.NO_CONSTRAINT, f"no constraint: {why}; the demonstration is free motion (rank 0, Ñ = I)")],
                   notes=[])
    est = ConstraintEstimate(W=np.zeros((0, w)), w_a=cf.w_a, diagnosis=diag, A=np.zeros((k, 0, n)), b=np.zeros((k, 0)),
                             N=np.broadcast_to(np.eye(n), (k, n, n)).copy(), ns_u=u.copy(), ts_u=np.zeros_like(u),
                             inlier=np.ones(k, dtype=bool))
    est.model, est.choice, est.closed_form_W = "none", why, cf.W
    return est
