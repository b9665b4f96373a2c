"""``lwcpl simulate`` as one library call: read a policy, build the surface, run, write outputs.

The CLI only parses options into a :class:`ReplayOptions` and prints what :func:`replay`
returns; tests and the benchmark call the same functions.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from lwcpl_cli.artifacts.policy import read_policy
from lwcpl_cli.artifacts.simulation import write_simulation
from lwcpl_cli.errors import ArtifactError, UsageError
from lwcpl_cli.geometry import normal_from_roll_pitch
from lwcpl_cli.robots import Robot, load_robot
from lwcpl_cli.sim.controller import ControllerSpec, check_inverse
from lwcpl_cli.sim.plot import plot_run
from lwcpl_cli.sim.policy_adapter import NullSpacePolicy, check_policy_robot, policy_defaults
from lwcpl_cli.sim.recording import write_mcap
from lwcpl_cli.sim.run import Q_HOME, SimulationConfig, SimulationResult, simulate
from lwcpl_cli.sim.surfaces import SURFACE_KINDS, Surface, make_surface, unit
from lwcpl_cli.sim.tool import ToolModel
from lwcpl_cli.sim.video import write_video
from lwcpl_cli.sim.world import SensorSpec

if TYPE_CHECKING:
    from lwcpl_cli.sim.video import VideoOptions

Array = NDArray[np.float64]
SIM_ROBOT = "iiwa"


@dataclass(frozen=True)
class ReplayOptions:
    """What ``lwcpl simulate`` takes (SI units, angles in degrees). None means "the default"."""

    surface: str = "flat"
    normal: tuple[float, float, float] | None = None
    roll: float | None = None
    pitch: float | None = None
    radius: float = 0.4
    axis: tuple[float, float, float] | None = None
    apex: tuple[float, float, float] | None = None
    duration: float = 10.0
    force_target: float = 10.0
    centre: tuple[float, float, float] | None = None
    circle_radius: float | None = None
    inverse: str = "right"
    kp: tuple[float, float, float] | None = None
    kd: tuple[float, float, float] | None = None
    standoff: float = 0.01
    tilt: float = 0.0
    dt: float = 1.0 / 240.0
    force_noise: float = 0.0
    moment_noise: float = 0.0
    filter_alpha: float = 1.0
    seed: int = 0

    def check(self) -> None:
        if self.surface not in SURFACE_KINDS:
            raise UsageError(f"unknown surface {self.surface!r}; expected one of {', '.join(SURFACE_KINDS)}")
        if self.normal is not None and (self.roll is not None or self.pitch is not None):
            raise UsageError("give the surface orientation either as --normal or as --roll/--pitch, not both")
        check_inverse(self.inverse)
        if not 0.0 <= self.standoff <= 1.0:
            raise UsageError(f"expected --standoff in [0, 1] m, got {self.standoff}")
        if not 0.0 < self.filter_alpha <= 1.0:
            raise UsageError(f"expected a low-pass factor in (0, 1], got {self.filter_alpha}")


def load_sim_policy(path: str | os.PathLike[str]) -> tuple[Any, Robot]:
    """Read a policy artifact and the simulator's robot for it; refuse other robots."""
    policy = read_policy(path)
    return policy, sim_robot(policy, where=str(path))


def sim_robot(policy: Any, where: str = "the policy") -> Robot:
    """The simulator's robot for a fitted policy (the iiwa with the policy's tool); refuse others."""
    name = policy.robot.name
    if name != SIM_ROBOT:
        raise ArtifactError(
            f"{where} was learned for robot {name!r}; lwcpl simulate has only the KUKA iiwa of pybullet_data "
            "(learn the policy from iiwa demonstrations)",
            path=where if where != "the policy" else None,
        )
    robot = load_robot(SIM_ROBOT, tool_offset=np.asarray(policy.robot.tool_offset, float))
    check_policy_robot(policy, robot, where=where)
    return robot


