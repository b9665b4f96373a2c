"""Locally weighted policy learning from projected observations (Sections III-IV, eqs. 17-24).

π̃(x) = Σ_m w_m(x) Ψ(x) b_m / Σ_m w_m(x), w_m(x) = exp(−½ (x − c_m)ᵀ D_m⁻¹ (x − c_m)).
Each b_m minimises Σ_k w_m(x_k) ‖y_k − P_k Ψ(x_k) b_m‖² by weighted least squares (eq. 21):

- ``lwcpl``: y = ns_ũ, P_k = Ñ(x_k), the estimated null-space projector (eq. 20);
- ``lwccl``: y = ns_ũ, P_k = ns_ũ ns_ũᵀ / ‖ns_ũ‖², the 1-D projection (Howard et al.);
- ``dpl``:   y = u (raw), P_k = I (direct policy learning).

Regularisation (issue 12): each b_m also pays λ_m ‖b_m − b_0‖² (relative ``ridge``) and
``slope_ridge`` · Σ_k w_m(x_k) · ‖G_m − G_0‖² on its posture gains G (the columns of Ψ that
multiply q), where b_0 is a global model fitted the same way on every sample with weight 1
(its gains pulled to zero) when ``ridge_target`` is "global", and zero otherwise. With
``prior_weight`` w_0 > 0 the global model also enters the mix,
π̃ = (Σ w_m Ψ b_m + w_0 Ψ b_0) / (Σ w_m + w_0), so far from every field π̃ is the global model.
Two options measured for issue 12 and off by default (benchmarks/results/README.md): fields placed
by k-means with widths from the data (``placement``, :func:`kmeans_receptive_fields`) and a ridge
per local model (``ridge_per_model``, :func:`local_ridges`).

Shapes: K samples, n joints, M local models, P parameters per model (Ψ has shape (K, n, P)).
"""

from __future__ import annotations

import contextlib
import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cache
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray
from scipy.cluster.vq import kmeans2
from scipy.linalg import LinAlgError, cho_factor, cho_solve

from lwcpl_cli import context_radius as latent
from lwcpl_cli.blas import one_blas_thread
from lwcpl_cli.errors import EstimationError, NotFittedError, UsageError
from lwcpl_cli.kinematics import ToolStates, tool_states
from lwcpl_cli.regressors import CIRCLE_COLUMNS, CIRCLE_FREE, RADIUS_LEARNT, FactoredPsi, PolicyFeatures, check_psi, psi_factors
from lwcpl_cli.robots import Robot

Array = NDArray[np.float64]
METHODS = ("lwcpl", "lwccl", "dpl")
#: a state whose largest receptive-field weight is below this is ≈3 widths from every
#: centre (exp(−½·3.03²)): π̃ there is extrapolated beyond the demonstrations
FAR_WEIGHT = 0.01
#: what the ridge of each local model pulls its parameters towards
RIDGE_TARGETS = ("zero", "global")
#: what the global model's posture gains are pulled towards: zero, or the gains −g·I of the
#: restricted model "pull towards one rest posture at one rate g", fitted on the same data; with
#: "pull-hidden" also each local model keeps the restricted model's gains in the output directions
#: its own data hide (:class:`Observability`)
POSTURE_PRIORS = ("zero", "pull", "pull-hidden")
#: the default posture prior, "pull-hidden": chosen by a rule declared before the benchmark's seed 0 and
#: sample_logs were run with it (validation seeds 1-3, sample_logs' leave-one-orientation-out replays, LWCPL
#: below LWCCL; benchmarks/prototypes/posture_hidden_ridge.py, benchmarks/results/README.md, issue 12);
#: "zero" was the default until then
POSTURE_PRIOR = "pull-hidden"
#: weight of the hidden-direction penalty on a model's prediction at its mean posture, per unit of weight,
#: against 1 for a velocity error on each sample: a tie-break that places the offset where (almost) no sample
#: shows it, consistently with the gains, instead of at the ridge target. Measured on the validation seeds
#: (issue 12, session 8; the protocol's held-out nUPE on 30 trials each): 1e-8 … 1e-4 give the same figures to
#: ±0.01 × 10⁻², 1e-2 raises them by 22-40 %, so the largest harmless value, which dominates the relative ridge
#: (1e-8) the most
HIDDEN_ANCHOR = 1e-4
#: relative ridge of the global model (all samples, weight 1)
GLOBAL_RIDGE = 1e-8
#: default ridge on the posture gains (Ψ's columns that multiply q), rad² per unit of weight,
#: pulling each local model's gains towards the global model's (and those towards zero):
#: chosen by leave-one-orientation-out kinematic replays of sample_logs' 11 training
#: orientations among the settings that pass the test suite (benchmarks/bench_generalise.py,
#: benchmarks/results/README.md, issue 12), never on the held-out one
SLOPE_RIDGE = 1e-5
#: the posture-gain ridges :meth:`LocallyWeightedPolicy.choose_slope_ridge` picks among
SLOPE_RIDGE_GRID = (0.0, 1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1)


@dataclass(frozen=True)
class WipingContext:
    """The circle to wipe: centre (3,) in world metres and radius in metres."""

    centre: Array
    radius: float


@dataclass
class ReceptiveFields:
    """Gaussian receptive fields: centres (M, n) and per-dimension widths σ (M, n)."""

    centres: Array
    widths: Array

    @property
    def n_models(self) -> int:
        return int(self.centres.shape[0])

    def distances(self, q: Array) -> Array:
        """Squared Mahalanobis distances to every centre, shape (K, M), expanded into one GEMM."""
        return _mahalanobis(q, self.centres, self.widths, gaussian=False)

    def weights(self, q: Array) -> Array:
        """w_m(x_k), shape (K, M)."""
        return _mahalanobis(q, self.centres, self.widths, gaussian=True)

    def support(self, q: Array) -> Array:
        """The largest weight any model gives each sample, shape (K,)."""
        return self.weights(np.atleast_2d(q)).max(axis=1)

    def coverage(self, q: Array) -> float:
        """The smallest, over samples, of the largest weight any model gives it."""
        return float(self.support(q).min())


def _mahalanobis(q: Array, centres: Array, widths: Array, *, gaussian: bool, chunk: int = 1024) -> Array:
    """(K, M) squared distances Σ_j (q_j − c_j)²/σ_j², or their weights exp(−½ ·), as one GEMM
    [q², q] @ [σ⁻²; −2cσ⁻²] + Σ c²σ⁻², a chunk of rows at a time so that the clipping and the
    exp run while the chunk is in cache (4× faster than three full-size passes, measured)."""
    q = np.atleast_2d(q)
    inv2 = 1.0 / widths**2
    factors = np.concatenate([inv2, -2.0 * centres * inv2], axis=1).T
    const = np.sum(centres**2 * inv2, axis=1)
    out = np.empty((q.shape[0], centres.shape[0]))
    # one BLAS thread for the big case (threads spin on these thin products: 2× slower on
    # a busy machine); a few rows (predict in a closed loop) skip the context's cost
    with one_blas_thread() if q.shape[0] > chunk else contextlib.nullcontext():
        for lo in range(0, q.shape[0], chunk):
            rows, o = q[lo : lo + chunk], out[lo : lo + chunk]
            np.matmul(np.concatenate([rows * rows, rows], axis=1), factors, out=o)
            o += const
            np.maximum(o, 0.0, out=o)
            if gaussian:
                o *= -0.5
                np.exp(o, out=o)
    return out


