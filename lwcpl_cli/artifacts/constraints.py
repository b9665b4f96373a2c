"""The constraints artifact (``schemas/constraints.schema.json``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import h5py
import numpy as np
from numpy.typing import NDArray

from lwcpl_cli.artifacts.dataset import read_circle, write_circle
from lwcpl_cli.artifacts.hdf5 import PathLike, check_finite, get_attr, json_safe, open_artifact, read_robot_attrs, robot_attrs, set_attr, write_demos
from lwcpl_cli.demos import Circle
from lwcpl_cli.constraints import ConstraintEstimate, RankDiagnosis
from lwcpl_cli.kinematics import ToolStates
from lwcpl_cli.surface_model import SurfaceEstimate, SurfaceFit

KIND = "constraints"
_ARRAYS = ("t", "q", "u", "singular_values", "W", "A", "b", "N", "ns_u", "ts_u")


@dataclass
class DemoConstraint:
    """One demonstration with its estimate: q, u (K, n) and the ConstraintEstimate."""

    name: str
    t: NDArray[np.float64]
    q: NDArray[np.float64]
    u: NDArray[np.float64]
    estimate: ConstraintEstimate
    circle: Circle | None = None
    source: str = ""
    # the tool states of q, computed once by the estimate and reused by the fit and the
    # evaluation (never written: an artifact read back recomputes them when needed)
    states: ToolStates | None = field(default=None, repr=False, compare=False)


@dataclass
class ConstraintSet:
    demos: list[DemoConstraint]
    robot: dict[str, Any]
    phi_b: str = "flat"
    svd_method: str = "svd"
    model: str = "auto"  # the model asked for; each estimate says which one it kept
    attrs: dict[str, Any] = field(default_factory=dict)

    def names(self) -> list[str]:
        return [d.name for d in self.demos]


def write_constraints(path: PathLike, cs: ConstraintSet, *, force: bool = False, provenance: dict[str, Any] | None = None) -> None:
    attrs = {**(provenance or {}), **robot_attrs(cs.robot)}
    attrs.update(phi_a="tool", phi_b=cs.phi_b, svd_method=cs.svd_method, model=cs.model)
    write_demos(path, KIND, [(d.name, d) for d in cs.demos], _write_demo, force=force, attrs=attrs)


def _write_demo(g: h5py.Group, d: DemoConstraint) -> None:
    e = d.estimate
    values = {"t": d.t, "q": d.q, "u": d.u, "singular_values": e.singular_values, "W": e.W,
              "A": e.A, "b": e.b, "N": e.N, "ns_u": e.ns_u, "ts_u": e.ts_u}
    for key in _ARRAYS:
        g.create_dataset(key, data=np.asarray(values[key], dtype=np.float64))
    inlier = e.inlier if e.inlier is not None else np.ones(d.q.shape[0], dtype=bool)
    g.create_dataset("inlier", data=inlier.astype(np.uint8))
    g.attrs.update(rank=e.rank, s_auto=e.diagnosis.s_auto, gap_ratio=e.diagnosis.gap_ratio, w_a=e.w_a, source=d.source)
    set_attr(g, "warnings", list(e.warnings) or "[]")
    set_attr(g, "notes", list(e.diagnosis.notes) or "[]")
    # the halves' disagreement is stored under its old name "stability" (schema unchanged)
    for key, value in (("stability", e.diagnosis.halves_dN), ("w_a_min", e.diagnosis.w_a_min)):
        g.attrs[key] = float("nan") if value is None else float(value)
    if d.circle is not None:
        write_circle(g, d.circle)
    _write_model(g, e)


def _write_model(g: h5py.Group, e: ConstraintEstimate) -> None:
    """Which model gave W and why; the surface model's normal, offset, b family, gains and
    residual; the closed form's W̃ when it was not kept; both models' checks."""
    g.attrs.update(model=e.model, choice=e.choice, ambiguous=int(e.diagnosis.ambiguous))
    set_attr(g, "checks", json_safe(e.checks) or {})
    surf = e.surface
    nan3 = np.full(3, np.nan)
    g.attrs["surface_normal"] = nan3 if surf is None else np.asarray(surf.normal, float)
    g.attrs["surface_offset"] = np.nan if surf is None else float(surf.offset)
    g.attrs["surface_family"] = "" if surf is None else surf.family
    g.attrs["surface_residual"] = np.nan if surf is None else float(surf.fit.residual)
    g.attrs["surface_contrast"] = np.nan if surf is None else float(surf.contrast)
    if surf is not None:
        g.create_dataset("surface_coef", data=np.asarray(surf.fit.coef, dtype=np.float64))
    if e.closed_form_W is not None:
        g.create_dataset("W_closed_form", data=np.asarray(e.closed_form_W, dtype=np.float64))



def read_constraints(path: PathLike) -> ConstraintSet:
    with open_artifact(path, KIND) as f:
        robot = read_robot_attrs(f)
        demos = [_read_demo(name, g) for name, g in f["demos"].items()]
        return ConstraintSet(
            demos=demos,
            robot=robot,
            phi_b=str(get_attr(f, "phi_b")),
            svd_method=str(get_attr(f, "svd_method")),
            model=str(get_attr(f, "model")),
            attrs={k: get_attr(f, k) for k in f.attrs},
        )


def _read_demo(name: str, g: h5py.Group) -> DemoConstraint:
    check_finite(g, _ARRAYS)
    arr = {k: g[k][()] for k in _ARRAYS}
    diag = RankDiagnosis(
        singular_values=arr["singular_values"],
        s_auto=int(get_attr(g, "s_auto")),
        gap_ratio=float(get_attr(g, "gap_ratio")),
        s_used=int(get_attr(g, "rank")),
        warnings=list(get_attr(g, "warnings") or []),
        halves_dN=_optional_float(get_attr(g, "stability")),
        w_a_min=_optional_float(get_attr(g, "w_a_min")),
        notes=list(get_attr(g, "notes") or []),
    )
    est = ConstraintEstimate(W=arr["W"], w_a=int(get_attr(g, "w_a")), diagnosis=diag, A=arr["A"], b=arr["b"],
                             N=arr["N"], ns_u=arr["ns_u"], ts_u=arr["ts_u"], inlier=g["inlier"][()].astype(bool))
    _read_model(g, est)
    return DemoConstraint(name, arr["t"], arr["q"], arr["u"], est, read_circle(g), str(get_attr(g, "source", "")))


def _read_model(g: h5py.Group, est: ConstraintEstimate) -> None:
    est.model = str(get_attr(g, "model"))
    est.diagnosis.ambiguous = bool(get_attr(g, "ambiguous", 0))
    est.choice = str(get_attr(g, "choice", ""))
    est.checks = dict(get_attr(g, "checks") or {})
    if "W_closed_form" in g:
        est.closed_form_W = g["W_closed_form"][()]
    family = str(get_attr(g, "surface_family", ""))
    if family:
        check_finite(g, ["surface_coef"])
        fit = SurfaceFit(family, np.asarray(g.attrs["surface_normal"], float), g["surface_coef"][()],
                         float(get_attr(g, "surface_residual")), est.W)
        assert est.inlier is not None  # read_constraints always sets it
        est.surface = SurfaceEstimate(fit, {family: fit}, float(get_attr(g, "surface_offset")),
                                      float(get_attr(g, "surface_contrast")), est.choice, est.inlier)


def _optional_float(value: Any) -> float | None:
    """An attribute written as NaN for "not computed" (or absent, in older artifacts)."""
    return None if value is None or not np.isfinite(float(value)) else float(value)
