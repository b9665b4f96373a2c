"""Closed-form constraint estimation and the task / null-space split (Section II, eqs. 8-16).

For one demonstration (one constraint), H = [Φ_A(x)u; −Φ_b(x)] has shape w × K. The
constraint rows W̃ = [W̃_A W̃_b] (s × w) span the left null space of H: the left singular
vectors of its s smallest singular values (eq. 13). Then Ã(x) = W̃_A Φ_A(x),
b̃(x) = W̃_b Φ_b(x), Ñ(x) = I − Ã⁺Ã (eq. 5), ns_ũ = Ñu, ts_ũ = u − ns_ũ (eqs. 14-16).
W̃ is known only up to an invertible s × s mixing; Ñ does not depend on it.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, cast

import numpy as np
from numpy.typing import NDArray
from scipy.linalg.lapack import dgeqrf

from lwcpl_cli import findings as fd
from lwcpl_cli.blas import one_blas_thread
from lwcpl_cli.errors import EstimationError, UsageError
from lwcpl_cli.findings import Finding
from lwcpl_cli.kinematics import ToolStates, tool_point_jacobian, tool_states
from lwcpl_cli.regressors import check_phi_b, h_transpose
from lwcpl_cli.robots import Robot

if TYPE_CHECKING:
    from lwcpl_cli.surface_model import SurfaceEstimate

Array = NDArray[np.float64]
Mask = NDArray[np.bool_]

#: a singular-value gap (ratio) below this is "no clear cut" in the diagnostics
CLEAR_GAP = 10.0
#: a sample whose task residual ‖W̃ H_k‖ exceeds this many medians is an outlier
TRIM_FACTOR = 10.0
#: two halves of a demonstration whose Ñ differ by more than this (largest entry) do not
#: determine the constraint
MAX_HALVES_DN = 0.1
#: σ_min of W̃_A (rows of W̃ orthonormal) below this: some constraint row hardly involves
#: Φ_A u (the flat task's true rows have 1/√(1 + Kp²) = 0.196 at Kp = 5)
WEAK_ROW = 0.02
METHODS = ("svd", "gram")


@dataclass
class RankDiagnosis:
    """How many singular values of H look like zero, and what that says."""

    singular_values: Array  # (w,), descending
    s_auto: int  # number of constraints at the largest relative gap
    gap_ratio: float  # σ_{w-s} / σ_{w-s+1} at the automatic cut
    s_used: int
    warnings: list[str] = field(default_factory=list)
    # largest |Ñ_a − Ñ_b| between the estimates from two interleaved halves of the samples
    # (None: too few samples to split); a ground-truth-free check that the data fix Ñ: a
    # disagreement, bigger is worse (stored, and shown by --json, as "stability")
    halves_dN: float | None = None
    # σ_min of W̃_A, W̃'s rows orthonormal: near 0 when a "constraint" row is a relation
    # among the Φ_b regressors alone, which no action has to satisfy
    w_a_min: float | None = None
    notes: list[str] = field(default_factory=list)
    # another normal explains the data nearly as well (the surface model's rival basin)
    ambiguous: bool = False

    @property
    def halves_disagree(self) -> bool:
        return self.halves_dN is not None and self.halves_dN > MAX_HALVES_DN

    @property
    def weak_row(self) -> bool:
        return self.w_a_min is not None and self.w_a_min < WEAK_ROW

    @property
    def undetermined(self) -> bool:
        """The checks say the data do not fix Ñ (halves disagree, a row without Φ_A part, or a
        rival normal)."""
        return self.halves_disagree or self.weak_row or self.ambiguous


@dataclass
class ConstraintEstimate:
    """The estimate for one demonstration; arrays batched over its K samples."""

    W: Array  # (s, w), rows orthonormal
    w_a: int  # columns of W that multiply Φ_A u
    diagnosis: RankDiagnosis
    A: Array  # (K, s, n)
    b: Array  # (K, s)
    N: Array  # (K, n, n)
    ns_u: Array  # (K, n)
    ts_u: Array  # (K, n)
    inlier: Mask | None = None  # (K,): samples the estimate was computed from
    # which model gave W ("closed-form", "surface", or "none": rank 0) and why it was kept;
    # ``surface`` holds the surface model's fit (lwcpl_cli.surface_model.SurfaceEstimate) and
    # ``checks`` the ground-truth-free checks of both models (lwcpl_cli.constraint_models)
    model: str = "closed-form"
    choice: str = ""
    surface: SurfaceEstimate | None = None
    checks: dict[str, Any] = field(default_factory=dict)
    closed_form_W: Array | None = None  # the closed form's W̃ when another model was kept

    @property
    def trimmed(self) -> int:
        return 0 if self.inlier is None else int((~self.inlier).sum())

    @property
    def rank(self) -> int:
        return self.diagnosis.s_used

    @property
    def singular_values(self) -> Array:
        return self.diagnosis.singular_values

    @property
    def warnings(self) -> list[str]:
        return self.diagnosis.warnings


def check_samples(q: Array, u: Array, w: int, name: str = "demonstration") -> None:
    """Refuse data that cannot define a constraint; say what is wrong with it."""
    if q.ndim != 2 or u.shape != q.shape:
        raise EstimationError(f"{name}: expected q and u of the same shape (K, n), got {q.shape} and {u.shape}")
    if not (np.isfinite(q).all() and np.isfinite(u).all()):
        bad = int((~np.isfinite(q)).any(axis=1).sum() + (~np.isfinite(u)).any(axis=1).sum())
        raise EstimationError(f"{name}: {bad} samples hold NaN or infinite values; re-run ingest to drop them")
    if q.shape[0] < w:
        raise EstimationError(
            f"{name}: {q.shape[0]} samples, fewer than the {w} regressors (w); record a longer demonstration"
        )
    if not np.any(u):  # NaN is refused above; −0.0 counts as zero either way
        raise EstimationError(f"{name}: every action u is zero; the robot did not move")


def check_trim(trim: float) -> float:
    """Refuse a ``trim`` outside [0, 0.5): dropping half the samples as outliers is no estimate."""
    if not (math.isfinite(trim) and 0.0 <= trim < 0.5):
        raise UsageError(f"trim must be in [0, 0.5), got {trim}", params=("trim",))
    return trim


def left_singular_vectors(h_rows: Array, method: str = "svd") -> tuple[Array, Array]:
    """Singular values (w,) of H, descending, and its left singular vectors as rows Uᵀ (w, w).

    ``h_rows`` is Hᵀ, shape (K, w). ``svd`` is an economy SVD of Hᵀ (K × w, never K × K);
    ``gram`` an eigendecomposition of H Hᵀ (w × w), 3-5× faster but with squared conditioning.
    The closed-form W̃ (eq. 13) is the last s rows of Uᵀ.
    """
    if method == "svd":
        # Hᵀ = QR, then the SVD of the w×w R: the singular values and right vectors of Hᵀ
        # without forming its K×w left factor (backward stable, like the economy SVD)
        _, sv, vh = np.linalg.svd(r_factor(h_rows))
        return sv, vh
    if method == "gram":
        evals, evecs = np.linalg.eigh(h_rows.T @ h_rows)
        return np.sqrt(np.clip(evals[::-1], 0.0, None)), evecs[:, ::-1].T
    raise UsageError(f"unknown SVD method {method!r}; expected one of {', '.join(METHODS)}")


def r_factor(h_rows: Array) -> Array:
    """R of Hᵀ = QR, shape (min(K, w), w), upper triangular: ``np.linalg.qr(h_rows, mode="r")``.

    scipy's LAPACK dgeqrf on one Fortran-ordered copy (in a workspace), where numpy copies twice: 0.12 against
    0.18 ms at K = 1,950 (measured). The same bits as numpy's (both wheels bundle OpenBLAS'
    dgeqrf; checked by tests/test_constraints_speed.py and on every constraints.h5 array of
    issue 13's check)."""
    k, w = h_rows.shape
    work = _workspace("qr", (w, k)).T  # Fortran order; dgeqrf overwrites it, never the caller's array
    work[...] = h_rows
    qr, _tau, _work, info = dgeqrf(work, overwrite_a=True)
    if info != 0:
        raise np.linalg.LinAlgError(f"dgeqrf failed (info {info})")
    return np.triu(qr[: min(h_rows.shape)])


