"""Human-demonstrator mode: logs a real robot would record while a person wipes (Section VI-B).

Each demonstration, one per surface orientation, 100 Hz, ≈2000 samples (≈20 s):

1. approach, out of contact: the tool starts a few centimetres above the surface,
   misaligned, and is brought down (the distance target ramps to the press depth);
2. contact: the person presses the sponge in by ``press_depth`` (with slow variation),
   wipes circles at a pace that varies (ω scaled by a slowly varying factor), and lets the
   tool drift out of alignment and corrects it (misalignment targets that jump every few
   seconds, sometimes abruptly);
3. retreat: the tool lifts off.

Motion: u = A⁺b + Nπ with b = −Kp (e − e*(t)), e* the phase's targets, integrated with RK4
so that the logged positions differentiate back to u. Recorded: joint positions and
velocities with sensor noise, and the wrench of :mod:`lwcpl_cli.synth.contact` with noise.
The truth (A, b, N, π, ts, ns at the true states) keeps the demonstrator's actual targets.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from lwcpl_cli.artifacts.truth import DemoTruth, Truth
from lwcpl_cli.kinematics import tool_states
from lwcpl_cli.logs.model import JointLog
from lwcpl_cli.robots import Robot
from lwcpl_cli.synth.contact import SpongeModel, contact_wrench
from lwcpl_cli.synth.policy import PolicyParams
from lwcpl_cli.synth.protocol import surface_centres
from lwcpl_cli.synth.rollout import Contexts, Parts, decompose
from lwcpl_cli.synth.surface import Surface, normal_from_roll_pitch

Array = NDArray[np.float64]
START_NS = 1_767_225_600_000_000_000  # 2026-01-01T00:00:00Z, the first log's first sample


@dataclass(frozen=True)
class HumanConfig:
    """Parameters of the human-demonstrator mode (SI units; degrees where named so)."""

    orientations: int = 12
    rate_hz: float = 100.0
    approach_s: tuple[float, float] = (1.6, 2.4)
    contact_s: tuple[float, float] = (15.0, 17.0)
    retreat_s: tuple[float, float] = (1.4, 2.0)
    hover: tuple[float, float] = (0.02, 0.04)  # m above the surface at the start
    lift: float = 0.04  # m above the surface at the end
    press_depth: float = 0.005  # m of sponge compression (≈10 N with the default sponge)
    press_variation: float = 0.001  # m
    speed_variation: float = 0.25  # relative amplitude of the pace's slow variation
    misalignment_deg: float = 2.5  # largest deliberate misalignment before a correction
    correction_every_s: tuple[float, float] = (1.5, 3.5)
    correction_s: tuple[float, float] = (0.15, 0.8)  # duration of a correction
    max_tilt_deg: float = 30.0
    radius: float = 0.05
    centre_offset: float = 0.02
    start_spread: float = 0.08  # rad around home
    joint_noise: float = 2e-5  # rad, encoder noise
    velocity_noise: float = 1e-3  # rad/s
    force_noise: float = 0.05  # N
    torque_noise: float = 0.002  # N·m
    # sensor resolutions (powers of two, as encoder counts and ADC steps are): they are
    # also what lets zstd compress the logs, since the values carry no random low bits
    joint_resolution: float = 2.0**-18  # rad (3.8e-6)
    velocity_resolution: float = 2.0**-12  # rad/s (2.4e-4)
    force_resolution: float = 2.0**-7  # N (7.8e-3)
    torque_resolution: float = 2.0**-11  # N·m (4.9e-4)
    sponge: SpongeModel = field(default_factory=SpongeModel)
    params: PolicyParams = field(default_factory=PolicyParams)


def demo_name(index: int) -> str:
    return f"wipe_{index + 1:02d}"


def _smoothstep(x: Array) -> Array:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


@dataclass(frozen=True)
class Schedule:
    """What one demonstrator aims for over time; every field maps t (s) to targets."""

    t_contact: float
    t_retreat: float
    t_end: float
    hover: float
    depth_phase: float
    speed_phases: tuple[float, float]
    jumps: Array  # (J,) times of corrections
    durations: Array  # (J,)
    angles: Array  # (J + 1, 2) misalignment targets, rad; angles[0] before the first jump
    initial: Array = field(default_factory=lambda: np.zeros(2))  # alignment error at t = 0

    def distance(self, t: float, cfg: HumanConfig) -> float:
        press = cfg.press_depth + cfg.press_variation * np.sin(2 * np.pi * 0.13 * t + self.depth_phase)
        down = float(_smoothstep(np.array(t / self.t_contact)))
        up = float(_smoothstep(np.array((t - self.t_retreat) / (self.t_end - self.t_retreat))))
        return (1 - down) * self.hover + down * (1 - up) * (-press) + up * cfg.lift

    def misalignment(self, t: float) -> Array:
        out = self.angles[0].copy()
        for j, (t0, dur) in enumerate(zip(self.jumps, self.durations, strict=True)):
            out += float(_smoothstep(np.array((t - t0) / dur))) * (self.angles[j + 1] - self.angles[j])
        return out

    def speed(self, t: float, cfg: HumanConfig) -> float:
        on = float(_smoothstep(np.array(t - self.t_contact + 0.5)))
        off = 1.0 - float(_smoothstep(np.array(t - self.t_retreat + 1.0)))
        a, b = self.speed_phases
        pace = 1 + cfg.speed_variation * np.sin(2 * np.pi * 0.11 * t + a) + 0.1 * np.sin(2 * np.pi * 0.37 * t + b)
        return on * off * pace

    def target(self, t: float, cfg: HumanConfig) -> Array:
        """e* (3,): distance target (negative: pressed in), then the alignment targets.

        The tool starts as it was picked up (``initial``) and is aligned while it comes
        down, so the approach is as smooth as a person's.
        """
        settle = float(_smoothstep(np.array(t / self.t_contact)))
        align = (1.0 - settle) * self.initial + np.sin(self.misalignment(t))
        return np.array([self.distance(t, cfg), *align])


def draw_schedule(rng: np.random.Generator, cfg: HumanConfig) -> Schedule:
    t_contact = rng.uniform(*cfg.approach_s)
    t_retreat = t_contact + rng.uniform(*cfg.contact_s)
    t_end = t_retreat + rng.uniform(*cfg.retreat_s)
    jumps = [t_contact + rng.uniform(*cfg.correction_every_s)]
    while jumps[-1] < t_retreat - 1.0:
        jumps.append(jumps[-1] + rng.uniform(*cfg.correction_every_s))
    limit = np.deg2rad(cfg.misalignment_deg)
    angles = rng.uniform(-limit, limit, size=(len(jumps) + 1, 2))
    angles[0] = 0.0
    angles[-1] = 0.0  # aligned again when lifting off
    return Schedule(
        t_contact=t_contact, t_retreat=t_retreat, t_end=t_end, hover=rng.uniform(*cfg.hover),
        depth_phase=rng.uniform(0, 2 * np.pi), speed_phases=(rng.uniform(0, 2 * np.pi), rng.uniform(0, 2 * np.pi)),
        jumps=np.array(jumps), durations=rng.uniform(*cfg.correction_s, size=len(jumps)), angles=angles,
    )


@dataclass
class HumanDemo:
    """One demonstration: the log to write and its truth."""

    name: str
    log: JointLog
    truth: DemoTruth


def quantise(x: Array, step: float | Array) -> Array:
    """Round to a sensor's resolution ``step``."""
    return np.round(x / step) * step


