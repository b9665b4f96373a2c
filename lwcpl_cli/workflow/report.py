"""The pipeline's report: report.md with the figures a reader checks, and its PNG plots."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from lwcpl_cli.locally_weighted import FAR_WEIGHT
from lwcpl_cli.outputs import save_figure, write_text
from lwcpl_cli.sim.metrics import figure_rows
from lwcpl_cli.workflow.steps import Reproduction

if TYPE_CHECKING:
    from lwcpl_cli.artifacts.constraints import ConstraintSet
    from lwcpl_cli.artifacts.dataset import Dataset
    from lwcpl_cli.locally_weighted import LocallyWeightedPolicy
    from lwcpl_cli.sim.run import SimulationResult
    from lwcpl_cli.workflow.one_shot import PipelineResult
    from lwcpl_cli.workflow.steps import Reproduction


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_spectra(path: Path, cs: ConstraintSet) -> Path:
    """Singular values of H per demonstration, with the cut at the rank used."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    for d in cs.demos:
        sv = d.estimate.singular_values
        line = ax.semilogy(np.arange(1, sv.size + 1), np.maximum(sv, 1e-18), marker=".", lw=1, label=d.name)[0]
        cut = sv.size - d.estimate.rank
        ax.axvline(cut + 0.5, color=line.get_color(), lw=0.5, ls=":")
    ax.set_xlabel("index of the singular value of H")
    ax.set_ylabel("singular value")
    ax.set_title("spectra of H (dotted: cut at w − s)")
    ax.legend(fontsize=6, ncol=3)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return path