def diagnose_rank(
    sv: Array, n: int, s_expected: int | None, s_given: int | None, precision: float = 1e-15
) -> RankDiagnosis:
    """Pick s at the largest relative gap among cuts that leave 1..n-1 constraints.

    Singular values below ``precision``·σ_max are numerically zero and compared as equal
    (about 1e-15 for an SVD; about 1e-8 through the Gram matrix, which squares them).
    """
    w = sv.shape[0]
    floor = max(float(sv[0]), 1e-300) * precision
    logs = np.log10(np.maximum(sv, floor))
    s_range = np.arange(1, min(n, w))  # s constraints: cut between σ_{w-s-1} and σ_{w-s} (0-based)
    gaps = logs[w - s_range - 1] - logs[w - s_range]
    best = int(np.argmax(gaps))
    s_auto, ratio = int(s_range[best]), float(10 ** gaps[best])
    s_used = s_given if s_given is not None else s_auto
    notes = _rank_warnings(w, s_auto, ratio, s_expected, s_given)
    if s_given is None and ratio < CLEAR_GAP and s_expected is not None:
        # noisy demonstrations blur the cut: trust the task's known dimension over a weak gap
        s_used = s_expected
        notes.append(Finding(fd.TASK_RANK, f"using s = {s_expected}, the dimension of the regressors' task"))
    return RankDiagnosis(sv, s_auto, ratio, s_used, notes)


