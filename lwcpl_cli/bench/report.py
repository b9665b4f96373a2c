"""The benchmark as markdown, JSON and a Fig. 3 PNG."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from lwcpl_cli.bench.runner import METRICS, BenchmarkResult
from lwcpl_cli.outputs import save_figure, write_text


PARTS_LABEL = {"both": "task + null space", "task": "task space", "null": "null space only"}


def _pm(entry: dict[str, Any], m: str) -> str:
    return f"{100 * entry[m]:.2f} ± {100 * entry[m + '_std']:.2f}"


def table1_markdown(rows: list[dict[str, Any]]) -> str:
    lines = [
        "| method | Nc | regressors | estimator | nUPE | nCPE | nCCE | median nUPE | paper nUPE | paper nCPE | paper nCCE | models | coverage |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for e in sorted(rows, key=lambda r: (r["method"], r["nc"], r["regressors"], r.get("estimator", ""))):
        paper = e.get("paper") or {}
        ref = [f"{100 * paper[m]:.2f}" if m in paper else "–" for m in METRICS]
        lines.append(
            f"| {e['method']} | {e['nc']} | {e['regressors']} | {e.get('estimator', 'closed-form')} | "
            + " | ".join(_pm(e, m) for m in METRICS) + f" | {100 * e['nUPE_median']:.2f} | "
            + " | ".join(ref) + f" | {e['models']:.0f} | {e['coverage']:.2f} |"
        )
    return "\n".join(lines)


def noise_markdown(rows: list[dict[str, Any]]) -> str:
    lines = ["| noise on | noise % | regressors | estimator | nUPE | nCPE | nCCE | median nUPE | median max‖Ñ−N‖ |",
             "|---|---|---|---|---|---|---|---|---|"]
    for e in sorted(rows, key=lambda r: (r["noise_parts"], r["regressors"], r.get("estimator", ""), r["noise"])):
        err = f"{e['N_error_median_median']:.2g}" if "N_error_median_median" in e else "–"
        lines.append(f"| {PARTS_LABEL[e['noise_parts']]} | {100 * e['noise']:.0f} | {e['regressors']} | "
                     f"{e.get('estimator', 'closed-form')} | " + " | ".join(_pm(e, m) for m in METRICS)
                     + f" | {100 * e['nUPE_median']:.2f} | {err} |")
    return "\n".join(lines)


def closed_form_markdown(rows: list[dict[str, Any]]) -> str:
    lines = [
        "| K | non-convex fed | closed form s | closed form max‖Ñ−N‖ | non-convex s (median) | non-convex max‖Ñ−N‖ (median) | converged | speed-up |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['K']} | {r['nonconvex_data']} | {r['closed_form_s'] * 1e3:.2f} ms | {r['closed_form_error']:.1e} | "
            f"{r['nonconvex_s'] * 1e3:.0f} ms | {r['nonconvex_error']:.1e} | {r['nonconvex_converged']}/{r['starts']} | "
            f"{r['nonconvex_s'] / max(r['closed_form_s'], 1e-12):.0f}× |"
        )
    return "\n".join(lines)


def markdown(result: BenchmarkResult, command: str) -> str:
    parts = [f"# lwcpl benchmark\n\n`{command}` — {result.trials} trials, {result.jobs} jobs, "
             + ", ".join(f"{k} {v:.0f} s" for k, v in result.seconds.items()) + ". Units: 10⁻² (as the paper's Table I)."]
    if result.table1:
        parts.append("## Table I\n\n" + table1_markdown(result.table1))
    if result.noise:
        parts.append("## Fig. 3 (LWCPL, 12 orientations; both estimators)\n\n" + noise_markdown(result.noise))
    if result.closed_form:
        parts.append("## Closed form vs non-convex (Lin et al.)\n\n" + closed_form_markdown(result.closed_form))
    return "\n\n".join(parts) + "\n"


def write_json(result: BenchmarkResult, path: Path, *, force: bool = False) -> None:
    write_text(path, json.dumps(result.to_json(), indent=2) + "\n", force=force)


def plot_noise(rows: list[dict[str, Any]], path: Path, *, force: bool = False) -> None:
    """Fig. 3: nUPE, nCPE, nCCE (mean ± std) against the noise level."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = sorted({(r["noise_parts"], r["regressors"]) for r in rows})
    estimators = sorted({r.get("estimator", "closed-form") for r in rows}, key=lambda e: e != "closed-form")
    colours = dict(zip(estimators, ("tab:red", "tab:blue", "tab:green"), strict=False))
    fig, axes = plt.subplots(1, len(groups), figsize=(5.6 * len(groups), 4.2), dpi=110, squeeze=False)
    for ax, (parts, reg) in zip(axes[0], groups, strict=True):
        for est in estimators:
            sel = sorted((r for r in rows if (r["noise_parts"], r["regressors"]) == (parts, reg)
                          and r.get("estimator", "closed-form") == est), key=lambda r: r["noise"])
            if not sel:
                continue
            x = [100 * r["noise"] for r in sel]
            for m, style in zip(METRICS, ("o-", "s--", "^:"), strict=True):
                ax.plot(x, [100 * r[m] for r in sel], style, color=colours[est], label=f"{m} mean, {est}")
        ax.set_yscale("log")
        ax.set_xlabel(f"noise on {PARTS_LABEL[parts]} (%)")
        ax.set_ylabel("error (10⁻²)")
        ax.set_title(f"LWCPL, {reg} regressors, {sel[0]['trials']} trials")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path, force=force)
    plt.close(fig)