def fit_receptive_fields(
    q: Array,
    *,
    min_weight: float = 0.7,
    initial_models: int = 25,
    max_models: int = 300,
    width: float = 2.0,
    growth: float = 1.25,
    seed: int = 0,
) -> ReceptiveFields:
    """k-means centres with widths σ = width · std(q) per joint, grown until coverage ≥ min_weight.

    Each round adds models at the worst-covered samples (greedily, one at a time, so every
    addition covers a sample that no model covered) and refines all centres with a few
    k-means (Lloyd) iterations; it stops when every sample has a weight ≥ ``min_weight``
    from some model, or at ``max_models``.
    """
    scale = np.maximum(q.std(axis=0), 1e-6)
    z = q / scale
    cap = min(max_models, q.shape[0])
    inv_w2 = 1.0 / width**2
    with one_blas_thread():  # K × M products with 7 columns: threads only spin (measured 2× slower)
        centres = _kmeans(z, max(1, min(initial_models, cap)), seed)
        d2 = cast(Array, _nearest(z, centres)[1])
        while True:
            best = np.exp(-0.5 * inv_w2 * d2)
            if best.min() >= min_weight or centres.shape[0] >= cap:
                break
            target = min(cap, max(centres.shape[0] + 1, math.ceil(centres.shape[0] * growth)))
            centres, d2 = _lloyd(z, np.vstack([centres, _add_centres(z, best, target - centres.shape[0],
                                                                      min_weight, inv_w2)]))
    return ReceptiveFields(centres * scale, np.broadcast_to(width * scale, centres.shape).copy())


#: how :class:`LocallyWeightedPolicy` places its receptive fields: ``grow`` (fit_receptive_fields:
#: widths width · std(q), models added until coverage ≥ min_weight) or k-means with ``max_models``
#: centres and widths from the data (:func:`kmeans_receptive_fields`)
PLACEMENTS = ("grow", "kmeans-spread", "kmeans-nearest")
#: how each local model's ridge is set: ``fit`` (one relative ridge for all), ``count`` (scaled by
#: the median summed weight over the model's own) or ``condition`` (the least that bounds the
#: model's λ_min / λ_max below by ``ridge``); see :func:`local_ridges`
RIDGE_PER_MODEL = ("fit", "count", "condition")


def kmeans_receptive_fields(q: Array, *, models: int, widths: str = "spread", width: float = 2.0,
                            seed: int = 0) -> ReceptiveFields:
    """k-means centres on q (standardised per joint) with widths from the data, not grown.

    ``widths="spread"``: σ_mj = width · the RMS distance of the cluster's members to its centre
    along joint j, floored at half the median of that over clusters (a cluster of one sample has
    no spread); ``widths="nearest"``: isotropic (in the standardised joints) σ_m = width / 2 ·
    the distance to the nearest other centre, so that with width = 2 the midpoint between two
    neighbours has weight exp(−1/8) ≈ 0.88. No coverage is enforced: :meth:`ReceptiveFields.coverage`
    says what it reached.
    """
    if widths not in ("spread", "nearest"):
        raise UsageError(f"unknown kmeans widths {widths!r}; expected spread or nearest")
    if models < 1 or width <= 0:
        raise UsageError(f"kmeans fields need models ≥ 1 and width > 0, got {models} and {width}")
    scale = np.maximum(q.std(axis=0), 1e-6)
    z = q / scale
    with one_blas_thread():
        centres = _kmeans(z, max(1, min(models, q.shape[0])), seed)
        labels = _nearest(z, centres)[0]
    m, n = centres.shape
    if widths == "spread":
        counts = np.bincount(labels, minlength=m)
        sq = np.stack([np.bincount(labels, weights=(z[:, j] - centres[labels, j]) ** 2, minlength=m)
                       for j in range(n)], axis=1)
        spread = np.sqrt(sq / np.maximum(counts, 1)[:, None])
        floor = 0.5 * np.median(spread, axis=0)
        sigma = width * np.maximum(spread, np.maximum(floor, 1e-3))
    elif m > 1:
        d2 = np.sum((centres[:, None, :] - centres[None, :, :]) ** 2, axis=2)
        np.fill_diagonal(d2, np.inf)
        sigma = np.repeat(0.5 * width * np.sqrt(d2.min(axis=1))[:, None], n, axis=1)
    else:  # one centre: the data's own spread
        sigma = np.full((1, n), width)
    return ReceptiveFields(centres * scale, sigma * scale)


def local_ridges(gram: Array, weight_sums: Array, ridge: float, mode: str, *, slope: Array | None = None) -> Array:
    """The absolute ridge λ_m of each local model (M,), from its normal matrix ``gram`` (M, P, P),
    its summed weight (M,) and the posture-gain penalty ``slope`` (M, P) that will sit beside it.

    ``fit``: λ_m = ridge · tr(G_m) / P, the relative ridge of :func:`_solve_normal_equations`;
    ``count``: that times median(Σw) / Σw_m, so a model with few samples pays more relative to
    its data; ``condition``: the least λ_m ≥ 0 with (λ_min + λ_m) / (λ_max + λ_m) ≥ ridge (< 1),
    the eigenvalues those of G_m + diag(slope_m).
    """
    p = gram.shape[1]
    rel = ridge * (np.einsum("mpp->m", gram) / p + 1e-12)
    if mode == "fit":
        return cast(Array, rel)
    if mode == "count":
        sums = np.maximum(weight_sums, 1e-12)
        return cast(Array, rel * np.median(weight_sums) / sums)
    if mode == "condition":
        if not 0.0 <= ridge < 1.0:
            raise UsageError(f"ridge_per_model condition needs ridge in [0, 1), got {ridge}", params=("ridge",))
        g = gram if slope is None else gram + np.einsum("mp,pq->mpq", slope, np.eye(p))
        ev = np.linalg.eigvalsh(g)
        return cast(Array, np.maximum(0.0, (ridge * ev[:, -1] - ev[:, 0]) / (1.0 - ridge)))
    raise UsageError(f"unknown ridge_per_model {mode!r}; expected one of {', '.join(RIDGE_PER_MODEL)}",
                     params=("ridge_per_model",))


def _add_centres(z: Array, best: Array, room: int, min_weight: float, inv_w2: float) -> Array:
    """Up to ``room`` new centres, each at the worst-covered sample, until every sample has a
    weight ≥ ``min_weight`` (``best``, shape (K,), is each sample's largest weight).

    Only the samples still below ``min_weight`` are updated: the others can be neither the
    worst-covered sample nor decide whether one is left, so the choice is the same."""
    low = np.flatnonzero(best < min_weight)
    low_z, low_best = z[low], best[low]
    added: list[Array] = []
    while len(added) < room and low.size:
        i = int(np.argmin(low_best))
        added.append(low_z[i])
        d = low_z - low_z[i]
        low_best = np.maximum(low_best, np.exp(-0.5 * inv_w2 * np.einsum("ij,ij->i", d, d)))
        still = low_best < min_weight
        low, low_z, low_best = low[still], low_z[still], low_best[still]
    return np.array(added).reshape(-1, z.shape[1])


