"""Figures of a closed-loop run: contact, alignment, normal force, the wiped circle.

All functions take the recorded arrays (K samples) and a mask of the samples to judge.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from lwcpl_cli.demos import Circle
from lwcpl_cli.ingest.circle import fit_circle as fit_path
from lwcpl_cli.ingest.errors import NotCircular
from lwcpl_cli.locally_weighted import FAR_WEIGHT
from lwcpl_cli.sim.surfaces import Surface

Array = NDArray[np.float64]


def no_circle() -> Circle:
    """What a run that made no circle reports: NaN centre, radius, normal and residual."""
    return Circle(np.full(3, np.nan), np.nan, np.full(3, np.nan), np.nan)


def fit_circle(points: Array) -> Circle:
    """The circle of a simulated tool path (K, 3): ingest's fit (plane by SVD, then geometric
    least squares), without its refusals — a run reports whatever path it made."""
    try:
        return fit_path(points, max_plane_rms=np.inf, max_radial_rms=np.inf, min_laps=-np.inf, min_points=3)
    except NotCircular:
        return no_circle()


def alignment_error_deg(rotation: Array, position: Array, surface: Surface) -> Array:
    """Angle between the tool z axis and the inward surface normal at the tool, degrees (K,)."""
    normals = surface.normals_at(position)
    cos = np.clip(-np.einsum("ki,ki->k", rotation[:, :, 2], normals), -1.0, 1.0)
    return np.degrees(np.arccos(cos))


@dataclass(frozen=True)
class Metrics:
    """What ``lwcpl simulate`` prints and ``--json`` returns (SI units, angles in degrees)."""

    first_contact_s: float
    contact_fraction: float
    alignment_mean_deg: float
    alignment_max_deg: float
    force_mean: float
    force_std: float
    force_target: float
    force_error_pct: float
    circle_radius: float
    circle_radius_asked: float
    circle_radius_error_pct: float
    circle_centre_offset: float
    circle_rms: float
    steps: int
    sim_seconds: float
    wall_seconds: float
    real_time_factor: float
    settle_s: float
    # steps after first contact inside the policy's receptive fields (largest weight ≥
    # policy.FAR_WEIGHT); None for a policy without fields
    in_fields_fraction: float | None = None

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    def reproducible(self) -> dict[str, Any]:
        """The figures without wall-clock timing: what the artifact stores, so that the same
        inputs and seed give the same artifact."""
        return {k: v for k, v in asdict(self).items() if k not in TIMING}


TIMING = ("wall_seconds", "real_time_factor")
GATES: dict[str, tuple[str, str]] = {
    # option name -> (metric, "min" or "max"); applied to absolute values for *_pct
    "min_contact": ("contact_fraction", "min"),
    "max_alignment": ("alignment_mean_deg", "max"),
    "max_force_error": ("force_error_pct", "max"),
    "max_radius_error": ("circle_radius_error_pct", "max"),
    "min_real_time": ("real_time_factor", "min"),
}
ISSUE_GATES = {"min_contact": 0.995, "max_alignment": 1.0, "max_force_error": 5.0, "max_radius_error": 10.0}


def figure_rows(m: dict[str, Any]) -> list[tuple[str, str]]:
    """(figure, value) rows of a run's :meth:`Metrics.as_dict`, as ``simulate`` prints them and the report shows them."""
    fields = "– (the policy has no receptive fields)" if m["in_fields_fraction"] is None else f"{100 * m['in_fields_fraction']:.1f} % of the steps"
    return [
        ("first contact", f"{m['first_contact_s']:.3f} s"),
        ("in contact after first contact", f"{100 * m['contact_fraction']:.2f} %"),
        ("alignment error mean / max", f"{m['alignment_mean_deg']:.3f}° / {m['alignment_max_deg']:.3f}°"),
        ("normal force", f"{m['force_mean']:.3f} ± {m['force_std']:.3f} N (target {m['force_target']:g}, {m['force_error_pct']:+.2f} %)"),
        ("circle radius fitted / asked", f"{100 * m['circle_radius']:.2f} / {100 * m['circle_radius_asked']:.2f} cm ({m['circle_radius_error_pct']:+.1f} %)"),
        ("circle centre offset", f"{1000 * m['circle_centre_offset']:.1f} mm"),
        ("inside the policy's receptive fields", fields),
        ("real-time factor", f"{m['real_time_factor']:.1f}× ({m['steps']} steps in {m['wall_seconds']:.2f} s)"),
    ]


def failed_gates(metrics: Metrics, gates: dict[str, float | None]) -> list[str]:
    """One line per threshold of ``gates`` (names of :data:`GATES`) that ``metrics`` misses."""
    out = []
    values = metrics.as_dict()
    for name, limit in gates.items():
        if limit is None:
            continue
        key, kind = GATES[name]
        value = abs(values[key]) if key.endswith("_pct") else values[key]
        ok = value >= limit if kind == "min" else value <= limit
        if not (ok and np.isfinite(value)):
            out.append(f"{key} = {value:.4g}, {'below' if kind == 'min' else 'above'} the limit {limit:g}")
    return out


def compute_metrics(
    rec: Mapping[str, NDArray[Any]],
    surface: Surface,
    *,
    first: int,
    force_target: float,
    centre: Array,
    radius: float,
    settle_s: float,
    wall_seconds: float,
    support: Array | None = None,
) -> Metrics:
    """Metrics of record ``rec`` (keys t, position, rotation, wrench, contact) after step ``first``.

    ``support`` (K,) is the policy's largest receptive-field weight at each step, if it has fields.

    Contact is judged over every step after first contact; force and alignment over the steps
    after ``settle_s`` more seconds; the circle over the second half of the in-contact time.
    """
    t = rec["t"]
    after = np.arange(len(t)) >= first
    settled = after & (t >= t[first] + settle_s)
    if not settled.any():
        settled = after
    tail = after & (t >= 0.5 * (t[first] + t[-1]))
    align = alignment_error_deg(rec["rotation"][settled], rec["position"][settled], surface)
    fz = rec["wrench"][settled, 2]
    circle = fit_circle(rec["position"][tail]) if tail.sum() >= 8 else no_circle()
    sim_s = float(t[-1] - t[0] + (t[1] - t[0] if len(t) > 1 else 0.0))
    return Metrics(
        first_contact_s=float(t[first]),
        contact_fraction=float(rec["contact"][after].mean()),
        alignment_mean_deg=float(align.mean()),
        alignment_max_deg=float(align.max()),
        force_mean=float(fz.mean()),
        force_std=float(fz.std()),
        force_target=float(force_target),
        force_error_pct=float(100 * (fz.mean() - force_target) / force_target),
        circle_radius=circle.radius,
        circle_radius_asked=float(radius),
        circle_radius_error_pct=float(100 * (circle.radius - radius) / radius),
        circle_centre_offset=float(np.linalg.norm(_on_plane(circle, centre) - circle.centre)),
        circle_rms=circle.rms,
        steps=int(len(t)),
        sim_seconds=sim_s,
        wall_seconds=float(wall_seconds),
        real_time_factor=float(sim_s / wall_seconds) if wall_seconds > 0 else float("inf"),
        settle_s=float(settle_s),
        in_fields_fraction=None if support is None else float(np.mean(support[after] >= FAR_WEIGHT)),
    )


def _on_plane(circle: Circle, point: Array) -> Array:
    # the asked centre lies on the surface while the path is ~3 mm lower (sponge compression):
    # compare within the circle's plane
    d = point - circle.centre
    return point - (d @ circle.normal) * circle.normal
