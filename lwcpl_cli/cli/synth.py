"""`lwcpl synth`: synthetic wiping demonstrations with ground truth."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table

from lwcpl_cli.cli import common
from lwcpl_cli.robots import load_robot


@common.command
def synth(
    out: Annotated[Path, typer.Option("--out", "-o", help="Output folder (created if missing).")],
    mode: Annotated[str, typer.Option("--mode", help="human: MCAP logs (100 Hz by default), as a person demonstrates; protocol: the paper's Section V data as dataset.h5.")] = "human",
    rate: Annotated[float, typer.Option("--rate", help="human: JointState rate, Hz (the driver samples its encoders at 1 kHz).")] = 100.0,
    orientations: Annotated[int, typer.Option("--orientations", "-n", help="Surface orientations (one demonstration each).")] = 12,
    max_tilt: Annotated[float, typer.Option("--max-tilt", help="Largest surface roll and pitch, degrees.")] = 30.0,
    radius: Annotated[float, typer.Option("--radius", help="Wiping circle radius, metres.")] = 0.05,
    configs: Annotated[int, typer.Option("--configs", help="protocol: random initial configurations per run.")] = 25,
    points: Annotated[int, typer.Option("--points", help="protocol: samples per trajectory (50 Hz).")] = 150,
    layout: Annotated[str, typer.Option("--layout", help="protocol: split (the configurations dealt out to the orientations) or shared (every orientation from every configuration).")] = "split",
    noise: Annotated[float, typer.Option("--noise", help="protocol: noise on the task and null-space parts of u, percent of their RMS.")] = 0.0,
    log_format: Annotated[str, typer.Option("--format", help="human: log format (mcap-ros2, mcap-ros1, mcap-json, mcap-protobuf, bag).")] = "mcap-ros2",
    compression: Annotated[str, typer.Option("--compression", help="human: log compression (zstd, lz4, none).")] = "zstd",
    seed: common.Seed = 0,
    robot: common.Robot = "iiwa",
    force: common.Force = False,
    json_out: common.Json = False,
    quiet: common.Quiet = False,
    verbose: common.Verbose = False,
) -> None:
    """Generate wiping demonstrations on flat surfaces of random orientation, with ground truth.

    Writes one log per demonstration (human mode) or dataset.h5 (protocol mode), and
    truth.h5 for `lwcpl evaluate --truth`.

    Example: lwcpl synth --out sample_logs --orientations 12 --seed 3
    """
    common.set_verbosity(quiet, verbose)
    from lwcpl_cli.synth.generate import check_synth, synth_human, synth_protocol
    from lwcpl_cli.synth.human import HumanConfig
    from lwcpl_cli.synth.protocol import ProtocolConfig

    check_synth(mode, orientations, rate)  # before loading the robot
    model = load_robot(robot)
    common.info(f"synth: {orientations} {mode} demonstrations, seed {seed} → {out}")
    if mode == "human":
        hcfg = HumanConfig(orientations=orientations, max_tilt_deg=max_tilt, radius=radius, rate_hz=rate)
        result = synth_human(out, model, hcfg, seed=seed, format=log_format, compression=compression, force=force)
    else:
        pcfg = ProtocolConfig(orientations=orientations, configs=configs, points=points, layout=layout,
                              max_tilt_deg=max_tilt, radius=radius)
        result = synth_protocol(out, model, pcfg, seed=seed, noise=noise / 100.0, force=force)
    if json_out:
        common.print_json({"out": str(result.out_dir), "files": [str(f) for f in result.files], "demos": result.demos})
        return
    _print(result.demos, [str(f) for f in result.files])


def _print(demos: list[dict[str, Any]], files: list[str]) -> None:
    if common.state.quiet:
        return
    table = Table(title="synthetic demonstrations")
    for col in ("demo", "samples", "seconds", "roll °", "pitch °", "in contact"):
        table.add_column(col, justify="left" if col == "demo" else "right")
    for d in demos:
        table.add_row(
            str(d["name"]), str(d["samples"]), f"{d['duration_s']:.1f}", f"{d['roll_deg']:+.1f}",
            f"{d['pitch_deg']:+.1f}", f"{100 * float(d['in_contact']):.0f} %",
        )
    common.stdout.print(table)
    common.stdout.print(f"wrote {len(files)} files: {', '.join(Path(f).name for f in files)}")