def _nearest(z: Array, centres: Array, chunk: int = 512, *, distances: bool = True) -> tuple[NDArray[np.intp], Array | None]:
    """Each sample's nearest centre and its squared distance, shapes (K,) and (K,) (None
    with ``distances=False``).

    The argmin over ‖c‖² − 2 z·c by GEMM in chunks that stay in cache (3× faster than
    scipy's ``vq`` at K = 23,400, M = 200, measured); the distance to the chosen centre is
    then computed directly, without the expansion's cancellation."""
    c_norm = np.einsum("ij,ij->i", centres, centres)
    minus_2ct = -2.0 * centres.T
    labels = np.empty(z.shape[0], dtype=np.intp)
    rows = min(chunk, z.shape[0])
    buffer = np.empty((rows, centres.shape[0]))  # one, reused: no page faults per chunk
    # ‖c‖² tiled to the chunk: the same sums as broadcasting it, in one flat loop (15 % faster)
    c_norm_rows = np.tile(c_norm, (rows, 1))
    for lo in range(0, z.shape[0], chunk):
        n = min(chunk, z.shape[0] - lo)
        d = np.matmul(z[lo : lo + chunk], minus_2ct, out=buffer[:n])
        np.add(d, c_norm_rows[:n], out=d)
        np.argmin(d, axis=1, out=labels[lo : lo + chunk])
    if not distances:  # a Lloyd step needs the labels only
        return labels, None
    diff = z - centres[labels]
    return labels, np.einsum("ij,ij->i", diff, diff)


def _lloyd(z: Array, centres: Array, iterations: int = 3) -> tuple[Array, Array]:
    """A few k-means (Lloyd) steps from ``centres``, as ``kmeans2(minit="matrix")`` takes them
    (an empty cluster keeps its centre); clusters left empty are dropped. Returns the centres
    and each sample's squared distance to the nearest of them."""
    m, n = centres.shape
    columns = np.ascontiguousarray(z.T)  # bincount would copy each strided column at every step
    for _ in range(iterations):
        labels = _nearest(z, centres, distances=False)[0]
        counts = np.bincount(labels, minlength=m)
        sums = np.stack([np.bincount(labels, weights=columns[j], minlength=m) for j in range(n)], axis=1)
        has = counts > 0
        centres = centres.copy()
        centres[has] = sums[has] / counts[has, None]
    labels, d2 = _nearest(z, centres)
    used = np.unique(labels)
    if used.size < m:
        centres = centres[used]
    return centres, cast(Array, d2)


def _kmeans(data: Array, k: int, seed: int, iterations: int = 10) -> Array:
    """k-means++ centres (scipy), empty clusters dropped."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # empty clusters are dropped below
        centres, labels = kmeans2(data, k, iter=iterations, minit="++", rng=np.random.default_rng(seed))
    return centres[np.unique(labels)]


def projection_targets(method: str, y: Array, projectors: Array | None) -> Array | None:
    """P_k of the method (K, n, n), or None for the identity (DPL)."""
    if method == "lwcpl":
        if projectors is None:
            raise UsageError("method lwcpl needs the null-space projectors Ñ (run estimate-constraints)")
        return projectors
    if method == "lwccl":
        norm2 = np.einsum("ki,ki->k", y, y)
        unit = y / np.sqrt(np.where(norm2 > 0, norm2, 1.0))[:, None]
        return np.einsum("ki,kj->kij", unit, unit)
    return None


def solve_local_models(
    r: Array, y: Array, weights: Array, *, ridge: float, chunk: int = 2048, target: Array | None = None
) -> Array:
    """b_m for every model by weighted least squares (eq. 21), shape (M, P).

    ``r`` stacks R_k = P_k Ψ_k, shape (K, n, P); ``weights`` is (K, M). The normal equations
    of all models at once are one GEMM, [Rᵀ W_m R]_m = Wᵀ G with G_k = R_kᵀ R_k (its upper
    triangle, P(P+1)/2 entries a sample), accumulated over chunks of samples so that memory
    stays bounded. The ridge pulls each b_m towards ``target`` (P,) — zero when None.
    """
    gram, rhs = normal_equations(r, y, weights, chunk=chunk)
    return _solve_normal_equations(gram, rhs, ridge, target)


def normal_equations(r: Array | FactoredPsi, y: Array, weights: Array, *, chunk: int = 2048) -> tuple[Array, Array]:
    """[Rᵀ W_m R]_m (M, P, P) and [Rᵀ W_m y]_m (M, P) of every model (see solve_local_models).

    ``r`` is R (K, n, P), or R in factors [H, φᵀ ⊗ B] (:class:`FactoredPsi`): then the
    per-sample products are HᵀH, φ ⊗ HᵀB and (φφᵀ)_{a≤b} ⊗ (BᵀB)_{j≤l} — 1,123 numbers a sample
    for the wiping regressors instead of R_kᵀR_k's 1,711 — and the GEMM shrinks with them."""
    if isinstance(r, FactoredPsi):
        return _factored_normal_equations(r, y, weights, chunk)
    k, n, p = r.shape
    iu = np.triu_indices(p)
    upper = iu[0] * p + iu[1]  # the triangle as flat indices: np.take is 1.5× faster than G[:, i, j]
    w_t = np.ascontiguousarray(weights.T)
    tri = np.zeros((w_t.shape[0], iu[0].size))
    rhs = np.zeros((w_t.shape[0], p))
    # one BLAS thread: the thousands of tiny products spin threaded OpenBLAS, and on a busy
    # 2-core machine even the big GEMM ran 2-3× slower threaded than on one thread (measured)
    with one_blas_thread():
        for lo in range(0, k, chunk):
            rc = r[lo : lo + chunk]
            g_k = np.take(np.matmul(np.swapaxes(rc, 1, 2), rc).reshape(rc.shape[0], p * p), upper, axis=1)
            tri += w_t[:, lo : lo + chunk] @ g_k
            rhs += w_t[:, lo : lo + chunk] @ np.matmul(y[lo : lo + chunk, None, :], rc)[:, 0]
    gram = np.zeros((w_t.shape[0], p, p))
    gram[:, iu[0], iu[1]] = tri
    gram[:, iu[1], iu[0]] = tri
    return gram, rhs


def _factored_normal_equations(r: FactoredPsi, y: Array, weights: Array, chunk: int) -> tuple[Array, Array]:
    """normal_equations for R in factors: one GEMM of the weights with the per-sample products
    (the normal matrices' distinct entries and the right-hand sides), then a gather into place."""
    k, n, h = r.head.shape
    gram_src, rhs_src, width = _factored_layout(h, r.phi.shape[1], n, r.basis is None)
    acc = np.zeros((weights.shape[1], width + 1))  # the last column stays zero: entries BᵀB = I leaves out
    buffer = np.empty((min(chunk, k), width))  # reused: first-touching a new one per chunk costs
    with one_blas_thread():  # see normal_equations
        for lo in range(0, k, chunk):
            acc[:, :width] += weights[lo : lo + chunk].T @ _factored_products(r, y, lo, lo + chunk, buffer)
    return acc[:, gram_src], acc[:, rhs_src]


