"""``--plot sim.png``: the tool path on the surface, the normal force and the alignment error."""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from lwcpl_cli.geometry import perpendicular_axes
from lwcpl_cli.outputs import save_figure
from lwcpl_cli.sim.metrics import alignment_error_deg

if TYPE_CHECKING:
    from lwcpl_cli.sim.run import SimulationResult


def plot_run(path: str | os.PathLike[str], result: SimulationResult, *, force: bool = False, title: str = "") -> Path:
    """Write a three-panel PNG of ``result`` (a :class:`lwcpl_cli.sim.run.SimulationResult`)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6), constrained_layout=True)
    _path_panel(axes[0], result)
    _force_panel(axes[1], result)
    _alignment_panel(axes[2], result)
    if title:
        fig.suptitle(title)
    try:
        return save_figure(fig, path, force=force, dpi=110)
    finally:
        plt.close(fig)


def _path_panel(ax: Any, r: Any) -> None:
    k0, s = r.first_contact, r.surface
    e1, e2 = perpendicular_axes(s.normal)
    rel = r.position - s.apex
    ax.plot(rel[:k0 + 1] @ e1 * 100, rel[:k0 + 1] @ e2 * 100, color="0.6", lw=1, label="approach")
    ax.plot(rel[k0:] @ e1 * 100, rel[k0:] @ e2 * 100, lw=1.2, label="in contact")
    c = r.centre - s.apex
    th = np.linspace(0, 2 * np.pi, 200)
    ax.plot((c @ e1 + r.radius * np.cos(th)) * 100, (c @ e2 + r.radius * np.sin(th)) * 100, "k--", lw=0.8, label="asked circle")
    m = r.metrics
    ax.set_title(f"tool path on the {s.kind} surface (fitted r = {m.circle_radius * 100:.2f} cm)")
    ax.set_xlabel("along surface e1 [cm]")
    ax.set_ylabel("along surface e2 [cm]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(loc="upper right", fontsize=8)


def _force_panel(ax: Any, r: Any) -> None:
    m = r.metrics
    ax.plot(r.t, r.wrench[:, 2], lw=0.8, label="f_z")
    ax.axhline(m.force_target, color="k", ls="--", lw=0.8, label=f"target {m.force_target:g} N")
    ax.set_title(f"normal force: {m.force_mean:.2f} ± {m.force_std:.2f} N")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("f_z [N]")
    ax.legend(loc="lower right", fontsize=8)


def _alignment_panel(ax: Any, r: Any) -> None:
    m = r.metrics
    err = alignment_error_deg(r.rotation, r.position, r.surface)
    ax.plot(r.t, err, lw=0.8)
    ax.axvline(r.t[r.first_contact], color="0.6", ls=":", lw=0.8, label="first contact")
    ax.set_title(f"alignment error: mean {m.alignment_mean_deg:.2f}°, max {m.alignment_max_deg:.2f}°")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("angle(z_T, −n) [deg]")
    ax.legend(loc="upper right", fontsize=8)
