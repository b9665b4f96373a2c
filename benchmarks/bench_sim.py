"""Speed of `lwcpl simulate` at 240 Hz physics: steps per second and real-time factor.

    python benchmarks/bench_sim.py [--policy policy.h5] [--seconds 10] [--repeats 3] [--json out.json] [--outputs-only]

Without --policy a policy is learned first (synthetic flat-surface demonstrations →
estimate → fit, the same library calls as `lwcpl synth | estimate-constraints | fit-policy`).
Cases: physics alone (PyBullet steps with zero commands), the loop with the force task only,
with the hand-written stand-in policy, and with the learned policy on a flat surface and on a
cylinder R = 0.4 m. The median of the repeats is reported; the machine is shared, so figures
vary by ±20 % from run to run.

Outputs (issue 16): the cost of writing one flat run's Foxglove-scene MCAP (`--mcap`), of the
three-topic MCAP it replaced (JointState, WrenchStamped, PoseStamped through mcap_ros2's
dict serialiser), and of rendering and encoding `--video` (MP4 320×240 at 15 fps, the
default; the pipeline report's GIF, 240×180 at 8 fps), each as seconds and as the real-time
factor of the whole `simulate` (run + that output).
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
from lwcpl_cli.sim.policy_adapter import CirclePolicy
from lwcpl_cli.sim.replay import ReplayOptions, build_config, load_sim_policy
from lwcpl_cli.sim.run import Q_HOME, simulate, start_configuration
from lwcpl_cli.sim.world import World

DT = 1.0 / 240.0


def learn_policy(folder: Path) -> Path:
    from lwcpl_cli.artifacts.hdf5 import provenance
    from lwcpl_cli.artifacts.policy import write_policy
    from lwcpl_cli.workflow.steps import estimate_dataset, fit_policy
    from lwcpl_cli.synth.protocol import ProtocolConfig, protocol_dataset

    robot = load_robot("iiwa")
    ds, _ = protocol_dataset(robot, ProtocolConfig(orientations=6, configs=10), seed=0)
    fit = fit_policy(estimate_dataset(ds, robot=robot), robot=robot, width=2.0, max_models=60)
    path = folder / "policy.h5"
    write_policy(path, fit.policy, provenance=provenance())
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


def old_mcap(path: Path, result: Any) -> None:
    """The three-topic recording `simulate --mcap` wrote before the scene (for comparison)."""
    from mcap_ros2.writer import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    types = {"/joint_states": "sensor_msgs/msg/JointState", "/ft_sensor/wrench": "geometry_msgs/msg/WrenchStamped",
             "/tool_pose": "geometry_msgs/msg/PoseStamped"}
    with open(path, "wb") as fh:
        w = Writer(fh)
        schemas = {k: w.register_msgdef(v, store.generate_msgdef(v, ros_version=2)[0]) for k, v in types.items()}
        vec = lambda v: {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])}  # noqa: E731
        for k, t in enumerate(result.t):
            ns = int(round(float(t) * 1e9))
            head = {"stamp": {"sec": ns // 10**9, "nanosec": ns % 10**9}, "frame_id": ""}
            q, x = result.quaternion[k], result.position[k]
            msgs = {
                "/joint_states": {"header": head, "name": list(result.joint_names), "position": result.q[k].tolist(),
                                  "velocity": result.u[k].tolist(), "effort": []},
                "/ft_sensor/wrench": {"header": head, "wrench": {"force": vec(result.wrench[k, :3]), "torque": vec(result.wrench[k, 3:])}},
                "/tool_pose": {"header": head, "pose": {"position": vec(x), "orientation": {"x": q[0], "y": q[1], "z": q[2], "w": q[3]}}},
            }
            for topic, msg in msgs.items():
                w.write_message(topic, schemas[topic], msg, log_time=ns, publish_time=ns, sequence=k)
        w.finish()


def outputs(robot: Any, policy: Any, config: Any, folder: Path, repeats: int) -> dict[str, dict[str, float]]:
    """Seconds to write each output of one run, and the real-time factor of run + output."""
    from lwcpl_cli.sim.recording import write_mcap
    from lwcpl_cli.sim.video import VideoOptions, video_available, write_video

    t0, c0 = time.perf_counter(), time.process_time()
    result = simulate(robot, policy, config)
    run_s, run_cpu = time.perf_counter() - t0, time.process_time() - c0
    jobs = {
        "simulate alone (no output)": lambda p: None,
        "three-topic MCAP (before)": lambda p: old_mcap(p.with_suffix(".mcap"), result),
        "--mcap, Foxglove scene": lambda p: write_mcap(p.with_suffix(".mcap"), result, robot, force=True),
    }
    if video_available(".mp4"):
        jobs["--video MP4 320x240, 15 fps"] = lambda p: write_video(p.with_suffix(".mp4"), result, robot, force=True)
    if video_available(".gif"):
        gif = VideoOptions(fps=8, width=240, height=180)
        jobs["--video GIF 240x180, 8 fps (report)"] = lambda p: write_video(p.with_suffix(".gif"), result, robot, gif, force=True)
    seconds = float(result.t[-1] + config.dt)
    out = {}
    for name, job in jobs.items():
        times, cpu = [], []
        for i in range(repeats):
            t0, c0 = time.perf_counter(), time.process_time()
            job(folder / f"out{i}")
            times.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
        s = statistics.median(times)
        size = sum(f.stat().st_size for f in folder.glob("out0.*")) if name != "simulate alone (no output)" else 0
        out[name] = {"seconds": s, "cpu_seconds": statistics.median(cpu), "real_time_factor": seconds / (run_s + s),
                     "bytes": size}
        for f in folder.glob("out*"):
            f.unlink()
    out["simulate alone (no output)"].update(seconds=run_s, cpu_seconds=run_cpu)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", type=Path)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", type=Path)
    ap.add_argument("--outputs-only", action="store_true", help="only the table of outputs (--mcap, --video)")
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
        for name, fn in ({} if args.outputs_only else cases).items():
            rates = [fn() for _ in range(args.repeats)]
            results[name] = {"steps_per_s": statistics.median(rates), "real_time_factor": statistics.median(rates) * DT,
                             "min_steps_per_s": min(rates), "max_steps_per_s": max(rates)}
        written = outputs(robot, policy, flat, Path(tmp), args.repeats)
    print(f"{'case':40s} {'steps/s':>9s} {'× real time':>12s}   (240 Hz, median of {args.repeats} × {args.seconds:g} s)")
    for name, r in results.items():
        print(f"{name:40s} {r['steps_per_s']:9.0f} {r['real_time_factor']:12.1f}")
    print(f"\n{'output of one flat run':40s} {'seconds':>9s} {'CPU s':>7s} {'× real time':>12s} {'MB':>6s}"
          f"   (run + output; median of {args.repeats})")
    for name, r in written.items():
        print(f"{name:40s} {r['seconds']:9.2f} {r['cpu_seconds']:7.2f} {r['real_time_factor']:12.1f} {r['bytes'] / 1e6:6.2f}")
    if args.json:
        args.json.write_text(json.dumps({"dt": DT, "seconds": args.seconds, "repeats": args.repeats, "cases": results,
                                         "outputs": written}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