def _rk4(f: Callable[[Array, float], Parts], q: Array, t: float, dt: float) -> tuple[Parts, Array]:
    p1 = f(q, t)
    k1 = p1.u
    k2 = f(q + 0.5 * dt * k1, t + 0.5 * dt).u
    k3 = f(q + 0.5 * dt * k2, t + 0.5 * dt).u
    k4 = f(q + dt * k3, t + dt).u
    return p1, q + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


def simulate_human(robot: Robot, cfg: HumanConfig, seed: int) -> list[HumanDemo]:
    """All demonstrations of one run, integrated together (one row per orientation)."""
    rng = np.random.default_rng(seed)
    m = cfg.orientations
    tilt = np.deg2rad(cfg.max_tilt_deg)
    angles = rng.uniform(-tilt, tilt, size=(m, 2))
    home = np.asarray(cfg.params.home, dtype=float)
    q0 = home + rng.uniform(-cfg.start_spread, cfg.start_spread, size=(m, home.size))
    schedules = [draw_schedule(rng, cfg) for _ in range(m)]
    start = tool_states(robot, q0).position
    surfaces = [
        Surface(n, start[i] - s.hover * n, float(r), float(p))
        for i, ((r, p), s) in enumerate(zip(angles, schedules, strict=True))
        for n in [normal_from_roll_pitch(r, p)]
    ]
    states0 = tool_states(robot, q0)
    for i, su in enumerate(surfaces):
        initial = np.array([states0.x_axis[i] @ su.normal, states0.y_axis[i] @ su.normal])
        schedules[i] = replace(schedules[i], initial=initial)
    centres = surface_centres(rng, surfaces, cfg.centre_offset) + np.array(
        [s.hover * su.normal for s, su in zip(schedules, surfaces, strict=True)]
    )  # the projection of the start onto the surface, plus an in-plane offset
    ctx = Contexts(
        normal=np.array([s.normal for s in surfaces]),
        point=np.array([s.point for s in surfaces]),
        centre=centres,
        radius=np.full(m, cfg.radius),
    )
    dt = 1.0 / cfg.rate_hz
    steps = int(np.ceil(max(s.t_end for s in schedules) * cfg.rate_hz)) + 1

    def velocity(q: Array, t: float) -> Parts:
        target = np.array([s.target(t, cfg) for s in schedules])
        speed = np.array([s.speed(t, cfg) for s in schedules])
        return decompose(robot, q, ctx, cfg.params, target=target, speed=speed)

    qs, parts, q = [], [], q0.copy()
    for k in range(steps):
        p, q_next = _rk4(velocity, q, k * dt, dt)
        qs.append(q)
        parts.append(p)
        q = q_next
    noise_rng = np.random.default_rng([seed, 0x68756D61])
    return [
        _demo(robot, i, cfg, surfaces[i], centres[i], schedules[i], qs, parts, noise_rng)
        for i in range(m)
    ]


