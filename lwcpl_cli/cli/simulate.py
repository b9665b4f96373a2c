"""`lwcpl simulate`: replay a learned policy on the PyBullet KUKA under the F/T alignment task."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn
from rich.table import Table

from lwcpl_cli.artifacts.hdf5 import check_output, provenance
from lwcpl_cli.cli import common
from lwcpl_cli.errors import GateFailed, UsageError
from lwcpl_cli.sim.metrics import ISSUE_GATES, failed_gates, figure_rows

if TYPE_CHECKING:  # the simulator (pybullet) loads only when `lwcpl simulate` runs
    from lwcpl_cli.robots import Robot
    from lwcpl_cli.sim.replay import ReplayOptions
    from lwcpl_cli.sim.run import SimulationResult

def parse_vector(text: str | None, option: str) -> tuple[float, float, float] | None:
    """``"x,y,z"`` as three floats; a UsageError naming ``option`` otherwise."""
    if text is None:
        return None
    parts = [p for p in text.replace(" ", ",").split(",") if p]
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        values = ()
    if len(values) != 3:
        raise UsageError(f"{option} expects three comma-separated numbers like 0,0,1, got {text!r}")
    return values[0], values[1], values[2]


@common.command
def simulate(
    policy: Annotated[Path, typer.Argument(help="policy.h5 from `lwcpl fit-policy`.")],
    surface: Annotated[str, typer.Option("--surface", help="flat, cylinder or sphere.")] = "flat",
    normal: Annotated[str | None, typer.Option("--normal", help="Outward surface normal at the apex, nx,ny,nz (default: up).")] = None,
    roll: Annotated[float | None, typer.Option("--roll", help="Surface normal: world z turned about x by this many degrees ...")] = None,
    pitch: Annotated[float | None, typer.Option("--pitch", help="... then about y by this many degrees.")] = None,
    radius: Annotated[float, typer.Option("--radius", help="Cylinder or sphere radius, m.")] = 0.4,
    axis: Annotated[str | None, typer.Option("--axis", help="Cylinder axis ax,ay,az (default: world x, made normal to the surface normal).")] = None,
    apex: Annotated[str | None, typer.Option("--apex", help="Surface point the tool is sent to, x,y,z m (default: the demonstrated circle centre).")] = None,
    duration: Annotated[float, typer.Option("--duration", help="Simulated seconds.")] = 10.0,
    force_target: Annotated[float, typer.Option("--force-target", help="Normal force f_c to hold, N.")] = 10.0,
    centre: Annotated[str | None, typer.Option("--centre", help="Circle centre x,y,z m (default: the first contact point).")] = None,
    circle_radius: Annotated[float | None, typer.Option("--circle-radius", help="Circle radius, m (default: the demonstrated one).")] = None,
    kp: Annotated[str | None, typer.Option("--kp", help="Task gains for f_z (m/s per N), m_x, m_y (rad/s per Nm); default 0.01,60,60 (right) or 0.01,20,20 (pinv).")] = None,
    kd: Annotated[str | None, typer.Option("--kd", help="D gains on ė_F, same order (default 0,0,0; any D term made the prototype chatter).")] = None,
    inverse: Annotated[str, typer.Option("--inverse", help="J_F⁺: right (J6^# Sᵀ, default, measures best) or pinv (the paper's).")] = "right",
    standoff: Annotated[float, typer.Option("--standoff", help="Start distance of the tool from the surface, m.")] = 0.01,
    tilt: Annotated[float, typer.Option("--tilt", help="Start tilt of the tool from the surface normal, degrees.")] = 0.0,
    force_noise: Annotated[float, typer.Option("--force-noise", help="F/T sensor force noise std, N.")] = 0.0,
    moment_noise: Annotated[float, typer.Option("--moment-noise", help="F/T sensor moment noise std, Nm.")] = 0.0,
    filter_alpha: Annotated[float, typer.Option("--filter", help="F/T low-pass factor α in (0, 1]; 1 = no filter.")] = 1.0,
    output: Annotated[Path | None, typer.Option("--output", "-o", help="Simulation artifact (HDF5) to write.")] = None,
    mcap: Annotated[Path | None, typer.Option("--mcap", help="MCAP of the run (JointState, WrenchStamped, PoseStamped).")] = None,
    plot: Annotated[Path | None, typer.Option("--plot", help="PNG: tool path, normal force, alignment error.")] = None,
    video: Annotated[Path | None, typer.Option("--video", help="Video of the replay, .mp4 or .gif (CPU renderer, no display; .mp4 needs the 'video' extra: pip install 'lwcpl[video]').")] = None,
    video_fps: Annotated[float, typer.Option("--video-fps", help="Video frames per simulated second.")] = 15.0,
    video_size: Annotated[str, typer.Option("--video-size", help="Video frame size WIDTHxHEIGHT, even numbers.")] = "320x240",
    check: Annotated[bool, typer.Option("--check", help="Gate on the issue's figures: contact ≥ 99.5 %, alignment ≤ 1°, force ±5 %, radius ±10 %.")] = False,
    min_contact: Annotated[float | None, typer.Option("--min-contact", help="Exit 1 if the contact fraction after first contact is below this (0-1).")] = None,
    max_alignment: Annotated[float | None, typer.Option("--max-alignment", help="Exit 1 if the mean alignment error exceeds this many degrees.")] = None,
    max_force_error: Annotated[float | None, typer.Option("--max-force-error", help="Exit 1 if the mean normal force is off the target by more than this %.")] = None,
    max_radius_error: Annotated[float | None, typer.Option("--max-radius-error", help="Exit 1 if the fitted circle radius is off by more than this %.")] = None,
    min_real_time: Annotated[float | None, typer.Option("--min-real-time", help="Exit 1 if the run is slower than this many times real time.")] = None,
    seed: common.Seed = 0,
    force: common.Force = False,
    json_out: common.Json = False,
    quiet: common.Quiet = False,
    verbose: common.Verbose = False,
) -> None:
    """Replay a policy in closed loop on a simulated KUKA iiwa with a sponge and a F/T sensor.

    Example: lwcpl simulate policy.h5 --surface cylinder --radius 0.4 -o sim.h5 --mcap sim.mcap --plot sim.png

    --mcap writes a Foxglove scene (robot, TF tree, surface, tool path, force arrow; layout in docs/foxglove-layout.json); --video sim.mp4 or sim.gif renders the replay without a display.

    Exit codes: 1 a gate (--check, --max-*, --min-*) failed (outputs are written), 4 not a policy
    of the iiwa, 7 the simulation failed (surface never reached, start pose out of reach, unstable).
    """
    from lwcpl_cli.sim.replay import ReplayOptions, write_outputs
    from lwcpl_cli.sim.video import VideoOptions, check_video, parse_size

    common.set_verbosity(quiet, verbose)
    outputs = [p for p in (output, mcap, plot, video) if p is not None]
    if len({p.resolve() for p in outputs}) < len(outputs):
        raise UsageError("-o, --mcap, --plot and --video must name different files")
    for out in outputs:
        check_output(out, force, inputs=[policy])
    video_opts = None
    if video is not None:
        width, height = parse_size(video_size)
        video_opts = VideoOptions(fps=video_fps, width=width, height=height)
        check_video(video, video_opts)
    opts = ReplayOptions(
        surface=surface, normal=parse_vector(normal, "--normal"), roll=roll, pitch=pitch, radius=radius,
        axis=parse_vector(axis, "--axis"), apex=parse_vector(apex, "--apex"), duration=duration,
        force_target=force_target, centre=parse_vector(centre, "--centre"), circle_radius=circle_radius,
        kp=parse_vector(kp, "--kp"), kd=parse_vector(kd, "--kd"), inverse=inverse, standoff=standoff, tilt=tilt, force_noise=force_noise, moment_noise=moment_noise,
        filter_alpha=filter_alpha, seed=seed,
    )
    opts.check()
    result, robot = _run(policy, opts)
    written = write_outputs(result, robot, output=output, mcap=mcap, plot=plot, video=video, video_options=video_opts,
                            force=force, provenance=provenance([policy], seed=seed), policy_name=policy.name)
    _report(result, written, json_out)
    gates: dict[str, float | None] = {**(ISSUE_GATES if check else {})}
    given = {"min_contact": min_contact, "max_alignment": max_alignment, "max_force_error": max_force_error,
             "max_radius_error": max_radius_error, "min_real_time": min_real_time}
    gates.update({k: v for k, v in given.items() if v is not None})
    failures = failed_gates(result.metrics, gates)
    if failures:
        raise GateFailed("simulation gate failed: " + "; ".join(failures))


def _run(path: Path, opts: ReplayOptions) -> tuple[SimulationResult, Robot]:
    from lwcpl_cli.sim.replay import load_sim_policy, replay

    policy, robot = load_sim_policy(path)
    if common.state.quiet or not common.stderr.is_terminal:  # a bar in a pipe is only noise
        return replay(policy, robot, opts), robot
    columns = (TextColumn("simulating"), BarColumn(), TextColumn("{task.percentage:>3.0f}%"), TimeRemainingColumn())
    with Progress(*columns, console=common.stderr, transient=True) as bar:
        task = bar.add_task("sim", total=1.0)
        res = replay(policy, robot, opts, progress=lambda f: bar.update(task, completed=f))
    return res, robot


def _report(result: SimulationResult, written: list[Path], json_out: bool) -> None:
    m = result.metrics.as_dict()
    if json_out:
        common.print_json({"metrics": m, "surface": result.surface.describe(), "circle_centre": result.centre,
                           "outputs": [str(p) for p in written]})
        return
    if common.state.quiet:
        return
    table = Table(title=f"closed loop on a {result.surface.kind} surface", show_header=True)
    table.add_column("figure")
    table.add_column("value", justify="right")
    for name, value in figure_rows(m):
        table.add_row(name, value)
    common.stdout.print(table)
    for p in written:
        common.info(f"wrote {p}")