def _rank_warnings(w: int, s_auto: int, ratio: float, s_expected: int | None, s_given: int | None) -> list[str]:
    out: list[str] = []
    if ratio < CLEAR_GAP:
        out.append(Finding(
            fd.NO_CLEAR_GAP,
            f"no clear gap in the singular values of H (largest ratio {ratio:.3g} at s = {s_auto}); "
            "the constraint is poorly determined: check the regressors or give --rank",
        ))
    target = s_given if s_given is not None else s_expected
    if target is None or ratio < CLEAR_GAP:
        return out
    if s_auto > target:
        out.append(Finding(
            fd.OVER_PARAMETRISED,
            f"H has {s_auto} near-zero singular values, more than the {target} constraints "
            f"(rank(H) = {w - s_auto} < w − s = {w - target}): the regressors are over-parametrised "
            "or the data are not rich enough (the demonstration never leaves the surface task's zero)",
        ))
    elif s_auto < target:
        out.append(Finding(
            fd.UNDER_PARAMETRISED,
            f"H has only {s_auto} near-zero singular values, fewer than the {target} constraints "
            f"(rank(H) = {w - s_auto} > w − s = {w - target}): the regressors are under-parametrised or wrong "
            "(try --phi-b flat+quadratic)",
        ))
    return out


def null_space_projectors(a: Array, damping: float = 1e-15) -> Array:
    """Ñ = I − Ãᵀ(ÃÃᵀ + λ²I)⁻¹Ã for a stack of Ã (K, s, n): the damped limit of I − Ã⁺Ã.

    λ² = ``damping``·trace(ÃÃᵀ)/s, so a well-conditioned Ã gives the exact projector to
    round-off while a singular one (a lost constraint) gives bounded entries, never 1e11.
    The s×s inverse is a closed-form adjugate for s ≤ 3 (vectorised, no per-sample LAPACK):
    at K = 1,950, s = 3 it takes 0.1 ms against 1.0 ms for the batched ``np.linalg.solve``
    and 0.6 ms for ``np.linalg.inv`` (measured, numpy 2, one thread).
    """
    k, s, n = a.shape
    # the s×s intermediates in workspaces: only Ñ leaves, and fresh pages cost more than the products
    gram = _gram_rows(a, _workspace("gram", (k, s, s)))
    diagonal = np.einsum("kss->ks", gram)  # a writeable view
    lam = damping * np.einsum("kss->k", gram) / s + 1e-30
    diagonal += lam[:, None]  # only the diagonal: adding λ·I added K·s² zeros
    mixed = np.matmul(_small_inverse(gram), a, out=_workspace("mixed", (k, s, n)))
    out = np.swapaxes(a, 1, 2) @ mixed  # batched matmul: BLAS-free, no einsum path search
    # in place: ``np.eye(n) - out`` allocated a second (K, n, n) array and took 3× as long
    return np.subtract(np.eye(n), out, out=out)


def _gram_rows(a: Array, out: Array | None = None) -> Array:
    """ÃÃᵀ of a stack (K, s, n), shape (K, s, s): each of the s(s+1)/2 entries by one dot
    product over n (the same sums as ``einsum("ksi,kti->kst")``, bit for bit, 3× faster), into
    ``out`` when given."""
    k, s, _ = a.shape
    gram = np.empty((k, s, s)) if out is None else out
    for i in range(s):
        for j in range(i, s):
            gram[:, i, j] = gram[:, j, i] = np.einsum("ki,ki->k", a[:, i], a[:, j])
    return gram


