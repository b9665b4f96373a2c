"""`lwcpl ingest LOG... -o dataset.h5`: robot logs to a dataset of demonstrations."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from lwcpl_cli.artifacts.dataset import write_dataset
from lwcpl_cli.artifacts.hdf5 import check_output, provenance
from lwcpl_cli.cli import options as opt
from lwcpl_cli.cli.common import (
    Force,
    Json,
    Quiet,
    Robot,
    TipFrame,
    Urdf,
    Verbose,
    cli_message,
    command,
    print_json,
    set_verbosity,
    state,
    stderr,
    stdout,
    warn,
)
from lwcpl_cli.errors import DataLossError
from lwcpl_cli.ingest.log_ingest import IngestReport, ingest_logs

Logs = Annotated[list[Path], typer.Argument(help="Logs: MCAP, ROS 1 .bag, ROS 2 bag directory or .db3; one demonstration each.", show_default=False)]
Output = Annotated[Path, typer.Option("--output", "-o", help="Dataset file to write (HDF5).", show_default=False)]


@command
def ingest(
    logs: Logs,
    output: Output,
    joint_topic: opt.JointTopic = None,
    wrench_topic: opt.WrenchTopic = None,
    wrench_log: opt.WrenchLog = None,
    start: opt.Start = None,
    end: opt.End = None,
    time_source: opt.TimeSource = "log",
    robot: Robot = "iiwa",
    urdf: Urdf = None,
    tip_frame: TipFrame = None,
    tool_offset: opt.ToolOffset = None,
    joint_map: opt.JointMap = None,
    rate: opt.Rate = None,
    smooth: opt.Smooth = 0.15,
    contact_force: opt.ContactForce = None,
    crop: opt.Crop = True,
    circle: opt.Circle = True,
    split: opt.Split = False,
    min_laps: opt.MinLaps = 0.5,
    segments: opt.Segments = "all",
    velocity: opt.Velocity = "auto",
    keep_going: opt.KeepGoing = False,
    dask: opt.Dask = None,
    force: Force = False,
    json: Json = False,
    quiet: Quiet = False,
    verbose: Verbose = False,
) -> None:
    """Read joint states (and wrenches), clean, resample, smooth, differentiate, crop, fit circles.

    Example: lwcpl ingest sample_logs/*.mcap -o dataset.h5
    """
    set_verbosity(quiet, verbose)
    out = check_output(output, force)
    model = opt.robot_model(robot, urdf, tip_frame, tool_offset)
    opts = opt.ingest_options(
        joint_topic=joint_topic, wrench_topic=wrench_topic, start=start, end=end, time_source=time_source, rate=rate,
        smooth=smooth, contact_force=contact_force, crop=crop, circle=circle, split=split, min_laps=min_laps,
        segments=segments, velocity=velocity, keep_going=keep_going, joint_map=joint_map, wrench_log=wrench_log,
    )
    with opt.task_runner(dask) as runner, _progress(disable=runner is not None) as bar:
        task = bar.add_task("reading", total=None)
        ds, report = ingest_logs(logs, model, opts, progress=lambda n, total: bar.update(task, completed=n, total=total or None),
                                 runner=runner)
    write_dataset(out, ds, force=force, provenance=provenance(inputs=[p for p in logs if p.is_file()]))
    if json:
        robot_json = {**model.describe(), "locked_joints": list(model.locked_joints)}
        print_json({"output": str(out), "robot": robot_json, "demos": [d.as_dict() for d in report.demos], "failed": [f.as_dict() | {"error": cli_message(f.error, f.params)} for f in report.failures]})
    elif not state.quiet:
        _print(report, out)
        stdout.print(model.summary(), highlight=False)
    _warnings(report)


def _progress(disable: bool = False) -> Progress:
    return Progress(
        TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
        console=stderr, transient=True, disable=disable or state.quiet or not stderr.is_terminal,
    )


def _warnings(report: IngestReport) -> None:
    for d in report.demos:
        dropped = {"non-finite": d.clean.non_finite, "duplicate": d.clean.duplicates, "malformed": d.malformed}
        if any(dropped.values()):
            warn(f"{d.source}: dropped " + ", ".join(f"{n} {k}" for k, n in dropped.items() if n) + " joint-state samples")
        if d.extra_joints:
            warn(f"{d.source}: joints not in the robot model dropped: {', '.join(d.extra_joints)}")
        for w in d.warnings:
            warn(f"{d.source}: {w}")
    for f in report.failures:
        warn(f"skipped (exit {f.exit_code}): {cli_message(f.error, f.params)}")
    if report.failures:
        warn(f"--keep-going: {len(report.failures)} of {len(report.failures) + len({d.source for d in report.demos})} logs failed and were skipped")
    if report.data_loss or report.failures:
        raise DataLossError(list(report.data_loss))


def _print(report: IngestReport, out: Path) -> None:
    table = Table(show_edge=False)
    for col in ("demo", "msgs", "dropped", "Hz", "gaps", "samples", "segments", "crop s", "u from", "radius mm", "rms mm", "laps"):
        table.add_column(col, overflow="fold")
    for d in report.demos:
        c = d.circle
        dropped = d.clean.non_finite + d.clean.duplicates + d.malformed
        crop = f"{d.crop_start_s:.2f}–{d.crop_end_s:.2f} {d.crop.method}" if d.crop else "-"
        agree = f" ({100 * d.velocity_agreement:.1f} %)" if d.velocity_agreement is not None else ""
        table.add_row(
            d.name, str(d.joint_messages), str(dropped), f"{d.rate_hz:.0f}/{d.log_rate_hz:.0f}", str(len(d.gaps)),
            str(d.kept_samples or d.resampled), str(len(d.segments)), crop, d.velocity_source + agree,
            f"{1e3 * c.radius:.1f}" if c else "-", f"{1e3 * c.rms:.2f}" if c else "-", f"{c.laps:.2f}" if c else "-",
        )
    stdout.print(table)
    for d in report.demos:
        topics = d.joint_topic + (f" + {d.wrench_topic}" if d.wrench_topic else "")
        stdout.print(f"{d.name}: {d.source} ({d.container}), topics {topics}", highlight=False)
    stdout.print(f"wrote {out} ({len(report.demos)} demonstrations)", highlight=False)