def build_surface(opts: ReplayOptions, default_apex: Array) -> Surface:
    """The surface of ``opts``, placed at ``--apex`` or at ``default_apex``."""
    if opts.normal is not None:
        normal = unit(opts.normal, "--normal")
    else:
        normal = normal_from_roll_pitch(np.radians(opts.roll or 0.0), np.radians(opts.pitch or 0.0))
    apex = np.asarray(opts.apex, float) if opts.apex is not None else default_apex
    return make_surface(opts.surface, apex, normal, radius=opts.radius, axis=opts.axis)


def build_config(opts: ReplayOptions, policy: Any, robot: Robot) -> SimulationConfig:
    """The run's configuration, with the policy's demonstrated circle and posture as defaults."""
    opts.check()
    d = policy_defaults(policy) if policy is not None else None
    apex = d.centre if d is not None and d.centre is not None else _home_point(robot)
    return SimulationConfig(
        surface=build_surface(opts, apex),
        duration=opts.duration,
        dt=opts.dt,
        controller=ControllerSpec(
            kp=opts.kp, kd=opts.kd or (0.0, 0.0, 0.0), force_target=opts.force_target, inverse=opts.inverse
        ),
        centre=None if opts.centre is None else np.asarray(opts.centre, float),
        circle_radius=opts.circle_radius,
        default_radius=d.radius if d is not None and d.radius is not None else 0.05,
        standoff=opts.standoff,
        tilt_deg=opts.tilt,
        q_seed=d.q_seed if d is not None and d.q_seed is not None else Q_HOME.copy(),
        sensor=SensorSpec(opts.force_noise, opts.moment_noise, opts.filter_alpha),
        seed=opts.seed,
    )


def _home_point(robot: Robot) -> Array:
    return ToolModel(robot).state(Q_HOME)[0]


def replay(
    policy: NullSpacePolicy, robot: Robot, opts: ReplayOptions, *, progress: Callable[[float], None] | None = None
) -> SimulationResult:
    """Run a fitted policy on ``robot`` (see :func:`sim_robot`) in closed loop under ``opts``.

    Parameters
    ----------
    policy : NullSpacePolicy
        A fitted LocallyWeightedPolicy (in memory, or read by :func:`load_sim_policy`), or
        any object with its ``predict``.
    robot : Robot
        The robot to simulate: the policy's (:func:`sim_robot` loads and checks it).
    opts : ReplayOptions
        Surface kind and shape, duration, gains, noise and seed (checked first).
    progress : callable, optional
        Called with the fraction done.

    Returns
    -------
    SimulationResult
        The recorded run (arrays of K steps) and its metrics.
    """
    opts.check()
    return simulate(robot, policy, build_config(opts, policy, robot), progress=progress)


def write_outputs(
    result: SimulationResult,
    robot: Robot,
    *,
    output: Path | None,
    mcap: Path | None,
    plot: Path | None,
    force: bool,
    provenance: dict[str, Any],
    policy_name: str,
    video: Path | None = None,
    video_options: VideoOptions | None = None,
) -> list[Path]:
    """Write the artifact, the MCAP, the PNG and the video that were asked for; returns their paths.

    Each file appears atomically; when one fails, the files this call created before it are
    removed again, so a failed command leaves no partial set of new outputs behind.
    """
    jobs: list[tuple[Path, Callable[[], Any]]] = []
    if output is not None:
        jobs.append((output, lambda: write_simulation(output, result.to_record(robot, policy_name), force=force,
                                                      provenance=provenance)))
    if mcap is not None:
        # without wall-clock timing, so that the same inputs and seed give the same MCAP
        meta = {"metrics": json.dumps(result.metrics.reproducible()), "surface": json.dumps(result.surface.describe())}
        jobs.append((mcap, lambda: write_mcap(mcap, result, robot, force=force, metadata=meta)))
    if plot is not None:
        jobs.append((plot, lambda: plot_run(plot, result, force=force, title=f"lwcpl simulate {policy_name}")))
    if video is not None:
        jobs.append((video, lambda: write_video(video, result, robot, video_options, force=force)))
    new = [p for p, _ in jobs if not p.exists()]
    written: list[Path] = []
    try:
        for path, job in jobs:
            job()
            written.append(path)
    except BaseException:
        for p in written:
            if p in new:
                p.unlink(missing_ok=True)
        raise
    return written
