"""Policy learning errors of Table II, and the ones computable from observations alone.

All ground-truth metrics are normalised by K·σ²_π, σ²_π the summed per-dimension variance
of the true policy π over the evaluated samples (arrays of shape (K, n)):

- nUPE = Σ ‖π − π̃‖² / (K σ²_π)                               (unconstrained policy error)
- nCPE = Σ ‖ns_u − N π̃‖² / (K σ²_π)                           (constrained policy error)
- nCCE = Σ ‖ns_u − (ns_u ns_uᵀ / ‖ns_u‖²) π̃‖² / (K σ²_π)      (constraint-consistent error)

Without ground truth the same forms are taken with the estimated ns_ũ and Ñ, normalised by
the variance of ns_ũ: how much of the observed null-space motion the policy reproduces.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from lwcpl_cli.errors import UsageError

Array = NDArray[np.float64]


def policy_variance(pi: Array) -> float:
    """σ²_π: the summed per-dimension variance of π over the samples."""
    return float(np.var(pi, axis=0).sum())


def _normalised(err: Array, k: int, var: float) -> float:
    return float(np.einsum("ki,ki->", err, err) / (k * var)) if var > 0 else float("nan")


def project(projectors: Array, v: Array) -> Array:
    return np.einsum("kij,kj->ki", projectors, v)


def one_d_projection(ns: Array, v: Array) -> Array:
    """(ns nsᵀ/‖ns‖²) v per sample; zero where ns is zero."""
    norm2 = np.einsum("ki,ki->k", ns, ns)
    coef = np.einsum("ki,ki->k", ns, v) / np.where(norm2 > 0, norm2, np.inf)
    return ns * coef[:, None]


def nupe(pi: Array, pi_hat: Array) -> float:
    """nUPE of π̃ ``pi_hat`` against the true π ``pi``, both (K, n)."""
    return _normalised(pi - pi_hat, pi.shape[0], policy_variance(pi))


def ncpe(ns: Array, projectors: Array, pi_hat: Array, pi: Array) -> float:
    """nCPE: ns (K, n) against N π̃ with the projectors N (K, n, n); normalised by π (K, n)."""
    return _normalised(ns - project(projectors, pi_hat), ns.shape[0], policy_variance(pi))


def ncce(ns: Array, pi_hat: Array, pi: Array) -> float:
    """nCCE: ns (K, n) against π̃ projected on each ns's line; normalised by π (K, n)."""
    return _normalised(ns - one_d_projection(ns, pi_hat), ns.shape[0], policy_variance(pi))


def truth_metrics(pi: Array, ns: Array, projectors: Array, pi_hat: Array) -> dict[str, float]:
    """nUPE, nCPE, nCCE of Table II against the ground truth.

    Parameters
    ----------
    pi : ndarray of shape (K, n)
        The true unconstrained policy π at the samples.
    ns : ndarray of shape (K, n)
        The true null-space part ns_u = N π of the actions.
    projectors : ndarray of shape (K, n, n)
        The true null-space projectors N.
    pi_hat : ndarray of shape (K, n)
        The learned policy π̃ at the same samples.

    Returns
    -------
    dict
        {"nUPE", "nCPE", "nCCE"}: floats, each normalised by K σ²_π (NaN when π is constant).
    """
    return {"nUPE": nupe(pi, pi_hat), "nCPE": ncpe(ns, projectors, pi_hat, pi), "nCCE": ncce(ns, pi_hat, pi)}


def observed_metrics(ns_hat: Array, n_hat: Array, pi_hat: Array) -> dict[str, float]:
    """nCPE and nCCE from observations alone: the estimated ns_ũ and Ñ in place of the truth.

    Parameters
    ----------
    ns_hat : ndarray of shape (K, n)
        The estimated null-space parts ns_ũ of the actions.
    n_hat : ndarray of shape (K, n, n)
        The estimated projectors Ñ.
    pi_hat : ndarray of shape (K, n)
        The learned policy π̃ at the same samples.

    Returns
    -------
    dict
        {"obs_nCPE", "obs_nCCE"}: floats normalised by K times the summed variance of ns_ũ.
    """
    k, var = ns_hat.shape[0], policy_variance(ns_hat)
    return {
        "obs_nCPE": _normalised(ns_hat - project(n_hat, pi_hat), k, var),
        "obs_nCCE": _normalised(ns_hat - one_d_projection(ns_hat, pi_hat), k, var),
    }


#: the gates of ``lwcpl evaluate``: parameter name -> pooled metric it bounds from above
GATES = {"max_nupe": "nUPE", "max_ncpe": "nCPE", "max_ncce": "nCCE", "max_obs_ncpe": "obs_nCPE"}
#: gates that need ground truth (the others are computed from the observations alone)
TRUTH_GATES = ("max_nupe", "max_ncpe", "max_ncce")


def failed_gates(pooled: dict[str, float], gates: dict[str, float | None]) -> dict[str, str]:
    """The gates of ``gates`` (names of :data:`GATES`, None: not asked) that ``pooled`` fails,
    each with one line that says why.

    Any metric that is not a finite number fails every gate (NaN > limit would be false).
    """
    bad = [k for k, v in pooled.items() if not np.isfinite(v)]
    out = {}
    for name, limit in gates.items():
        if limit is None:
            continue
        key = GATES[name]
        if key not in pooled:
            raise UsageError(f"{name} needs {key}, which needs ground truth", params=(name,))
        value = pooled[key]
        if not np.isfinite(value):
            out[name] = f"{key} is {value} (not a finite number), which fails {name} {limit:g}"
        elif value > limit:
            out[name] = f"{key} = {value:.4g} exceeds {name} {limit:g}"
        elif bad:
            out[name] = f"{key} = {value:.4g} is within {name} {limit:g}, but {', '.join(bad)} is not a finite number"
    return out
