"""`lwcpl info LOG`: what a log holds (like `mcap info`, but it decodes, and reads rosbags);
`lwcpl info dataset.h5`: the demonstrations of a dataset, with their gaps and data loss;
`lwcpl info --robots`: the named robot models."""

from __future__ import annotations

from datetime import UTC, datetime
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import JustifyMethod
from rich.table import Table

from lwcpl_cli.artifacts.dataset import read_dataset
from lwcpl_cli.artifacts.hdf5 import artifact_kind
from lwcpl_cli.cli.common import Json, Quiet, Verbose, command, print_json, set_verbosity, state, stdout, warn
from lwcpl_cli.errors import DataLossError, UsageError
from lwcpl_cli.logs.summary import LogSummary, summarize
from lwcpl_cli.robots import known_robots, load_robot

LogArg = Annotated[Path | None, typer.Argument(help="MCAP file, ROS 1 .bag, ROS 2 bag directory or .db3.", show_default=False)]
Robots = Annotated[bool, typer.Option("--robots", help="List the named robots (--robot NAME): joints, tip frame, tool offset, URDF.")]


@command
def info(log: LogArg = None, robots: Robots = False, json: Json = False, quiet: Quiet = False, verbose: Verbose = False) -> None:
    """Topics, types, encodings, counts, duration, rates and joint names of a log.

    Example: lwcpl info sample_logs/wipe_01.mcap --json   (or: lwcpl info --robots)
    """
    set_verbosity(quiet, verbose)
    if robots:
        _robots(json)
        return
    if log is None:
        raise UsageError("missing argument LOG: lwcpl info needs a log (or --robots for the robot models)")
    if log.is_file() and _is_dataset(log):
        _dataset(log, json)
        return
    summary = summarize(log)
    if json:
        print_json(summary.as_dict())
    elif not state.quiet:
        _print(summary)
    for w in summary.warnings:
        warn(w)
    if summary.data_loss:
        raise DataLossError([summary.data_loss])


def _is_dataset(path: Path) -> bool:
    with open(path, "rb") as fh:
        if fh.read(8) != b"\x89HDF\r\n\x1a\n":
            return False
    return artifact_kind(path) == "lwcpl.dataset"


def _dataset(path: Path, json: bool) -> None:
    """A dataset artifact: per demonstration its samples, segments, gaps, u source and data loss."""
    ds = read_dataset(path)
    rows: list[dict[str, Any]] = [{
        "name": d.name, "source": d.source, "samples": d.n_samples, "rate_hz": d.rate_hz,
        "segments": 1 if d.segment is None or d.segment.size == 0 else int(d.segment.max()) + 1,
        "gaps": [list(g) for g in d.gaps], "velocity_source": d.velocity_source, "velocity_agreement": d.velocity_agreement,
        "circle_radius": None if d.circle is None else d.circle.radius, "data_loss": d.data_loss,
    } for d in ds.demos]
    for r in rows:
        if r["data_loss"]:
            warn(f"{r['name']} comes from a damaged log: {r['data_loss'].get('message', '')}")
    if json:
        print_json({"path": str(path), "robot": ds.robot.get("robot"), "demos": rows})
        return
    stdout.print(f"[bold]{path}[/bold]  (lwcpl dataset, robot {ds.robot.get('robot')}, {len(rows)} demonstrations)", highlight=False)
    table = Table(show_edge=False)
    for col in ("demo", "samples", "Hz", "segments", "gaps", "u from", "radius mm", "data loss"):
        table.add_column(col, overflow="fold")
    for r in rows:
        loss = r["data_loss"]
        table.add_row(
            r["name"], str(r["samples"]), f"{r['rate_hz']:.0f}", str(r["segments"]), str(len(r["gaps"])), r["velocity_source"] or "-",
            "-" if r["circle_radius"] is None else f"{1e3 * r['circle_radius']:.1f}",
            "-" if not loss else f"{loss.get('bytes_lost', '?')} bytes lost, {loss.get('messages_read', '?')} messages read",
        )
    stdout.print(table)


def _robots(json: bool) -> None:
    models = [load_robot(name) for name in known_robots()]
    rows = [{**r.describe(), "dof": r.nq, "locked_joints": list(r.locked_joints)} for r in models]
    if json:
        print_json({"robots": rows})
        return
    table = Table(show_edge=False)
    for col in ("robot", "dof", "tip frame", "tool offset m", "joints", "locked"):
        table.add_column(col, overflow="fold")
    for r in models:
        table.add_row(r.name, str(r.nq), r.tip_frame, ", ".join(f"{v:g}" for v in r.tool_offset), ", ".join(r.joint_names), ", ".join(r.locked_joints) or "-")
    stdout.print(table)


def _stamp(ns: int | None) -> str:
    if ns is None:
        return "-"
    return datetime.fromtimestamp(ns / 1e9, tz=UTC).isoformat(timespec="milliseconds")


def _offset(ns: int | None, start: int | None) -> str:
    """Seconds from the log's start (a topic stamped at log time 0 shows a large negative offset)."""
    return "-" if ns is None or start is None else f"{(ns - start) / 1e9:.3f}"


def _print(s: LogSummary) -> None:
    stdout.print(f"[bold]{s.path}[/bold]  ({s.container})", highlight=False)
    stdout.print(f"messages: {s.messages}   duration: {s.duration_s:.3f} s   start: {_stamp(s.start_ns)}   end: {_stamp(s.end_ns)}", highlight=False)
    table = Table(show_edge=False)
    columns: tuple[tuple[str, JustifyMethod], ...] = (("topic", "left"), ("type", "left"), ("encoding", "left"), ("count", "right"), ("rate Hz", "right"),
                         ("start s", "right"), ("end s", "right"), ("shape", "left"))
    for col, justify in columns:
        table.add_column(col, justify=justify, overflow="fold")
    for t in s.topics:
        shape = t.shape or (f"[red]undecodable[/red]: {t.error}" if t.error else "")
        rate = f"{t.rate_hz:.1f}" if t.rate_hz else "-"
        table.add_row(t.topic, t.type, t.encoding, str(t.count), rate, _offset(t.first_ns, s.start_ns),
                      _offset(t.last_ns, s.start_ns), shape)
    stdout.print(table)
    for t in s.topics:
        if t.joint_names:
            stdout.print(f"joint names on {t.topic}: {', '.join(t.joint_names)}", highlight=False)
