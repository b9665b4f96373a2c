"""Speed of `lwcpl simulate` at 240 Hz physics: steps per second and real-time factor.

    python benchmarks/bench_sim.py [--policy policy.h5] [--seconds 10] [--repeats 3] [--json out.json]

Without --policy a policy is learned first (synthetic flat-surface demonstrations →
estimate → fit, the same library calls as `lwcpl synth | estimate-constraints | fit-policy`).
Cases: physics alone (PyBullet steps with zero commands), the loop with the force task only,
with the hand-written stand-in policy, and with the learned policy on a flat surface and on a
cylinder R = 0.4 m. The median of the repeats is reported; the machine is shared, so figures
vary by ±20 % from run to run.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from lwcpl_cli.robots import load_robot
from lwcpl_cli.sim.policies import CirclePolicy
from lwcpl_cli.sim.replay import ReplayOptions, build_config, load_sim_policy
from lwcpl_cli.sim.run import Q_HOME, simulate, start_configuration
from lwcpl_cli.sim.world import World

DT = 1.0 / 240.0


def learn_policy(folder: Path) -> Path:
    from lwcpl_cli.artifacts.hdf5 import provenance
    from lwcpl_cli.artifacts.policy import write_policy
    from lwcpl_cli.learning import estimate_dataset, fit_policy
    from lwcpl_cli.synth.protocol import ProtocolConfig, protocol_dataset

    robot = load_robot("iiwa")
    ds, _ = protocol_dataset(robot, ProtocolConfig(orientations=6, configs=10), seed=0)
    fit = fit_policy(estimate_dataset(ds, robot=robot), robot=robot, width=2.0, max_models=60)
    path = folder / "policy.h5"
    write_policy(path, fit.policy, train_demos=fit.train, held_out=fit.held_out, demo_circles=fit.circles,
                 provenance=provenance())
    return path


def physics_only(robot: Any, config: Any, seconds: float) -> float:
    """PyBullet alone, the sponge pressed 3 mm into the surface (19 contact points)."""
    steps = int(seconds / DT)
    with World(robot, config.surface, dt=DT) as world:
        world.reset(start_configuration(robot, replace(config, standoff=-0.003)))
        zero = np.zeros(robot.nq)
        t0 = time.perf_counter()
        for _ in range(steps):
            world.step(zero)
        return steps / (time.perf_counter() - t0)


def loop(robot: Any, policy: Any, config: Any) -> float:
    return simulate(robot, policy, config).metrics.real_time_factor / DT


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", type=Path)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        path = args.policy or learn_policy(Path(tmp))
        policy, robot = load_sim_policy(path)
        flat = build_config(ReplayOptions(roll=12, pitch=-22, duration=args.seconds), policy, robot)
        cyl = build_config(ReplayOptions(surface="cylinder", radius=0.4, duration=args.seconds), policy, robot)
        cases = {
            "physics only, pad in contact": lambda: physics_only(robot, flat, args.seconds),
            "loop, force task only": lambda: loop(robot, None, flat),
            "loop, stand-in policy": lambda: loop(robot, CirclePolicy(robot, Q_HOME), flat),
            "loop, learned policy, flat": lambda: loop(robot, policy, flat),
            "loop, learned policy, cylinder R=0.4": lambda: loop(robot, policy, cyl),
        }
        results = {}
        for name, fn in cases.items():
            rates = [fn() for _ in range(args.repeats)]
            results[name] = {"steps_per_s": statistics.median(rates), "real_time_factor": statistics.median(rates) * DT,
                             "min_steps_per_s": min(rates), "max_steps_per_s": max(rates)}
    print(f"{'case':40s} {'steps/s':>9s} {'× real time':>12s}   (240 Hz, median of {args.repeats} × {args.seconds:g} s)")
    for name, r in results.items():
        print(f"{name:40s} {r['steps_per_s']:9.0f} {r['real_time_factor']:12.1f}")
    if args.json:
        args.json.write_text(json.dumps({"dt": DT, "seconds": args.seconds, "repeats": args.repeats, "cases": results}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
