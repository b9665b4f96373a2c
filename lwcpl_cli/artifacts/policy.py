"""The policy artifact (``schemas/policy.schema.json``)."""

from __future__ import annotations

from typing import Any

import h5py
import numpy as np

from lwcpl_cli.artifacts.hdf5 import PathLike, check_finite, get_attr, open_artifact, robot_attrs, write_artifact
from lwcpl_cli.errors import ArtifactError, LwcplError
from lwcpl_cli.locally_weighted import LocallyWeightedPolicy, ReceptiveFields, WipingContext
from lwcpl_cli.robots import robot_from_description

KIND = "policy"
_PARAMS = ("method", "regressors", "min_weight", "width", "ridge", "seed", "slope_ridge", "prior_weight", "ridge_target")
#: settings added after schema 2 was first written: optional, and a policy without them was fitted with these
#: values (the defaults of its time; the posture prior's default has been pull-hidden since issue 12's eighth session,
#: the context radius's latent since its ninth)
_OPTIONAL_PARAMS = {"placement": "grow", "ridge_per_model": "fit", "posture_prior": "zero",
                    "context_radius": "measured"}


def write_policy(
    path: PathLike,
    policy: LocallyWeightedPolicy,
    *,
    force: bool = False,
    provenance: dict[str, Any] | None = None,
) -> None:
    """Write a fitted policy: its robot, settings and every fitted attribute (see :func:`read_policy`)."""
    robot = policy.robot.describe()
    attrs: dict[str, Any] = {**(provenance or {}), **robot_attrs(robot)}
    attrs.update({k: getattr(policy, k) for k in (*_PARAMS, *_OPTIONAL_PARAMS)})
    circles = {name: {"centre": [float(v) for v in c.centre], "radius": float(c.radius)}
               for name, c in policy.demo_circles_.items()}
    attrs.update(
        coverage=policy.coverage_,
        n_models=policy.n_models_,
        n_samples=policy.n_samples_,
        train_demos=policy.train_demos_ or "[]",
        held_out=policy.held_out_ or "[]",
        demo_circles=circles or "{}",
    )

    def fill(f: h5py.File) -> None:
        g = f.create_group("model")
        g.create_dataset("centres", data=policy.fields_.centres)
        g.create_dataset("widths", data=policy.fields_.widths)
        g.create_dataset("params", data=policy.params_)
        if policy.global_params_ is not None:
            g.create_dataset("global_params", data=policy.global_params_)
        if len(policy.context_radii_):
            g.create_dataset("context_radii", data=policy.context_radii_)

    write_artifact(path, KIND, fill, force=force, attrs=attrs)


def read_policy(path: PathLike) -> LocallyWeightedPolicy:
    """A fitted policy, with its robot loaded and checked against the installed URDF.

    It has exactly the attributes ``LocallyWeightedPolicy.fit`` sets (``locally_weighted.FITTED``)
    and the settings it was fitted with, so it predicts, evaluates and simulates as the policy
    that was written."""
    where = str(path)
    with open_artifact(path, KIND) as f:
        attrs = {k: get_attr(f, k) for k in f.attrs}
        check_finite(f["model"], ("centres", "widths", "params", "global_params", "context_radii"), where)
        centres, widths, params = (f["model"][k][()] for k in ("centres", "widths", "params"))
        global_params = f["model"]["global_params"][()] if "global_params" in f["model"] else None
        context_radii = f["model"]["context_radii"][()] if "context_radii" in f["model"] else np.zeros((0, 5))
    for key, default in _OPTIONAL_PARAMS.items():  # a policy written before the setting existed had its default
        attrs.setdefault(key, default)
    _check_attr_types(attrs, where)
    robot = robot_from_description(attrs, where=where)
    try:
        policy = LocallyWeightedPolicy(robot, **{k: attrs[k] for k in (*_PARAMS, *_OPTIONAL_PARAMS)})
        policy._check_params()
    except LwcplError as exc:
        raise ArtifactError(f"{where}: {exc}", path=where) from None
    if (np.asarray(widths) <= 0).any():
        raise ArtifactError(f"{where}: /model/widths holds widths ≤ 0; the artifact is damaged: re-create it", path=where)
    policy.fields_ = ReceptiveFields(np.asarray(centres), np.asarray(widths))
    policy.params_ = np.asarray(params)
    policy.global_params_ = None if global_params is None else np.asarray(global_params)
    if policy.uses_global and policy.global_params_ is None:
        raise ArtifactError(
            f"{where}: the policy uses a global model (prior_weight {policy.prior_weight:g}, ridge_target "
            f"{policy.ridge_target}) but /model/global_params is missing; the artifact is damaged: re-create it",
            path=where,
        )
    _check_param_count(policy, where)
    policy.context_radii_ = np.asarray(context_radii, dtype=float)  # its shape checked by the schema
    policy.coverage_ = float(attrs["coverage"])
    policy.n_models_ = int(attrs["n_models"])
    policy.n_samples_ = int(attrs["n_samples"])
    policy.train_demos_ = list(attrs.get("train_demos") or [])
    policy.held_out_ = list(attrs.get("held_out") or [])
    policy.demo_circles_ = _circles(attrs.get("demo_circles") or {}, where)
    return policy