def _small_inverse(g: Array) -> Array:
    """Inverse of a stack of symmetric positive definite s×s matrices (s = 3: in a workspace,
    valid until the next call)."""
    s = g.shape[1]
    if s == 1:
        return 1.0 / g
    if s == 2:
        det = g[:, 0, 0] * g[:, 1, 1] - g[:, 0, 1] * g[:, 1, 0]
        adj = np.stack([np.stack([g[:, 1, 1], -g[:, 0, 1]], -1), np.stack([-g[:, 1, 0], g[:, 0, 0]], -1)], 1)
        return adj / det[:, None, None]
    if s == 3:
        # columns are the cofactor rows (adj = cofactorᵀ): column j = g_{j+1} × g_{j+2}
        adj = _workspace("inverse", g.shape)
        for j in range(3):
            u, v = g[:, (j + 1) % 3], g[:, (j + 2) % 3]
            adj[:, 0, j] = u[:, 1] * v[:, 2] - u[:, 2] * v[:, 1]
            adj[:, 1, j] = u[:, 2] * v[:, 0] - u[:, 0] * v[:, 2]
            adj[:, 2, j] = u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]
        det = np.einsum("ki,ki->k", g[:, 0], np.ascontiguousarray(adj[:, :, 0]))  # contiguous: same sum order
        adj /= det[:, None, None]
        return adj
    return cast(Array, np.linalg.inv(g))  # numpy's stubs say floating[Any]


def estimate_constraint(
    robot: Robot,
    q: Array,
    u: Array,
    *,
    rank: int | None = None,
    phi_b: str = "flat",
    method: str = "svd",
    states: ToolStates | None = None,
    expected_rank: int | None = 3,
    trim: float = 0.05,
    check: bool = True,
    name: str = "demonstration",
    regressors: tuple[Array, Array] | None = None,
    split: bool = True,
) -> ConstraintEstimate:
    """Closed-form constraint estimate of one demonstration (paper eqs. 8-16).

    ``trim=0, check=False`` is the paper's bare closed form.

    Parameters
    ----------
    robot : Robot
        The robot the joint configurations belong to (n joints).
    q : ndarray of shape (K, n)
        Joint configurations, rad.
    u : ndarray of shape (K, n)
        Actions u = q̇ at the same samples, rad/s.
    rank : int, optional
        The constraint count s, 1 <= s < n; None picks it from the spectrum of H.
    phi_b : {"flat", "flat+quadratic"}
        The b regressors Φ_b (w_b = 4, or 4 + n(n+1)/2 with the products q_i q_j).
    method : {"svd", "gram"}
        How the left singular vectors of H are computed.
    states : ToolStates, optional
        The tool states at ``q`` when the caller has them already (saves a kinematics pass).
    expected_rank : int or None
        The s the task is known to have (3 for wiping on a flat surface), used by the checks.
    trim : float in [0, 0.5)
        The largest fraction of samples that may be dropped as outliers of the task; the split
        is still computed for every sample.
    check : bool
        Run the ground-truth-free checks (split-half disagreement, Φ_A share of W̃'s rows;
        ≈1 ms at K = 2000).
    name : str
        What messages call the demonstration.
    regressors : (ndarray of shape (K, 9, n), ndarray of shape (K, w_b)), optional
        Φ_A and Φ_b when the caller has them already.
    split : bool
        False returns W̃ and its diagnosis only (A, b, N and the split empty, K = 0), for a
        caller that may not keep this estimate (:func:`lwcpl_cli.constraint_models.estimate`).

    Returns
    -------
    ConstraintEstimate
        W̃ (s, w) with orthonormal rows; Ã (K, s, n), b̃ (K, s), Ñ (K, n, n), ns_u and ts_u
        (K, n); the diagnosis (rank, spectrum, checks) and the inlier mask (K,).

    Raises
    ------
    EstimationError
        q and u of other shapes, a joint count other than the robot's, NaN or inf, fewer
        samples than regressors, all-zero u (exit 6).
    UsageError
        ``rank`` out of range or an unknown ``method`` (exit 2).
    """
    q = np.asarray(q, dtype=float)
    u = np.asarray(u, dtype=float)
    if q.ndim == 2 and q.shape[1] != robot.nq:
        raise EstimationError(f"{name}: q has {q.shape[1]} joints, the robot {robot.name} has {robot.nq}")
    if rank is not None and not 1 <= rank < robot.nq:
        raise UsageError(f"rank must be between 1 and {robot.nq - 1} (s < n), got {rank}", params=("rank",))
    check_trim(trim)
    if regressors is None:
        regressors = _own_regressors(robot, q, phi_b, states)
    phi_a, phi_b_val = regressors
    w = phi_a.shape[1] + phi_b_val.shape[1]
    check_samples(q, u, w, name)
    h_rows = h_transpose(phi_a, u, phi_b_val)
    if h_rows.shape[0] < h_rows.shape[1]:
        raise EstimationError(f"{name}: {h_rows.shape[0]} samples, fewer than the {h_rows.shape[1]} regressors")
    # w×K problems are too small for threaded LAPACK: on a busy machine OpenBLAS threads
    # spin and a 2000×19 QR takes 100 ms instead of 0.4 ms
    with one_blas_thread():
        W, diag, used = _closed_form(h_rows, robot.nq, rank, phi_b, method, expected_rank, trim)
        # by the SVD even with --svd gram: the Gram matrix's squared conditioning blurs the
        # halves of noisy data (measured: twice the false alarms on the benchmark protocol)
        halves_dN = split_half_disagreement(h_rows, phi_a, diag.s_used, "svd", rows=used) if check else None
    del h_rows  # the split below allocates about as much: let it reuse this memory
    W = _orthonormal_rows(W)  # once, for the check and the split
    if check:
        diag = judge_stability(diag, halves_dN, _smallest_sv(W[:, : phi_a.shape[1]]))
    if not split:
        w_a, n = phi_a.shape[1], u.shape[1]
        est = ConstraintEstimate(W=W, w_a=w_a, diagnosis=diag, A=np.zeros((0, W.shape[0], n)), b=np.zeros((0, W.shape[0])),
                                 N=np.zeros((0, n, n)), ns_u=np.zeros((0, n)), ts_u=np.zeros((0, n)))
    else:
        est = _split_orthonormal(W, phi_a, phi_b_val, u, diag)
    est.inlier = used
    return est


