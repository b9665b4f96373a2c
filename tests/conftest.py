"""Shared fixtures: the robot, noise-free ground-truth demonstrations, artifact builders."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MPLBACKEND", "Agg")
sys.path.insert(0, str(Path(__file__).parent))

from _truth import surface_demo  # noqa: E402

from lwcpl_cli.artifacts.dataset import write_dataset  # noqa: E402
from lwcpl_cli.demos import Circle, Dataset, Demo  # noqa: E402
from lwcpl_cli.robots import load_robot  # noqa: E402

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
RING = [(0.4 * np.cos(a), 0.4 * np.sin(a)) for a in np.linspace(0, 2 * np.pi, 8, endpoint=False)]
HELD_OUT = (0.15, -0.1)  # an orientation inside the ring, never in training


@pytest.fixture(scope="session")
def robot():
    return load_robot("iiwa")


@pytest.fixture(scope="session")
def truth_demos(robot):
    """Eight training surfaces on a ring of ±0.4 rad tilts and one held-out surface inside it."""
    rng = np.random.default_rng(7)
    return [surface_demo(robot, r, p, rng, n_traj=3) for r, p in [*RING, HELD_OUT]]


def random_projectors(rng: np.random.Generator, k: int, rank: int, n: int = 7) -> np.ndarray:
    """k random orthogonal projectors of rank ``rank`` (n × n): a constraint's null space per sample."""
    qr = np.linalg.qr(rng.standard_normal((k, n, rank)))[0]
    return np.einsum("kir,kjr->kij", qr, qr)


def posture_features(robot, seed: int, k: int):
    """k random postures within ±0.4 rad of the iiwa's home, their tool states, and a circle context per
    sample (a centre within ≈3 cm of the tool, radii 3–7 cm): the regressors' inputs (PolicyFeatures)."""
    from lwcpl_cli.kinematics import tool_states
    from lwcpl_cli.regressors import PolicyFeatures

    rng = np.random.default_rng(seed)
    q = np.array([0.0, 0.6, 0.0, -1.4, 0.0, 1.1, 0.0]) + rng.uniform(-0.4, 0.4, (k, 7))
    st = tool_states(robot, q)
    return PolicyFeatures(q=q, states=st, centre=st.position + rng.normal(0, 0.03, (k, 3)),
                          radius=rng.uniform(0.03, 0.07, k))


def demo_names(n: int) -> list[str]:
    return [f"surface_{i:02d}" for i in range(n)]


def dataset_from_truth(robot, demos, dt: float = 0.02) -> Dataset:
    out = []
    for name, d in zip(demo_names(len(demos)), demos, strict=True):
        t = np.arange(d.q.shape[0]) * dt
        circle = Circle(centre=d.centre, radius=d.radius, normal=d.normal)
        out.append(Demo(name=name, t=t, q=d.q, u=d.u, circle=circle, source="synthetic", rate_hz=1 / dt))
    return Dataset(demos=out, robot=robot.describe())


@pytest.fixture()
def dataset_file(tmp_path, robot, truth_demos) -> Path:
    path = tmp_path / "dataset.h5"
    write_dataset(path, dataset_from_truth(robot, truth_demos), provenance={"command": "test", "inputs": "[]", "seed": 7, "lwcpl_version": "test"})
    return path
