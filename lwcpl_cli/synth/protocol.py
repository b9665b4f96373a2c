"""The paper's simulated protocol (Section V), in memory: a Dataset and its Truth.

Per trial: ``configs`` random initial configurations (default 25); from each, one
trajectory of ``points`` samples (default 150) integrated at ``rate_hz`` (50 Hz) under
u = A⁺b + Nπ, b = −Kp e. The paper: "each trial contains trajectories of 150 points
corresponding to 25 random initial configurations". With ``layout="split"`` (default)
the trial's 25 trajectories are dealt out to the orientations in turn (orientation i gets
configurations i, i + Nc, ...), so a trial holds 25 × 150 samples whatever Nc; with
``layout="shared"`` every orientation runs from every configuration (25 × Nc
trajectories: constraints of different orientations observed from the same starts, and
Nc times the data and the fitting time). One demonstration per orientation holds its
trajectories one after another (t runs on across them). Observation noise, a percentage of each
component's RMS, is added to the task and the null-space parts of u after the rollout
(each in its own space by default, :func:`add_noise`), so several noise levels share one
clean rollout.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from lwcpl_cli.demos import Circle, Dataset, Demo, DemoTruth, Truth
from lwcpl_cli.errors import UsageError
from lwcpl_cli.kinematics import tool_states
from lwcpl_cli.robots import Robot
from lwcpl_cli.synth.ground_truth_policy import PolicyParams
from lwcpl_cli.synth.rollout import Contexts, rollout_euler
from lwcpl_cli.synth.surface import Surface, random_surfaces


@dataclass(frozen=True)
class ProtocolConfig:
    """Parameters of the simulated protocol (SI units; angles in degrees where named so)."""

    orientations: int = 12
    configs: int = 25
    points: int = 150
    rate_hz: float = 50.0
    max_tilt_deg: float = 30.0
    radius: float = 0.05
    centre_offset: float = 0.03  # m, circle centre within this distance of the surface point
    config_spread: float = 0.2  # rad, initial configurations uniform in home ± spread
    layout: str = "split"  # "split" or "shared", see the module docstring
    # the literal eq. 36 policy: far from each surface's null space (see synth.policy)
    params: PolicyParams = field(default_factory=lambda: PolicyParams(hold_tilt=False))

    def assignment(self) -> list[NDArray[np.int64]]:
        """Indices of the initial configurations each orientation starts from."""
        if self.layout == "shared":
            return [np.arange(self.configs)] * self.orientations
        if self.layout == "split":
            if self.configs < self.orientations:
                raise UsageError(
                    f"layout split needs at least one configuration per orientation, got "
                    f"{self.configs} configurations for {self.orientations} orientations; raise --configs"
                )
            return [np.arange(i, self.configs, self.orientations) for i in range(self.orientations)]
        raise UsageError(f"unknown layout {self.layout!r}; expected split or shared")


def demo_name(index: int) -> str:
    return f"orient_{index:02d}"


def surface_centres(
    rng: np.random.Generator, surfaces: list[Surface], offset: float
) -> NDArray[np.float64]:
    """A circle centre on each surface within ``offset`` m of its point, shape (S, 3)."""
    out = []
    for s in surfaces:
        e1, e2 = s.in_plane_axes()
        a, b = rng.uniform(-offset, offset, size=2)
        out.append(s.point + a * e1 + b * e2)
    return np.array(out)


def simulate_protocol(robot: Robot, cfg: ProtocolConfig, seed: int) -> Truth:
    """Clean rollouts of ``cfg.orientations`` surfaces × ``cfg.configs`` starts (no noise)."""
    rng = np.random.default_rng(seed)
    home = np.asarray(cfg.params.home, dtype=float)
    through = tool_states(robot, home[None]).position[0]
    surfaces = random_surfaces(rng, cfg.orientations, through, np.deg2rad(cfg.max_tilt_deg))
    centres = surface_centres(rng, surfaces, cfg.centre_offset)
    q0 = home + rng.uniform(-cfg.config_spread, cfg.config_spread, size=(cfg.configs, home.size))
    starts = cfg.assignment()
    rows = np.concatenate([np.full(len(a), i) for i, a in enumerate(starts)])  # row -> surface
    bounds = np.cumsum([0, *map(len, starts)])
    ctx = Contexts(
        normal=np.array([s.normal for s in surfaces])[rows],
        point=np.array([s.point for s in surfaces])[rows],
        centre=centres[rows],
        radius=np.full(rows.size, cfg.radius),
    )
    q, parts = rollout_euler(robot, q0[np.concatenate(starts)], ctx, cfg.params, cfg.points, 1.0 / cfg.rate_hz)
    demos = {
        demo_name(i): _demo_truth(q, parts, slice(bounds[i], bounds[i + 1]), surfaces[i], centres[i], cfg)
        for i in range(len(surfaces))
    }
    return Truth(demos=demos, robot=robot.describe(), mode="protocol", policy=cfg.params.describe())


def _demo_truth(
    q: NDArray[np.float64],
    parts: dict[str, NDArray[np.float64]],
    rows: slice,
    surface: Surface,
    centre: NDArray[np.float64],
    cfg: ProtocolConfig,
) -> DemoTruth:
    def flat(a: NDArray[np.float64]) -> NDArray[np.float64]:
        a = a[rows]
        return a.reshape((a.shape[0] * a.shape[1], *a.shape[2:]))

    qd = flat(q)
    ts, ns = flat(parts["ts"]), flat(parts["ns"])
    return DemoTruth(
        t=np.arange(qd.shape[0]) / cfg.rate_hz,
        q=qd,
        u=ts + ns,
        pi=flat(parts["pi"]),
        ns=ns,
        ts=ts,
        N=flat(parts["N"]),
        A=flat(parts["A"]),
        b=flat(parts["b"]),
        surface_normal=surface.normal,
        surface_point=surface.point,
        circle_centre=centre,
        circle_radius=cfg.radius,
        roll=surface.roll,
        pitch=surface.pitch,
    )


NOISE_MODELS = ("projected", "isotropic")
NOISE_PARTS = ("both", "task", "null")


def add_noise(
    truth: DemoTruth, level: float, rng: np.random.Generator, model: str = "projected", parts: str = "both"
) -> NDArray[np.float64]:
    """Observed u (K, n): ts and ns each plus Gaussian noise of ``level`` × their RMS.

    ``projected`` (default): the task part's noise lies in the task space (A⁺A ε) and the
    null-space part's in the null space (N ε) — noise added to each component, which stays
    a component of its kind; scaled so the per-joint RMS of each noise is ``level`` × the
    per-joint RMS of its component. ``isotropic``: both noises are full joint-space
    Gaussians, ``level`` × each joint's RMS of the component; the task noise then leaks
    into the null space and the null-space noise breaks A u = b. ``parts`` says which
    components get noise: both (the paper), task or null only.
    """
    if model not in NOISE_MODELS:
        raise UsageError(f"unknown noise model {model!r}; expected one of {', '.join(NOISE_MODELS)}")
    if parts not in NOISE_PARTS:
        raise UsageError(f"unknown noise parts {parts!r}; expected one of {', '.join(NOISE_PARTS)}")
    if level == 0.0:
        return truth.u.copy()
    out = truth.u.copy()
    n = truth.u.shape[1]
    for part, proj, on in ((truth.ts, np.eye(n)[None] - truth.N, parts != "null"), (truth.ns, truth.N, parts != "task")):
        eps = rng.standard_normal(part.shape)  # drawn even when unused: same noise whatever ``parts``
        if not on:
            continue
        if model == "isotropic":
            out += level * np.sqrt(np.mean(part**2, axis=0)) * eps
            continue
        rms = np.sqrt(np.mean(part**2))
        dims = np.trace(proj, axis1=1, axis2=2)[:, None]  # s for the task space, n − s for the null space
        out += level * rms * np.sqrt(n / dims) * np.einsum("kij,kj->ki", proj, eps)
    return out


def observe(
    truth: Truth, noise: float = 0.0, seed: int = 0, names: list[str] | None = None, noise_model: str = "projected",
    noise_parts: str = "both",
) -> Dataset:
    """The Dataset a learner sees: q exact, u with ``noise`` (fraction, 0.1 = 10 %), see :func:`add_noise`."""
    rng = np.random.default_rng([seed, 0x6E6F6973])  # a stream of its own: same noise whatever else ran
    demos = []
    for name in names or list(truth.demos):
        d = truth.demos[name]
        circle = Circle(centre=d.circle_centre, radius=d.circle_radius, normal=d.surface_normal)
        rate = 1.0 / float(d.t[1] - d.t[0]) if d.t.size > 1 else 0.0
        demos.append(
            Demo(name=name, t=d.t.copy(), q=d.q.copy(), u=add_noise(d, noise, rng, noise_model, noise_parts), circle=circle,
                 source="synthetic", rate_hz=rate, crop_start=float(d.t[0]), crop_end=float(d.t[-1]))
        )
    return Dataset(demos=demos, robot=dict(truth.robot), attrs={"noise": noise})


def protocol_dataset(
    robot: Robot, cfg: ProtocolConfig | None = None, *, noise: float = 0.0, seed: int = 0
) -> tuple[Dataset, Truth]:
    """The paper's protocol in memory: (Dataset with noisy u, clean Truth), seeded."""
    truth = simulate_protocol(robot, cfg or ProtocolConfig(), seed)
    return observe(truth, noise, seed), truth