def _own_regressors(robot: Robot, q: Array, phi_b: str, states: ToolStates | None) -> tuple[Array, Array]:
    """Φ_A and Φ_b of an estimate that was not handed them, Φ_A (and the Jacobians of states
    made here) in this thread's workspaces: nothing of them leaves the estimate (Ã, Ñ and
    the split are new arrays).

    Both are laid out component-major, (K, 9, n) views of (9, K, n) memory: each component
    is one run of K·n doubles, so the cross products of Φ_A and the einsums of
    :func:`task_matrix` loop over K·n at once instead of n at a time (the same sums, bit for
    bit; 0.4 ms less at K = 1,950, measured)."""
    jac = _workspace("jacobian", (6, q.shape[0], robot.nq)).transpose(1, 0, 2) if states is None and q.ndim == 2 else None
    st = states if states is not None else tool_states(robot, q, jacobian=jac)
    k, _, n = st.jacobian.shape
    return tool_point_jacobian(st, out=_workspace("phi_a", (9, k, n)).transpose(1, 0, 2)), check_phi_b(phi_b)(st, q)


_WORK = threading.local()
#: the largest workspace kept between calls, in doubles (8 MB: Φ_A of K ≈ 16,600 samples at
#: n = 7); a larger one is allocated per call. A thread keeps at most ≈25 MB of them
WORKSPACE_MAX = 2**20


def _workspace(name: str, shape: tuple[int, ...]) -> Array:
    """This thread's scratch array ``name`` of ``shape`` (contents undefined), the same memory
    at every call: for arrays that never leave the call that asked for them.

    A fresh Φ_A (1 MB at K = 1,950) grew the heap past the allocator's trim threshold and was
    handed back to the system at the end of every estimate: the next one paid ≈630 page faults
    on the memory, 0.8 ms of its 6.5 (measured; with this workspace, none). The other
    intermediates of the closed form (the QR's copy, the trimming's residuals, Ñ's s × s
    products) gain less, 0.1-0.3 ms together (measured, issue 13).
    """
    size = math.prod(shape)
    if size > WORKSPACE_MAX:
        return np.empty(shape)
    work = _WORK.__dict__
    buf = work.get(name)
    if buf is None or buf.size < size:
        buf = work[name] = np.empty(size)
    return cast(Array, buf[:size].reshape(shape))