def _check_param_count(policy: LocallyWeightedPolicy, where: str) -> None:
    """Each local model has as many parameters as the regressors have columns (else exit 4)."""
    q0 = policy.fields_.centres[:1]
    psi = policy._psi(q0, np.zeros(3), 0.05, None, None)
    want, got = int(psi.shape[-1]), int(policy.params_.shape[1])
    if want != got:
        raise ArtifactError(
            f"{where}: /model/params has {got} parameters per local model; {policy.regressors} regressors "
            f"for {policy.robot.nq} joints have {want}: the artifact is damaged or from another lwcpl",
            path=where,
        )
    g = policy.global_params_
    if g is not None and (g.ndim != 1 or int(g.shape[0]) != want):
        raise ArtifactError(
            f"{where}: /model/global_params has {int(g.shape[0]) if g.ndim == 1 else g.shape} parameters; "
            f"{policy.regressors} regressors for {policy.robot.nq} joints have {want}: the artifact is damaged "
            "or from another lwcpl",
            path=where,
        )


_NUMBERS = {"min_weight": float, "width": float, "ridge": float, "coverage": float, "seed": int, "n_models": int,
            "n_samples": int, "slope_ridge": float, "prior_weight": float}


def _check_attr_types(attrs: dict[str, Any], where: str) -> None:
    """The policy's own attributes have the types its schema gives (exit 4 otherwise)."""
    for key, kind in _NUMBERS.items():
        value: Any = attrs.get(key)
        ok = isinstance(value, int | float | np.integer | np.floating) and not isinstance(value, bool)
        if ok and kind is int:
            ok = float(value).is_integer()
        if ok and key != "coverage":
            ok = bool(np.isfinite(float(value)))
        if not ok:
            raise ArtifactError(f"{where}: attribute {key!r} is {value!r}, not {'an integer' if kind is int else 'a number'}",
                                path=where)
        attrs[key] = kind(value)
    for key in ("method", "regressors", "ridge_target", *_OPTIONAL_PARAMS):
        if not isinstance(attrs.get(key), str):
            raise ArtifactError(f"{where}: attribute {key!r} is {attrs.get(key)!r}, not a name", path=where)
    for key in ("train_demos", "held_out"):
        value = attrs.get(key)
        if value is not None and not (isinstance(value, list) and all(isinstance(v, str) for v in value)):
            raise ArtifactError(f"{where}: attribute {key!r} is {value!r}, not a list of demonstration names", path=where)


def _circles(value: Any, where: str) -> dict[str, WipingContext]:
    """``demo_circles``: {demo: {centre: [x, y, z], radius: r}}, checked."""
    out = {}
    try:
        for name, c in dict(value).items():
            centre, radius = np.asarray(c["centre"], float), float(c["radius"])
            if centre.shape != (3,) or not (np.isfinite(centre).all() and np.isfinite(radius)):
                raise ValueError(name)
            out[str(name)] = WipingContext(centre, radius)
    except (TypeError, ValueError, KeyError, IndexError):
        raise ArtifactError(f"{where}: attribute 'demo_circles' is not {{demo: {{centre: [x, y, z], radius: r}}}}: "
                            f"{str(value)[:80]!r}", path=where) from None
    return out