def _demo(
    robot: Robot, i: int, cfg: HumanConfig, surface: Surface, centre: Array, sched: Schedule,
    qs: list[Array], parts: list[Parts], rng: np.random.Generator,
) -> HumanDemo:
    k = int(np.floor(sched.t_end * cfg.rate_hz)) + 1
    row = {key: np.stack([getattr(p, key)[i] for p in parts[:k]]) for key in ("A", "b", "pi", "ts", "ns", "N")}
    q = np.stack([x[i] for x in qs[:k]])
    pos = np.stack([p.states.position[i] for p in parts[:k]])
    rot = np.stack([p.states.rotation[i] for p in parts[:k]])
    jv = np.stack([p.states.jacobian[i, :3] for p in parts[:k]])
    u = row["ts"] + row["ns"]
    t = np.arange(k) / cfg.rate_hz
    wrench = contact_wrench(pos, rot, np.einsum("kij,kj->ki", jv, u), surface.normal, surface.point, cfg.sponge)
    in_contact = wrench[:, 2] > 0
    scale = np.array([cfg.force_noise] * 3 + [cfg.torque_noise] * 3)
    step = np.array([cfg.force_resolution] * 3 + [cfg.torque_resolution] * 3)
    t_ns = START_NS + i * 60_000_000_000 + np.round(t * 1e9).astype(np.int64)
    log = JointLog(
        joint_names=tuple(robot.joint_names),
        t_ns=t_ns,
        position=quantise(q + cfg.joint_noise * rng.standard_normal(q.shape), cfg.joint_resolution),
        velocity=quantise(u + cfg.velocity_noise * rng.standard_normal(u.shape), cfg.velocity_resolution),
        wrench_t_ns=t_ns.copy(),
        wrench=quantise(wrench + scale * rng.standard_normal(wrench.shape), step),
        wrench_frame="lwcpl_tool",
    )
    truth = DemoTruth(
        t=t, q=q, u=u, pi=row["pi"], ns=row["ns"], ts=row["ts"], N=row["N"], A=row["A"], b=row["b"],
        surface_normal=surface.normal, surface_point=surface.point, circle_centre=centre,
        circle_radius=cfg.radius, in_contact=in_contact, roll=surface.roll, pitch=surface.pitch,
        log=f"{demo_name(i)}.mcap",
    )
    return HumanDemo(demo_name(i), log, truth)


def human_truth(robot: Robot, demos: list[HumanDemo], cfg: HumanConfig) -> Truth:
    policy = {**cfg.params.describe(), "sponge_stiffness": cfg.sponge.stiffness, "press_depth": cfg.press_depth}
    return Truth(demos={d.name: d.truth for d in demos}, robot=robot.describe(), mode="human", policy=policy)