def _closed_form(
    h_rows: Array, n: int, rank: int | None, phi_b: str, method: str, expected_rank: int | None, trim: float
) -> tuple[Array, RankDiagnosis, Mask]:
    """W̃, its diagnosis and the samples it was fitted to (robust to a few task outliers)."""
    precision = 1e-15 if method == "svd" else 1e-8
    s_expected = expected_rank if phi_b.startswith("flat") else None
    sv, ut = left_singular_vectors(h_rows, method)
    diag = diagnose_rank(sv, n, s_expected, rank, precision)
    fit = _trimmed(h_rows, ut[ut.shape[0] - diag.s_used :], diag, n, s_expected, rank, method, precision, trim)
    if trim > 0 and rank is None and s_expected is not None and diag.s_auto != s_expected:
        # a touch-down that breaks one constraint row can hide it (s = 2 with a clear gap):
        # trimmed at the task's own dimension, the expected structure may come back
        alt = _trimmed(h_rows, ut[ut.shape[0] - s_expected :], diag, n, s_expected, rank, method, precision, trim)
        if alt[1].s_auto == s_expected and alt[1].gap_ratio >= CLEAR_GAP:
            return alt
    return fit


def _trimmed(
    h_rows: Array, W: Array, diag: RankDiagnosis, n: int, s_expected: int | None, rank: int | None, method: str,
    precision: float, trim: float,
) -> tuple[Array, RankDiagnosis, Mask]:
    """Drop the task outliers of the fit ``W`` (at most ``trim``) and refit, or keep the fit."""
    used = np.ones(h_rows.shape[0], dtype=bool)
    if trim <= 0:
        return W, diag, used
    start, residuals = robust_start(h_rows, W)
    keep = task_inliers(h_rows, start, trim, residuals)
    if keep.all() or keep.sum() < h_rows.shape[1]:
        return W, diag, used
    sv, ut = left_singular_vectors(h_rows[keep], method)
    diag = diagnose_rank(sv, n, s_expected, rank, precision)
    return ut[ut.shape[0] - diag.s_used :], diag, keep


