"""Deriving a truth file's arrays: A = ∂e/∂q from the robot's kinematics and the surface
normal (eq. 25), N = I − A⁺A, ts = A⁺b, ns = Nπ, u = ts + ns, exactly as the generator does.

An explicit step, not the reader's: ``derive_truth(read_truth(path), robot)``.
"""

from __future__ import annotations

from dataclasses import fields

import numpy as np
from numpy.typing import NDArray

from lwcpl_cli.demos import DemoTruth, StoredDemoTruth, StoredTruth, Truth
from lwcpl_cli.kinematics import tool_states
from lwcpl_cli.robots import Robot, robot_from_description
from lwcpl_cli.synth.surface import split, task_jacobian

Array = NDArray[np.float64]


def derived_arrays(robot: Robot, q: Array, pi: Array, b: Array, normal: Array) -> dict[str, Array]:
    """A, N, ts, ns, u at true states q (K, n), as the generator computes them."""
    a = task_jacobian(tool_states(robot, q), normal)
    ts, ns, nproj = split(a, b, pi)
    return {"A": a, "N": nproj, "ts": ts, "ns": ns, "u": ts + ns}


def derive_demo(robot: Robot, d: StoredDemoTruth) -> DemoTruth:
    """One demonstration's full truth from what its file stores."""
    stored = {f.name: getattr(d, f.name) for f in fields(StoredDemoTruth)}
    arr = derived_arrays(robot, d.q, d.pi, d.b, d.surface_normal)
    return DemoTruth(**stored, A=arr["A"], N=arr["N"], ts=arr["ts"], ns=arr["ns"], u=arr["u"])


def derive_truth(stored: StoredTruth, robot: Robot | None = None) -> Truth:
    """The full truth of a file read by ``read_truth``.

    ``robot`` is the robot the truth was made for; None loads it from the file's description,
    refusing (ArtifactError, exit 4) a file of another URDF than the installed one.
    """
    model = robot if robot is not None else robot_from_description(stored.robot, where=stored.source or "truth")
    demos = {name: derive_demo(model, d) for name, d in stored.demos.items()}
    return Truth(demos=demos, robot=stored.robot, mode=stored.mode, policy=stored.policy, attrs=stored.attrs)