def _factored_products(r: FactoredPsi, y: Array, lo: int, hi: int, buffer: Array) -> Array:
    """The products of samples lo…hi whose weighted sums are the normal equations, (K', width)
    in :func:`_factored_layout`'s order, written into the first rows of ``buffer``."""
    head, phi, yc = r.head[lo:hi], r.phi[lo:hi], y[lo:hi]
    basis = None if r.basis is None else r.basis[lo:hi]
    kc, n, h = head.shape
    f = phi.shape[1]
    ia, ib = np.triu_indices(f)
    phi2 = np.take(phi, ia, axis=1) * np.take(phi, ib, axis=1)
    sizes = [h * (h + 1) // 2, h * f * n, phi2.shape[1] * (n * (n + 1) // 2 if basis is not None else 1), h, f * n]
    out = buffer[:kc]
    # each block is written in place: concatenating the broadcast products (not C-ordered)
    # cost 7× the products themselves
    blocks = iter(np.split(out, np.cumsum(sizes)[:-1], axis=1))

    def block(*shape: int) -> Array:
        view = next(blocks)
        view.shape = (kc, *shape)  # raises rather than copies: the writes must land in ``out``
        return view

    if h:
        hu = np.triu_indices(h)
        hth = block(sizes[0])
        hth[:] = np.take(np.matmul(np.swapaxes(head, 1, 2), head).reshape(kc, h * h), hu[0] * h + hu[1], axis=1)
        htb = np.swapaxes(head, 1, 2) if basis is None else np.matmul(np.swapaxes(head, 1, 2), basis)
        np.einsum("kcj,ka->kcaj", htb, phi, out=block(h, f, n))
    else:
        next(blocks), next(blocks)
    if basis is None:
        block(phi2.shape[1])[:] = phi2
    else:
        ju, lu = np.triu_indices(n)
        btb = np.take(np.matmul(np.swapaxes(basis, 1, 2), basis).reshape(kc, n * n), ju * n + lu, axis=1)
        np.einsum("ka,kb->kab", phi2, btb, out=block(phi2.shape[1], btb.shape[1]))
    if h:
        block(h)[:] = np.matmul(yc[:, None, :], head)[:, 0]
    else:
        next(blocks)
    bty = yc if basis is None else np.matmul(yc[:, None, :], basis)[:, 0]
    np.einsum("ka,kj->kaj", phi, bty, out=block(f, n))
    return out


@cache
def _factored_layout(h: int, f: int, n: int, identity: bool) -> tuple[NDArray[np.intp], NDArray[np.intp], int]:
    """Where each entry of the normal matrix (P, P) and of the right-hand side (P,) sits among
    :func:`_factored_products`' columns (``width``, the count, for an entry that is zero).

    Column h + a·n + j of R is φ_a B[:, j], so [RᵀR]_{(a,j),(b,l)} = φ_a φ_b [BᵀB]_{jl}: the
    same product fills (a,j),(b,l) and (a,l),(b,j) and their transposes."""
    p = h + f * n

    def col(a: int, j: int) -> int:
        return h + a * n + j

    src = np.full((p, p), -1, dtype=np.intp)
    idx = 0
    for c in range(h):
        for d in range(c, h):
            src[c, d] = src[d, c] = idx
            idx += 1
    for c in range(h):
        for a in range(f):
            for j in range(n):
                src[c, col(a, j)] = src[col(a, j), c] = idx
                idx += 1
    pairs = [(a, b) for a in range(f) for b in range(a, f)]  # np.triu_indices' order
    for a, b in pairs:
        if identity:
            for j in range(n):
                src[col(a, j), col(b, j)] = src[col(b, j), col(a, j)] = idx
            idx += 1
            continue
        for j in range(n):
            for m in range(j, n):
                for x, z in ((col(a, j), col(b, m)), (col(a, m), col(b, j))):
                    src[x, z] = src[z, x] = idx
                idx += 1
    rhs = np.arange(idx, idx + p, dtype=np.intp)
    width = idx + p
    src[src < 0] = width
    src.flags.writeable = False
    rhs.flags.writeable = False
    return src, rhs, width


def _solve_normal_equations(
    gram: Array, rhs: Array, ridge: float, target: Array | None = None, *, slope: Array | None = None,
) -> Array:
    """Solve (G_m + λ_m I + diag(s_m)) b_m = r_m + (λ_m + s_m) target; ``slope`` (M, P) is the
    absolute penalty s_m on each parameter (the posture-gain ridge), zero when None."""
    m, p = rhs.shape
    diag = np.einsum("mpp->mp", gram)
    # relative ridge: parameters the local data cannot see go to the target (zero, or the
    # global model) instead of to noise
    lam = ridge * (diag.sum(axis=1) / p + 1e-12)
    gram[:, np.arange(p), np.arange(p)] += lam[:, None]
    if slope is not None:
        gram[:, np.arange(p), np.arange(p)] += slope
    if target is not None:  # both ridges pull towards the target (the global model)
        pull = lam[:, None] if slope is None else lam[:, None] + slope
        rhs = rhs + pull * np.asarray(target, dtype=float)[None, :]
    try:
        # the ridge makes every system positive definite: one batched Cholesky checks that,
        # one batched solve (LAPACK gesv over the stack) answers all M at once
        np.linalg.cholesky(gram)
        return cast(Array, np.linalg.solve(gram, rhs[:, :, None])[:, :, 0])  # stubs: floating[Any]
    except np.linalg.LinAlgError:
        pass
    params = np.empty((m, p))
    singular = 0
    for i in range(m):  # one model at a time: which ones are singular
        try:
            params[i] = cho_solve(cho_factor(gram[i]), rhs[i])
        except LinAlgError:
            singular += 1
            params[i] = np.linalg.lstsq(gram[i], rhs[i], rcond=None)[0]
    if singular:  # as scikit-learn's ridge does: say that least squares replaced the exact solve
        warnings.warn(f"{singular} of {m} local models have a singular normal matrix (ridge {ridge:g}); "
                      "using their least-squares solutions instead", stacklevel=3)
    return params


def slope_columns(regressors: str, n: int, *, radius_gain: bool = False) -> Array:
    """Which of Ψ's columns multiply a joint position (the posture gains), a boolean mask (P,).

    ``wiping`` / ``wiping-tilt``: Ψ = [Ψ_κ (2), (φᵀ ⊗ N) with φ = (q, 1)] → columns 2 … 2 + n²;
    ``wiping-radius`` / ``wiping-tilt-radius``: Ψ_κ has 4 columns (ω, k, β, γ) → columns 4 … 4 + n²;
    with ``radius_gain`` also γ (column 3), the gain on the context radius r as G is on q.
    ``linear`` / ``linear-no-circle``: Ψ = φᵀ ⊗ I with φ = (q, [c_ρ,] 1) → columns 0 … n².

    γ is left out by default: ridged like a posture gain it shrinks sample_logs' global model from
    α = 0.01 (the demonstrators' law: one asked radius for all) to α = 0.23, and the
    leave-one-orientation-out replays preferred it free (benchmarks/results/README.md, issue 12);
    where one local model sees one context radius the relative ridge still sends the undetermined
    split of β and γ to the global model's.
    """
    head = CIRCLE_COLUMNS.get(regressors, 0)
    p = {"linear": n * (n + 3), "linear-no-circle": n * (n + 1)}.get(regressors, head + n * (n + 1))
    mask = np.zeros(p, dtype=bool)
    mask[head : head + n * n] = True
    if radius_gain and regressors in RADIUS_LEARNT:
        mask[3] = True
    return mask


def posture_pull_gains(gram: Array, rhs: Array, regressors: str, n: int) -> Array:
    """The prior mean (P,) of the global model for ``posture_prior="pull"``: zero but for the
    posture gains, set to −g·I, where g comes from fitting the restricted model "every posture
    gain matrix is −g·I" (a pull towards one rest posture at one rate; every other parameter
    free) to the global model's normal equations ``gram`` (P, P), ``rhs`` (P,); g < 0 (data that
    push away from every posture) gives the zero prior.

    Why: under a surface constraint each sample shows π only in the surface's null space, and a
    test surface's postures are visited only by demonstrations on nearby surfaces, which hide the
    same directions; the n² gains are not determined there, while the one rate g is determined by
    every sample. The paper's tertiary task "reach a comfortable configuration" (Section IV) is
    this restricted model; the posture-gain ridge lets each model's data move away from it.
    """
    return np.where(slope_columns(regressors, n), restricted_pull_model(gram, rhs, regressors, n), 0.0)


def restricted_pull_model(gram: Array, rhs: Array, regressors: str, n: int) -> Array:
    """The restricted model of :func:`posture_pull_gains` itself (P,): every posture gain matrix −g·I
    and every other parameter free, solved on the normal equations ``gram`` (P, P), ``rhs`` (P,);
    with g < 0 the gains are zero and the rest is solved again without them."""
    p = rhs.shape[0]
    head = CIRCLE_COLUMNS.get(regressors, 0)  # the gains are columns head … head + n², q_j-major
    diagonal = head + (n + 1) * np.arange(n)
    free = np.setdiff1d(np.arange(p), head + np.arange(n * n))
    t = np.zeros((p, free.size + 1))
    t[free, np.arange(free.size)] = 1.0
    t[diagonal, free.size] = -1.0
    reduced = _solve_normal_equations((t.T @ gram @ t)[None], (t.T @ rhs)[None], GLOBAL_RIDGE)[0]
    out = np.zeros(p)
    if reduced[-1] >= 0:
        out[free], out[diagonal] = reduced[:-1], -reduced[-1]
    else:  # data that push away from every posture: no pull at all
        out[free] = _solve_normal_equations(gram[np.ix_(free, free)][None], rhs[free][None], GLOBAL_RIDGE)[0]
    return out


@dataclass(frozen=True)
class Observability:
    """What each local model's data hide of the posture part's output, for ``posture_prior="pull-hidden"``.

    The posture gains reach sample k's output through the regressors' basis B_k (N_ρ for the wiping
    family, I for linear) and are observed through the projector P_k the method fits against (Ñ_k
    for LWCPL, ns_ũ's line for LWCCL, I for DPL). What the basis carries and the projector removes,
    B_kᵀ(I − P_kᵀP_k)B_k, is what that sample hides; model m hides H_m = Σ_k w_km B_kᵀ(I − P_kᵀP_k)B_k
    / Σ_k w_km (a direction the basis itself removes is not hidden, and DPL hides nothing). The
    statistics are sums over samples, so a leave-one-group-out fold subtracts its group's (:meth:`minus`).
    """

    hidden: Array  # (M, n, n): Σ_k w_km B_kᵀ(I − P_kᵀP_k)B_k
    q_sum: Array   # (M, n): Σ_k w_km q_k
    q2_sum: Array  # (M, n): Σ_k w_km q_k²
    weight: Array  # (M,): Σ_k w_km

    @classmethod
    def of(cls, psi: FactoredPsi, projectors: Array | None, q: Array, weights: Array) -> Observability:
        """The statistics of the regressors ``psi`` (unprojected) observed through ``projectors`` (K, n, n;
        None: the identity) at ``q`` (K, n) under the local models' weights (K, M)."""
        k, n = q.shape
        m = weights.shape[1]
        with one_blas_thread():  # K × M products with n² columns: threads only spin, as in normal_equations
            if projectors is None:
                hidden = np.zeros((m, n, n))
            else:
                lost = np.eye(n)[None] - np.matmul(projectors.transpose(0, 2, 1), projectors)
                if psi.basis is not None:
                    lost = np.matmul(np.matmul(psi.basis.transpose(0, 2, 1), lost), psi.basis)
                hidden = (weights.T @ lost.reshape(k, n * n)).reshape(m, n, n)
            return cls(hidden, weights.T @ q, weights.T @ q**2, weights.sum(axis=0))

    def minus(self, other: Observability) -> Observability:
        """These statistics without ``other``'s samples."""
        return Observability(self.hidden - other.hidden, self.q_sum - other.q_sum, self.q2_sum - other.q2_sum,
                             self.weight - other.weight)

    def penalty(self, glob: Array, rate: float, head: int, n: int) -> tuple[Array, Array]:
        """The hidden-direction penalty (M, P, P) and its target (M, P) for the global model ``glob`` (P,)
        and the restricted model's pull ``rate`` g ≥ 0.

        Model m's affine posture map (gains G and offset c: the features q and 1, columns head + a·n + j
        for feature a and output j) pays Σ_k w_km · tr(H_m Δ S_m Δᵀ), Δ = [G − G_t, c − c_t], with
        S_m = [[v_m I + ε q̄q̄ᵀ, ε q̄], [ε q̄ᵀ, ε]] (q̄ = q̄_m the model's weighted mean posture, v_m its
        weighted posture variance, mean over joints, rad²; ε = :data:`HIDDEN_ANCHOR`): v_m · tr(ΔGᵀ H ΔG)
        on the gains, and ε · ‖ΔG q̄ + Δc‖²_H on the prediction at q̄. So in the directions it hides the
        model's gains are pulled towards G_t = −g·I, and where no sample shows a direction its offset
        goes where the global model's prediction at q̄_m puts it, c_t = c_glob + (G_glob + g·I) q̄_m,
        consistently with those gains (not to the ridge target: zero, or an offset that belongs to other
        gains). The offset term is a tie-break (ε small): where the data show a direction at all, they
        place the offset. Other features (the linear family's circle context) are left to the other
        ridges.

        Why v_m: a gain in an output direction the model's data hide with share h is weighed by the
        data with (1 − h)·var(q_a) and by this penalty with h·v_m, so the prior takes over as h grows,
        at about h = ½ where var(q_a) = v_m, at any scale of the postures, and no strength is left to
        choose (a leave-one-orientation-out figure could not choose it: it scores the held-out
        orientation in the directions its own constraint shows)."""
        m, p = self.weight.shape[0], glob.shape[0]
        w = np.maximum(self.weight, 1e-300)
        mean = self.q_sum / w[:, None]
        variance = np.maximum(self.q2_sum / w[:, None] - mean**2, 0.0).mean(axis=1)
        eps = HIDDEN_ANCHOR
        second = np.zeros((m, n + 1, n + 1))
        second[:, :n, :n] = variance[:, None, None] * np.eye(n)[None] + eps * np.einsum("mi,mj->mij", mean, mean)
        second[:, :n, n] = second[:, n, :n] = eps * mean
        second[:, n, n] = eps
        features = (p - head) // n
        cols = [head + a * n + np.arange(n) for a in (*range(n), features - 1)]  # q's gains, then the offset
        idx = np.concatenate(cols)
        block = np.einsum("mab,mjl->majbl", second, self.hidden).reshape(m, (n + 1) * n, (n + 1) * n)
        out = np.zeros((m, p, p))
        out[:, idx[:, None], idx[None, :]] = block
        gains = glob[head : head + n * n].reshape(n, n).T  # output × input
        target = np.zeros((m, p))
        target[:, head : head + n * n] = (-rate * np.eye(n)).T.reshape(-1)
        target[:, cols[-1]] = glob[cols[-1]][None, :] + mean @ (gains + rate * np.eye(n)).T
        return out, target


def _context_arrays(k: int, centre: Any, radius: Any, context: WipingContext | None) -> tuple[Array, Array]:
    if context is not None:
        centre, radius = context.centre, context.radius
    if centre is None:
        raise UsageError("the policy regressors need the circle centre (a WipingContext or centre=)")
    centre = np.broadcast_to(np.asarray(centre, dtype=float), (k, 3))
    radius = np.broadcast_to(np.asarray(0.0 if radius is None else radius, dtype=float), (k,))
    return centre, radius


#: every attribute :meth:`LocallyWeightedPolicy.fit` sets (and a policy artifact restores)
FITTED = ("fields_", "params_", "global_params_", "coverage_", "n_models_", "n_samples_", "train_demos_",
          "held_out_", "demo_circles_", "context_radii_")


class LocallyWeightedPolicy:
    """LWCPL / LWCCL / DPL policy with linear or wiping regressors (scikit-learn style).

    Parameters (the robot and the settings) are stored by ``__init__`` and checked by ``fit``;
    ``fit`` sets every learned attribute (:data:`FITTED`, ending in ``_``), including where the
    data came from: the training and held-out demonstrations' names and their circles, as
    scikit-learn's ``fit`` records ``feature_names_in_``. So a policy fresh from ``fit`` and one
    read back from its artifact are the same object to every consumer.
    """

    def __init__(
        self,
        robot: Robot,
        *,
        method: str = "lwcpl",
        regressors: str = "wiping-tilt",
        min_weight: float = 0.7,
        initial_models: int = 25,
        max_models: int = 300,
        width: float = 2.0,
        ridge: float = 1e-8,
        seed: int = 0,
        fields: ReceptiveFields | None = None,
        prior_weight: float = 0.0,
        ridge_target: str = "global",
        slope_ridge: float = SLOPE_RIDGE,
        placement: str = "grow",
        ridge_per_model: str = "fit",
        posture_prior: str = POSTURE_PRIOR,
        context_radius: str = latent.CONTEXT_RADIUS,
    ) -> None:
        self.robot = robot
        self.method = method
        self.regressors = regressors
        self.min_weight = min_weight
        self.initial_models = initial_models
        self.max_models = max_models
        self.width = width
        self.ridge = ridge
        self.seed = seed
        self.fields = fields
        self.prior_weight = prior_weight
        self.ridge_target = ridge_target
        self.slope_ridge = slope_ridge
        self.placement = placement
        self.ridge_per_model = ridge_per_model
        self.posture_prior = posture_prior
        self.context_radius = context_radius

    def check_params(self) -> None:
        """Raise UsageError for a parameter no fit can use (the same check as :meth:`fit`'s)."""
        self._check_params()

    def _check_params(self) -> None:
        if self.method not in METHODS:
            raise UsageError(f"unknown method {self.method!r}; expected one of {', '.join(METHODS)}")
        check_psi(self.regressors)
        if not 0.0 < self.min_weight < 1.0:
            raise UsageError(f"min_weight must be in (0, 1), got {self.min_weight}", params=("min_weight",))
        if self.max_models < 1 or self.initial_models < 1:
            raise UsageError("max_models and the initial model count must be at least 1", params=("max_models",))
        if self.width <= 0:
            raise UsageError(f"width must be positive, got {self.width}", params=("width",))
        if not (math.isfinite(self.prior_weight) and self.prior_weight >= 0):
            raise UsageError(f"prior_weight must be ≥ 0, got {self.prior_weight}", params=("prior_weight",))
        if self.posture_prior not in POSTURE_PRIORS:
            raise UsageError(f"unknown posture_prior {self.posture_prior!r}; expected one of {', '.join(POSTURE_PRIORS)}",
                             params=("posture_prior",))
        if self.context_radius not in latent.CONTEXT_RADII:
            raise UsageError(f"unknown context_radius {self.context_radius!r}; expected one of "
                             f"{', '.join(latent.CONTEXT_RADII)}", params=("context_radius",))
        if self.ridge_target not in RIDGE_TARGETS:
            raise UsageError(f"unknown ridge_target {self.ridge_target!r}; expected one of {', '.join(RIDGE_TARGETS)}", params=("ridge_target",))
        if not (math.isfinite(self.ridge) and self.ridge >= 0):
            raise UsageError(f"ridge must be ≥ 0, got {self.ridge}", params=("ridge",))
        if not (math.isfinite(self.slope_ridge) and self.slope_ridge >= 0):
            raise UsageError(f"slope_ridge must be ≥ 0, got {self.slope_ridge}", params=("slope_ridge",))
        if self.placement not in PLACEMENTS:
            raise UsageError(f"unknown placement {self.placement!r}; expected one of {', '.join(PLACEMENTS)}",
                             params=("placement",))
        if self.ridge_per_model not in RIDGE_PER_MODEL:
            raise UsageError(f"unknown ridge_per_model {self.ridge_per_model!r}; expected one of "
                             f"{', '.join(RIDGE_PER_MODEL)}", params=("ridge_per_model",))
        if self.ridge_per_model == "condition" and self.ridge >= 1:
            raise UsageError(f"ridge_per_model condition needs ridge < 1 (a bound on λ_min / λ_max), got {self.ridge}",
                             params=("ridge",))
        if self.posture_prior == "pull" and not self.uses_global:
            raise UsageError("posture_prior 'pull' acts through the global model, which is fitted only with "
                             "ridge_target 'global' or prior_weight > 0", params=("posture_prior", "ridge_target", "prior_weight"))

    @property
    def uses_global(self) -> bool:
        """Whether a global model (all samples, weight 1) is fitted: as the prior, the ridge target, or
        (``posture_prior="pull-hidden"``) the restricted model the local models keep where their data hide."""
        return self.prior_weight > 0 or self.ridge_target == "global" or self.posture_prior == "pull-hidden"

    @property
    def uses_latent_radii(self) -> bool:
        """Whether the fit estimates each circle's context radius (:mod:`lwcpl_cli.context_radius`): asked,
        and the regressors' circle gain alone multiplies the radius."""
        return self.context_radius == "latent" and self.regressors in latent.LATENT_FAMILIES

    def latent_radius(self, centre: Any, radius: float) -> float:
        """The radius the fit estimated for a training circle (``centre`` (3,), measured ``radius``), or
        ``radius`` itself for a circle the fit did not see or did not estimate."""
        for row in getattr(self, "context_radii_", np.zeros((0, 5))):
            if np.allclose(row[:3], centre, rtol=0, atol=1e-12) and abs(row[3] - float(radius)) <= 1e-12:
                return float(row[4])
        return float(radius)

    def fit(
        self,
        q: Array,
        y: Array,
        projectors: Array | None = None,
        *,
        centre: Array | None = None,
        radius: Array | float | None = None,
        states: ToolStates | None = None,
        demos: Sequence[str] = (),
        held_out: Sequence[str] = (),
        circles: Mapping[str, WipingContext] | None = None,
    ) -> LocallyWeightedPolicy:
        """Learn π̃: grow the receptive fields over ``q`` and solve every local model (eqs. 17-24).

        Parameters
        ----------
        q : ndarray of shape (K, n)
            Joint configurations, rad.
        y : ndarray of shape (K, n)
            Targets, rad/s: the null-space parts ns_u for ``lwcpl`` and ``lwccl``, the actions
            u for ``dpl``.
        projectors : ndarray of shape (K, n, n), optional
            The estimated null-space projectors Ñ; needed by ``lwcpl``, unused otherwise.
        centre : ndarray of shape (3,) or (K, 3), optional
            The wiping circle's centre, m, world frame; needed by the wiping regressors.
        radius : float or ndarray of shape (K,), optional
            The wiping circle's radius, m.
        states : ToolStates, optional
            The tool states at ``q`` when the caller has them already (no kinematics pass then).
        demos, held_out : sequence of str
            Names of the demonstrations ``q`` comes from and of those left out for evaluation;
            recorded as ``train_demos_`` and ``held_out_``.
        circles : mapping of str to WipingContext, optional
            The circle of each demonstration, training and held out (they set the simulator's
            defaults); recorded as ``demo_circles_``.

        Returns
        -------
        LocallyWeightedPolicy
            ``self``, with ``fields_`` (M centres and widths (M, n)), ``params_`` (M, p),
            ``global_params_`` (p,) or None, ``coverage_``, ``n_models_``, ``n_samples_`` and
            the three above (:data:`FITTED`).

        Raises
        ------
        EstimationError
            q and y of other shapes, or NaN or inf in them (exit 6).
        UsageError
            A parameter out of range, or ``lwcpl`` without ``projectors`` (exit 2).
        """
        self._check_params()
        q, y = np.asarray(q, dtype=float), np.asarray(y, dtype=float)
        if q.shape != y.shape or q.ndim != 2:
            raise EstimationError(f"expected q and y of the same shape (K, n), got {q.shape} and {y.shape}")
        if not (np.isfinite(q).all() and np.isfinite(y).all()):
            raise EstimationError("training data hold NaN or infinite values")
        psi = self._psi_factors(q, centre, radius, None, states)
        proj = projection_targets(self.method, y, projectors)
        r = psi.project(proj)
        fields = self.fields or self._place_fields(q)
        weights = fields.weights(q)
        self.fields_ = fields
        self.coverage_ = float(weights.max(axis=1).min())
        self.n_models_ = fields.n_models
        w_all = self._with_global(weights)
        gram, rhs = normal_equations(r, y, w_all)  # one GEMM for the local models and the global one
        radii = self._follow_latent(r, y, gram, rhs, w_all, centre, radius, self.slope_ridge)
        self.context_radii_ = np.zeros((0, 5)) if radii is None else radii.table
        seen = Observability.of(psi, proj, q, weights) if self.posture_prior == "pull-hidden" else None
        self.global_params_, self.params_ = self._solve(gram, rhs, w_all.sum(axis=0), self.slope_ridge, q.shape[1],
                                                        seen=seen)
        self.n_samples_ = int(q.shape[0])
        self.train_demos_ = list(demos)
        self.held_out_ = list(held_out)
        self.demo_circles_ = dict(circles or {})
        if self.coverage_ < self.min_weight:
            warnings.warn(
                f"receptive fields reach a coverage of {self.coverage_:.2f} < --min-weight {self.min_weight} "
                f"with --max-models {self.max_models}; raise --max-models or --width",
                stacklevel=2,
            )
        return self

    def choose_slope_ridge(
        self,
        q: Array,
        y: Array,
        projectors: Array | None,
        groups: Array,
        grid: Sequence[float] = SLOPE_RIDGE_GRID,
        *,
        centre: Array | None = None,
        radius: Array | float | None = None,
        states: ToolStates | None = None,
    ) -> dict[float, float]:
        """Set ``slope_ridge`` to the value of ``grid`` with the least leave-one-group-out error
        (:meth:`slope_ridge_errors`, arguments alike; ties: the smaller ridge) and return the errors."""
        errors = self.slope_ridge_errors(q, y, projectors, groups, grid, centre=centre, radius=radius, states=states)
        self.slope_ridge = min(errors, key=lambda c: (errors[c], c))
        return errors

    def slope_ridge_errors(
        self,
        q: Array,
        y: Array,
        projectors: Array | None,
        groups: Array,
        slope_ridges: Sequence[float],
        *,
        centre: Array | None = None,
        radius: Array | float | None = None,
        states: ToolStates | None = None,
    ) -> dict[float, float]:
        """Leave-one-group-out error of these settings for each posture-gain ridge in ``slope_ridges``.

        The receptive fields are placed on all of ``q`` (as :meth:`fit` does, or ``fields``); then
        for each group (a training demonstration: one surface orientation) the models are solved
        without its samples — the full normal equations minus the group's, so every group costs one
        batched solve, not a refit — and scored on them: Σ‖P_k Ψ_k b̄_k − y_k‖², b̄_k the fields'
        mix of the models at sample k (for ``lwcpl``: the held-out orientation's observed ns_ũ
        against Ñ π̃), summed over groups and divided by Σ‖y_k‖². The fields are placed once, so
        with ``choose_slope_ridge`` and no ``fields`` :meth:`fit` places them a second time. With
        ``context_radius="latent"`` each fold estimates the other groups' circles' radii without the held-out
        group, at the fold's posture-gain ridge, as a refit does; the held-out group is scored at its measured
        radius (its own would be fitted on the samples it is scored on).
        Arguments as :meth:`fit`, plus ``groups`` (K,), a label per sample.

        Returns
        -------
        dict
            {slope_ridge: relative held-out error}.
        """
        self._check_params()
        q, y, groups = np.asarray(q, dtype=float), np.asarray(y, dtype=float), np.asarray(groups)
        if groups.shape != (q.shape[0],) or np.unique(groups).size < 2:
            raise UsageError("leave-one-group-out needs a group label per sample and at least two groups")
        proj = projection_targets(self.method, y, projectors)
        psi = self._psi_factors(q, centre, radius, None, states)
        r = psi.project(proj)
        fields = self.fields or self._place_fields(q)
        weights = fields.weights(q)
        w_all = self._with_global(weights)
        masks = [groups == label for label in np.unique(groups)]
        rows = [r.take(g) for g in masks]
        sums_of = [normal_equations(r_g, y[g], w_all[g]) for r_g, g in zip(rows, masks, strict=True)]
        gram, rhs = (np.sum([e[i] for e in sums_of], axis=0) for i in (0, 1))
        seen = Observability.of(psi, proj, q, weights) if self.posture_prior == "pull-hidden" else None
        parts = [(g, r_g, gram_g, rhs_g, w_all[g].sum(axis=0),
                  None if seen is None else seen.minus(Observability.of(psi.take(g), None if proj is None else proj[g],
                                                                        q[g], weights[g])))
                 for g, r_g, (gram_g, rhs_g) in zip(masks, rows, sums_of, strict=True)]
        sums = w_all.sum(axis=0)
        centre_a, radius_a = _context_arrays(len(q), centre, radius, None)
        others = {id(g): (r.take(~g), ~g) for g in masks} if self.uses_latent_radii else {}
        out = {}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # a field on the held-out group alone has no data left
            for c in slope_ridges:
                err = 0.0
                for g, r_g, gram_g, rhs_g, sums_g, seen_g in parts:
                    gram_f, rhs_f = gram - gram_g, rhs - rhs_g
                    if self.uses_latent_radii:  # the other groups' circles estimated without this one, as a refit
                        r_f, keep = others[id(g)]
                        self._follow_latent(r_f, y[keep], gram_f, rhs_f, w_all[keep], centre_a[keep], radius_a[keep],
                                            float(c))
                    glob, params = self._solve(gram_f, rhs_f, sums - sums_g, float(c), q.shape[1], seen=seen_g)
                    w = weights[g]
                    if glob is not None and self.prior_weight > 0:
                        mix = (w @ params + self.prior_weight * glob[None, :]) / (w.sum(axis=1, keepdims=True) + self.prior_weight)
                    else:
                        mix = (w / np.maximum(w.sum(axis=1, keepdims=True), 1e-300)) @ params
                    err += float(np.sum((r_g.apply(mix) - y[g]) ** 2))
                out[float(c)] = err / float(np.sum(y**2))
        return out

    def _follow_latent(self, r: FactoredPsi, y: Array, gram: Array, rhs: Array, weights: Array, centre: Any,
                       radius: Any, slope_ridge: float) -> latent.LatentRadii | None:
        """With ``context_radius="latent"``: estimate the circles' radii from the projected regressors ``r`` at the
        measured radii and move every model's normal equations ``gram``, ``rhs`` (built there with ``weights``,
        the global model last when fitted) to them, in place; the radii, or None when none were estimated.
        The global model is solved as the fit solves it but for the posture prior (its gains pulled towards
        zero, as the posture-gain ``slope_ridge`` does)."""
        if not self.uses_latent_radii:
            return None
        k, n = y.shape
        if self.uses_global:
            glob_gram, glob_rhs = gram[-1].copy(), rhs[-1].copy()
        else:
            g1, r1 = normal_equations(r, y, np.ones((k, 1)))
            glob_gram, glob_rhs = g1[0], r1[0]
        slope = slope_ridge * k * slope_columns(self.regressors, n)[None, :] if slope_ridge > 0 else None

        def solve(g: Array, b: Array) -> Array:
            return _solve_normal_equations(g[None].copy(), b[None], GLOBAL_RIDGE, slope=slope)[0]

        centre_a, radius_a = _context_arrays(k, centre, radius, None)
        with one_blas_thread():  # small products and one K × M product of P + 2 columns, as normal_equations'
            radii = latent.estimate(r, y, glob_gram, glob_rhs, np.asarray(centre_a, float),
                                    np.asarray(radius_a, float), solve)
            if radii is not None:
                latent.follow(gram, rhs, weights, radii)
        return radii

    def _place_fields(self, q: Array) -> ReceptiveFields:
        """The receptive fields over ``q`` by ``placement``."""
        if self.placement == "grow":
            return fit_receptive_fields(q, min_weight=self.min_weight, initial_models=self.initial_models,
                                        max_models=self.max_models, width=self.width, seed=self.seed)
        return kmeans_receptive_fields(q, models=self.max_models, widths=self.placement.split("-")[1],
                                       width=self.width, seed=self.seed)

    def _with_global(self, weights: Array) -> Array:
        """The weights (K, M) with the global model's (all ones) as column M when one is fitted."""
        return np.hstack([weights, np.ones((weights.shape[0], 1))]) if self.uses_global else weights

    def _solve(self, gram: Array, rhs: Array, weight_sums: Array, slope_ridge: float, n: int, *,
               seen: Observability | None = None) -> tuple[Array | None, Array]:
        """(global model (P,) or None, local models (M, P)) from the normal equations of every model
        (the global one last when fitted), each model's summed weight and the joint count n; with
        ``seen`` (``posture_prior="pull-hidden"``) the local models' hidden-direction penalty;
        ``gram`` is overwritten."""
        # posture-gain ridge: slope_ridge (rad²) per unit of a model's weight, so a gain of g 1/s
        # costs as much as a velocity error of g·√slope_ridge rad/s on each of its samples
        slope = None
        if slope_ridge > 0:
            slope = slope_ridge * weight_sums[:, None] * slope_columns(self.regressors, n)[None, :]
        m = gram.shape[0] - (1 if self.uses_global else 0)
        glob: Array | None = None
        restricted: Array | None = None
        if self.uses_global:
            prior: Array | None = None
            if self.posture_prior != "zero":  # both pulls: the global model's gains towards −g·I
                restricted = restricted_pull_model(gram[m], rhs[m], self.regressors, n)
                prior = np.where(slope_columns(self.regressors, n), restricted, 0.0)  # = posture_pull_gains
            glob = _solve_normal_equations(gram[m:], rhs[m:], GLOBAL_RIDGE, prior,
                                           slope=None if slope is None else slope[m:])[0]
        target = glob if self.ridge_target == "global" else None
        local_slope = None if slope is None else slope[:m]
        gram, rhs = gram[:m], rhs[:m]
        if seen is not None and restricted is not None and glob is not None:  # pull-hidden: the pull holds where the data hide
            head = CIRCLE_COLUMNS.get(self.regressors, 0)
            rate = -float(restricted[head])  # the restricted model's gains are −g·I
            penalty, goal = seen.penalty(glob, rate, head, n)
            gram += penalty
            rhs = rhs + np.einsum("mpq,mq->mp", penalty, goal)
        if self.ridge_per_model == "fit":
            return glob, _solve_normal_equations(gram, rhs, self.ridge, target, slope=local_slope)
        # a ridge per local model: an absolute diagonal penalty beside the posture gains' (both pulled
        # towards the target, as the relative ridge is), the relative ridge off
        lam = local_ridges(gram, weight_sums[:m], self.ridge, self.ridge_per_model, slope=local_slope)
        extra = lam[:, None] + (0.0 if local_slope is None else local_slope)
        return glob, _solve_normal_equations(gram, rhs, 0.0, target, slope=np.broadcast_to(extra, rhs.shape))

    def _psi(self, q: Array, centre: Any, radius: Any, context: WipingContext | None, states: ToolStates | None) -> Array:
        """Ψ at ``q``, shape (K, n, P)."""
        return self._psi_factors(q, centre, radius, context, states).dense()

    def _psi_factors(
        self, q: Array, centre: Any, radius: Any, context: WipingContext | None, states: ToolStates | None
    ) -> FactoredPsi:
        """Ψ at ``q`` in its factors: R = PΨ, the normal equations and π̃ never need the dense
        Kronecker block (issue 13)."""
        if self.regressors in CIRCLE_FREE and centre is None and context is None:
            centre = np.zeros(3)  # not used by these regressors
        centre_a, radius_a = _context_arrays(q.shape[0], centre, radius, context)
        states = states if states is not None else tool_states(self.robot, q)
        return psi_factors(self.regressors)(PolicyFeatures(q, states, centre_a, radius_a))

    def predict(
        self,
        q: Array,
        context: WipingContext | None = None,
        *,
        centre: Array | None = None,
        radius: Array | float | None = None,
        states: ToolStates | None = None,
    ) -> Array:
        """π̃(x) at each row of ``q``: the receptive fields' normalised mix of local models.

        Parameters
        ----------
        q : ndarray of shape (K, n) or (n,)
            Joint configurations, rad.
        context : WipingContext, optional
            The circle centre (3,) and radius the wiping regressors need; or give ``centre``
            and ``radius``.
        centre : ndarray of shape (3,) or (K, 3), optional
            The wiping circle's centre, m, world frame.
        radius : float or ndarray of shape (K,), optional
            The wiping circle's radius, m.
        states : ToolStates, optional
            The tool states at ``q`` when the caller has them already.

        Returns
        -------
        ndarray of shape (K, n)
            π̃, rad/s. Far from every field (weights underflow) the nearest field's model.

        Raises
        ------
        NotFittedError
            Before :meth:`fit` (or :func:`~lwcpl_cli.artifacts.policy.read_policy`).
        """
        if not hasattr(self, "params_"):
            raise NotFittedError("this policy is not fitted yet; call fit() or read a policy artifact")
        q = np.atleast_2d(np.asarray(q, dtype=float))
        psi = self._psi_factors(q, centre, radius, context, states)
        w = self.fields_.weights(q)
        g = self.global_params_
        if g is not None and self.prior_weight > 0:
            # the global model takes part in the normalised mix with the constant weight
            # prior_weight (LWPR's default model): far from every field π̃ becomes it
            mix = (w @ self.params_ + self.prior_weight * g[None, :]) / (w.sum(axis=1, keepdims=True) + self.prior_weight)
            return psi.apply(mix)
        total = w.sum(axis=1, keepdims=True)
        # far from every centre the normalised mix is 0/0: fall back to the nearest model
        far = total[:, 0] < 1e-300
        if far.any():
            w[far] = np.eye(w.shape[1])[np.argmin(self.fields_.distances(q[far]), axis=1)]
            total = w.sum(axis=1, keepdims=True)
        mix = (w / total) @ self.params_
        return psi.apply(mix)