def split_half_disagreement(
    h_rows: Array, phi_a: Array, s: int, method: str = "svd", blocks: int = 16, probes: int = 100,
    rows: Mask | None = None,
) -> float | None:
    """Largest |Ñ_a − Ñ_b| over up to ``probes`` samples, Ñ_a and Ñ_b estimated from the even
    and the odd of ``blocks`` contiguous blocks of the samples (None when a half would hold
    fewer than 2w samples). ``rows`` (K,) bool: use only these samples (all when None);
    Φ_A is indexed at the probes only, never copied whole.

    Each half spans the whole demonstration, so both see the same kinds of motion; if the
    data determine the constraint the two agree to the noise, if not (no spectral gap above
    the noise) they pick different near-null directions of H.
    """
    every = rows is None or bool(rows.all())
    index = np.arange(h_rows.shape[0]) if every or rows is None else np.flatnonzero(rows)
    h_rows = h_rows if every else h_rows[index]
    k, w = h_rows.shape
    if k < 4 * w:
        return None
    half = (np.arange(k) * blocks // k) % 2 == 0
    probe = index[np.linspace(0, k - 1, min(probes, k)).astype(int)]
    phi_probe = phi_a[probe]
    tasks = []
    for rows in (half, ~half):
        ut = left_singular_vectors(h_rows[rows], method)[1]
        W = _orthonormal_rows(ut[ut.shape[0] - s :])
        tasks.append(task_matrix(W, phi_probe))
    # both halves' projectors in one call (each sample's Ñ is computed on its own, so the same
    # bits): its fixed cost, ≈0.13 ms, is paid once
    projectors = null_space_projectors(np.concatenate(tasks))
    return float(np.abs(projectors[: len(probe)] - projectors[len(probe) :]).max())


def phi_a_share(W: Array, w_a: int) -> float:
    """σ_min of W̃_A once W̃'s rows are orthonormal: near 0 when a row hardly involves Φ_A u."""
    return _smallest_sv(_orthonormal_rows(W)[:, :w_a])


def _orthonormal_rows(W: Array) -> Array:
    """Rows spanning the same space as W's, orthonormal (Qᵀ of W's QR)."""
    return cast(Array, np.linalg.qr(W.T)[0].T)


def _smallest_sv(m: Array) -> float:
    return float(np.linalg.svd(m, compute_uv=False)[-1])


def judge_stability(diag: RankDiagnosis, halves_dN: float | None, w_a_min: float | None = None) -> RankDiagnosis:
    """Warn when the halves disagree or a row hardly involves Φ_A u; otherwise a weak
    spectral gap is only a note.

    The two checks catch different failures: noise that fills the gap makes the halves pick
    different directions; a noise-free relation among the Φ_b columns is picked by both.
    """
    checked = replace(diag, halves_dN=halves_dN, w_a_min=w_a_min)
    warnings_, notes = list(diag.warnings), list(diag.notes)
    if checked.weak_row:
        warnings_.append(Finding(
            fd.WEAK_ROW,
            f"a constraint row hardly involves the actions (σ_min of W̃_A = {w_a_min:.2g}, rows orthonormal): it is a relation "
            "among the Φ_b regressors, not a constraint on the motion, and Ñ is wrong; smooth u (ingest --smooth), "
            "record a demonstration that leaves and re-enters the task, or give --rank",
        ))
    if halves_dN is None:
        return replace(checked, warnings=warnings_)
    # the weak-gap messages of diagnose_rank are folded into the verdict below: one line
    weak_gap = diag.gap_ratio < CLEAR_GAP
    if weak_gap:
        warnings_ = [m for m in warnings_ if getattr(m, "code", "") not in (fd.NO_CLEAR_GAP, fd.TASK_RANK)]
    if checked.halves_disagree:
        gap = (f"no clear gap in the singular values of H (largest ratio {diag.gap_ratio:.3g} at s = {diag.s_auto}; "
               f"s = {diag.s_used} used) and " if weak_gap else "")
        warnings_.append(Finding(
            fd.HALVES_DISAGREE,
            f"Ñ is poorly determined: {gap}two interleaved halves of the demonstration give null-space projectors "
            f"that differ by up to {halves_dN:.2g}; smooth u (ingest --smooth), record a longer demonstration that "
            "leaves and re-enters the task, or check the regressors",
        ))
    elif weak_gap and checked.weak_row:
        warnings_.append(Finding(fd.NO_CLEAR_GAP, f"no clear gap in the singular values of H (largest ratio "
                                 f"{diag.gap_ratio:.3g} at s = {diag.s_auto}); s = {diag.s_used} used"))
    elif weak_gap:
        # the spectrum alone would alarm; the data still fix Ñ, so say so without a warning
        notes.append(Finding(
            fd.HALVES_AGREE,
            f"no clear gap in the singular values of H (largest ratio {diag.gap_ratio:.3g} at s = {diag.s_auto}), "
            f"but two interleaved halves of the demonstration agree on Ñ to {halves_dN:.2g}; s = {diag.s_used}",
        ))
    return replace(checked, warnings=warnings_, notes=notes)


def robust_start(h_rows: Array, W: Array, blocks: int = 8) -> tuple[Array, Array]:
    """The constraint rows, among the fit to all samples and the fits that leave out one of
    ``blocks`` contiguous blocks, whose median task residual over all samples is least
    (least median of squares), and their task residual ‖W̃ H_k‖ at every sample (K,), which
    :func:`task_inliers` would otherwise compute again.

    A few transient samples (a touch-down, a lift-off) can tilt the fit to all data so far
    that they no longer stand out; the fit without their block shows them.
    """
    k, w = h_rows.shape
    s = W.shape[0]
    candidates = [W]
    if k >= 2 * blocks * w:
        # through the Gram matrix: a candidate only has to rank the samples, and the refit on
        # the inliers uses ``method``. The Gram matrix without a block is the whole one minus
        # the block's: one pass over the samples instead of ``blocks`` copies of 7/8 of them
        edges = _split_edges(k, blocks)
        grams = np.stack([h_rows[lo:hi].T @ h_rows[lo:hi] for lo, hi in zip(edges[:-1], edges[1:], strict=True)])
        _, evecs = np.linalg.eigh(grams.sum(axis=0) - grams)  # ascending: the first s span the null space
        candidates.extend(np.swapaxes(evecs[:, :, s - 1 :: -1] if s else evecs[:, :, :0], 1, 2))
    # every candidate's residuals in one product (K, candidates · s), their medians in one call;
    # both in workspaces (nothing of them is returned: fresh pages cost more than the product)
    c = len(candidates)
    resid = np.matmul(h_rows, np.concatenate(candidates).T, out=_workspace("residuals", (k, c * s))).reshape(k, c, s)
    squares = np.einsum("kcs,kcs->ck", resid, resid, out=_workspace("squares", (c, k)))  # rows contiguous
    best = int(np.argmin(_median_of_roots(squares)))
    return candidates[best], np.sqrt(squares[best])


def _split_edges(k: int, blocks: int) -> list[int]:
    """The first index of each of ``np.array_split(range(k), blocks)``'s parts, then k: the
    first k % blocks parts hold one sample more."""
    size, extra = divmod(k, blocks)
    return [i * size + min(i, extra) for i in range(blocks)] + [k]


def _median_of_roots(squares: Array) -> Array:
    """``np.median(np.sqrt(squares), axis=1)``, bit for bit, from one partition of the squares:
    the root is monotone, so the middle elements are the same samples; only they are rooted
    (the median's two partitions and 2·K roots took 2.5× as long)."""
    k = squares.shape[1]
    mid = k // 2
    part = _workspace("partition", squares.shape)
    part[...] = squares
    part.partition(mid, axis=1)
    upper = np.sqrt(part[:, mid])
    if k % 2:
        return upper
    return (np.sqrt(part[:, :mid].max(axis=1)) + upper) / 2


def task_inliers(h_rows: Array, W: Array, max_fraction: float, residuals: Array | None = None) -> Mask:
    """Samples whose task residual ‖W̃ H_k‖ is within TRIM_FACTOR medians, shape (K,) bool.

    Real demonstrations carry a few samples the constant task cannot explain (touch-down,
    lift-off, a smoothing window reaching out of contact); left in, they tilt the smallest
    singular directions. At most ``max_fraction`` of the samples are dropped (the largest
    residuals first). ``residuals`` (K,): ‖W̃ H_k‖ when the caller has them.
    """
    k = h_rows.shape[0]
    keep = np.ones(k, dtype=bool)
    n_max = int(max_fraction * k)
    if n_max == 0:
        return keep
    r = np.linalg.norm(h_rows @ W.T, axis=1) if residuals is None else residuals
    scale = float(np.sqrt(np.mean(np.einsum("kw,kw->k", h_rows, h_rows))))
    threshold = max(TRIM_FACTOR * float(np.median(r)), 1e-9 * scale)
    over = r > threshold
    if np.count_nonzero(over) <= n_max:
        # all of them are among the n_max largest: no sort needed
        keep[over] = False
        return keep
    worst = np.argsort(r)[::-1][:n_max]
    keep[worst[r[worst] > threshold]] = False
    return keep


def task_matrix(W: Array, phi_a: Array) -> Array:
    """Ã(x) = W̃_A Φ_A(x), shape (K, s, n): W̃ (s, w) its constraint rows, whose first
    w_A = Φ_A.shape[1] columns are W̃_A; Φ_A (K, w_A, n).

    One row of W̃ at a time: the same sums as ``einsum("sa,kan->ksn")``, bit for bit, 1.7× faster."""
    out = np.empty((phi_a.shape[0], W.shape[0], phi_a.shape[2]))
    for i, row in enumerate(W[:, : phi_a.shape[1]]):
        out[:, i] = np.einsum("a,kan->kn", row, phi_a)
    return out


def task_vector(W: Array, phi_b: Array) -> Array:
    """b̃(x) = W̃_b Φ_b(x), shape (K, s): W̃_b the last w_b = Φ_b.shape[1] columns of W̃; Φ_b (K, w_b)."""
    return phi_b @ W[:, W.shape[1] - phi_b.shape[1] :].T


def split_with(W: Array, phi_a: Array, phi_b: Array, u: Array, diag: RankDiagnosis) -> ConstraintEstimate:
    """Ã, b̃, Ñ and the split of u for given constraint rows W̃ (eqs. 5-7, 14-16)."""
    # any invertible mixing of W̃ spans the same rows; orthonormal rows keep ÃÃᵀ well conditioned
    return _split_orthonormal(_orthonormal_rows(W), phi_a, phi_b, u, diag)


def _split_orthonormal(W: Array, phi_a: Array, phi_b: Array, u: Array, diag: RankDiagnosis) -> ConstraintEstimate:
    """:func:`split_with` for rows W̃ that are orthonormal already."""
    w_a = phi_a.shape[1]
    a, b = task_matrix(W, phi_a), task_vector(W, phi_b)
    n_proj = null_space_projectors(a)
    ns_u = np.einsum("kij,kj->ki", n_proj, u)
    return ConstraintEstimate(W=W, w_a=w_a, diagnosis=diag, A=a, b=b, N=n_proj, ns_u=ns_u, ts_u=u - ns_u)