def plot_paths(path: Path, paths: Mapping[str, Reproduction]) -> Path:
    """Demonstrated tool paths against the paths π̃ reproduced (computed by the workflow)."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(paths), figsize=(4 * len(paths), 4), squeeze=False)
    for ax, rep in zip(axes[0], paths.values(), strict=True):
        ax.plot(rep.demonstrated[:, 0], rep.demonstrated[:, 1], lw=1, label="demonstrated")
        ax.plot(rep.reproduced[:, 0], rep.reproduced[:, 1], lw=1, label="reproduced")
        if rep.left_at is not None:
            ax.plot([rep.left_at[0]], [rep.left_at[1]], "kx", label="left the receptive fields")
        lim = 3 * rep.circle_radius * 1e3  # a path that wanders off is shown leaving the frame
        ax.set_xlim(-lim, lim)
        ax.set_ylim(-lim, lim)
        ax.set_aspect("equal")
        ax.set_title(f"{rep.demo}" + (" (held out)" if rep.held_out else ""))
        ax.set_xlabel("mm in the demonstrated plane")
    for ax in axes[0]:
        ax.legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return path


def _left_note(left: dict[str, float | None]) -> str:
    gone = {n: t for n, t in left.items() if t is not None}
    if not gone:
        return ""
    where = ", ".join(f"{n} after {t:.1f} s" for n, t in gone.items())
    return (f" Left the policy's receptive fields (largest weight < {FAR_WEIGHT:g}, ≈3 widths from every centre): "
            f"{where}; from there π̃ is extrapolated beyond the demonstrations and the path is not to be trusted "
            "(the demonstrations do not cover that orientation's postures well enough).")


def _table(rows: list[list[str]], head: list[str]) -> str:
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(out)


def _context_note(reps: dict[str, Reproduction]) -> str:
    """The training reproductions given the radius the fit estimated for their circles, when it did."""
    est = [(n, r.radius_error_estimated, r.estimated_radius, r.circle_radius) for n, r in reps.items()
           if r.radius_error_estimated is not None and r.estimated_radius is not None]
    if not est:
        return ""
    return (" Given instead the radius the fit estimated for its circle (`--context-radius latent`: an estimate of "
            "the radius its demonstrator was asked for, fitted on its own samples, so a consistency check rather "
            "than a test): " + ", ".join(f"{n} {100 * e:+.0f} % ({100 * r:.2f} cm for the drawn {100 * drawn:.2f})"
                                         for n, e, r, drawn in est) + ".")


def write_report(out: Path, res: PipelineResult, *, ds: Dataset, cs: ConstraintSet, policy: LocallyWeightedPolicy,
                 sims: dict[str, SimulationResult], holdout: list[str]) -> Path:
    """Write ``out/report.md`` and its PNGs from the run's result ``res`` (only read)."""
    spectra = plot_spectra(out / "spectra.png", cs)
    paths = plot_paths(out / "paths.png", res.reproductions)
    radius_err, left = res.figures["reproduction_radius_error"], res.figures["reproduction_left_fields_s"]
    ev = res.figures["evaluation"]
    lines = [
        "# lwcpl pipeline report",
        "",
        f"{len(ds.demos)} demonstrations ingested; policy `{policy.method}` with `{policy.regressors}` regressors, "
        f"{policy.n_models_} local models (coverage {policy.coverage_:.3f}); held out: {', '.join(holdout)}.",
        "",
        *(["## Data loss", "", *[f"- **{line}**" for line in res.data_loss], ""] if res.data_loss else []),
        "## Constraints",
        "",
        _table([[c["demo"], c["model"], c["surface_family"] or "–", str(c["rank"]), f"{c['gap_ratio']:.3g}",
                 "–" if c["stability"] is None else f"{c['stability']:.2g}",
                 "–" if c["normal"] is None else "(" + ", ".join(f"{x:+.3f}" for x in c["normal"]) + ")",
                 "–" if c["normal_vs_circle_deg"] is None else f"{c['normal_vs_circle_deg']:.2f}°",
                 "; ".join(f"**{w}**" for w in c["warnings"]) or "-"] for c in res.figures["constraints"]],
               ["demo", "model", "b family", "s", "gap ratio (closed form)", "halves ΔÑ", "normal", "∠ circle plane",
                "warnings"]),
        "",
        "model: the estimator kept (`auto`: the surface model of eq. 25 unless its held-out residual is over 3× the "
        "closed form's; none: no constraint). halves ΔÑ: the largest difference between the Ñ estimated from two "
        "interleaved halves of the demonstration's samples, a check that needs no ground truth; above 0.1 the "
        "demonstration does not determine its constraint. ∠ circle plane: the estimated normal against the plane of "
        "the circle ingest fitted, a free cross-check.",
        "",
        f"![singular value spectra]({spectra.name})",
        "",
        "## Policy errors" + (" against ground truth" if ev["truth"] else " (observed; no ground truth)"),
        "",
    ]
    keys = list(ev["pooled"])
    rows = [[n, *(f"{m[k]:.4g}" for k in keys)] for n, m in ev["per_demo"].items()]
    rows.append(["**all evaluated**", *(f"**{ev['pooled'][k]:.4g}**" for k in keys)])
    lines += [_table(rows, ["demo", *keys]), "", "## Demonstrated and reproduced tool paths", "",
              "Reproduced: u = Ã⁺b̃ + Ñπ̃ integrated from the demonstration's first state under its estimated constraint "
              "(kinematics only, joint speeds clipped at 1.5 rad/s), π̃ given the demonstrated circle's radius. "
              "Median radius error of the reproduced path against that circle: "
              + ", ".join(f"{n} {100 * e:+.0f} %" for n, e in radius_err.items()) + "." + _left_note(left)
              + _context_note(res.reproductions), "",
              f"![tool paths]({paths.name})", ""]
    for kind, r in sims.items():
        lines += [f"## Simulation: {kind} ({r.surface.describe().get('kind', kind)})", "",
                  _table([list(row) for row in figure_rows(r.metrics.as_dict())], ["figure", "value"]),
                  "", f"![simulation {kind}](sim_{kind}.png)", ""]
        if f"sim_{kind}_gif" in res.files:
            lines += [f"![the {kind} replay (PyBullet, CPU renderer)]({res.files[f'sim_{kind}_gif'].name})", ""]
        elif kind == "flat" and res.figures.get("gif_skipped"):
            lines += [f"No GIF of the replay: {res.figures['gif_skipped']}.", ""]
    return write_text(out / "report.md", "\n".join(lines))
