"""What ``lwcpl synth`` writes: logs (human mode) or a dataset (protocol mode), and the truth."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lwcpl_cli.artifacts.dataset import write_dataset
from lwcpl_cli.artifacts.hdf5 import PathLike, check_output, provenance
from lwcpl_cli.artifacts.truth import write_truth
from lwcpl_cli.demos import Truth
from lwcpl_cli.errors import UsageError
from lwcpl_cli.logs.writers import write_log
from lwcpl_cli.robots import Robot
from lwcpl_cli.synth.human import HumanConfig, human_truth, simulate_human
from lwcpl_cli.synth.human import demo_name as human_name
from lwcpl_cli.synth.protocol import ProtocolConfig, observe, simulate_protocol

MODES = ("human", "protocol")
TRUTH_FILE = "truth.h5"
DATASET_FILE = "dataset.h5"
EXTENSIONS = {"mcap-ros2": ".mcap", "mcap-ros1": ".mcap", "mcap-json": ".mcap", "mcap-protobuf": ".mcap", "bag": ".bag"}


def check_synth(mode: str, orientations: int, rate_hz: float | None = None) -> None:
    """Refuse a mode, orientation count or log rate ``synth`` cannot make (UsageError)."""
    if mode not in MODES:
        raise UsageError(f"unknown mode {mode!r}; expected one of {', '.join(MODES)}", params=("mode",))
    if orientations < 1:
        raise UsageError(f"orientations must be at least 1, got {orientations}", params=("orientations",))
    if rate_hz is not None and not (math.isfinite(rate_hz) and 10.0 <= rate_hz <= 1000.0):
        raise UsageError(f"rate_hz must be between 10 and 1000 Hz, got {rate_hz}", params=("rate_hz",))


@dataclass
class SynthResult:
    """Files written and a summary per demonstration."""

    out_dir: Path
    files: list[Path]
    truth: Truth
    demos: list[dict[str, Any]] = field(default_factory=list)


def summarise(truth: Truth) -> list[dict[str, Any]]:
    rows = []
    for name, d in truth.demos.items():
        contact = float(d.in_contact.mean()) if d.in_contact is not None else 1.0
        rows.append({
            "name": name, "samples": d.n_samples, "duration_s": float(d.t[-1] - d.t[0]),
            "roll_deg": float(np.degrees(d.roll)), "pitch_deg": float(np.degrees(d.pitch)),
            "in_contact": contact, "log": d.log,
        })
    return rows


def synth_human(
    out_dir: PathLike, robot: Robot, cfg: HumanConfig, *, seed: int, format: str = "mcap-ros2",
    compression: str = "zstd", force: bool = False,
) -> SynthResult:
    """One log per demonstration (named ``wipe_NN``) and ``truth.h5`` in ``out_dir``."""
    check_synth("human", cfg.orientations, cfg.rate_hz)
    out = Path(out_dir)
    ext = EXTENSIONS.get(format)
    if ext is None:
        raise UsageError(f"synth writes single-file logs; expected format one of {', '.join(EXTENSIONS)}, got {format!r}", params=("format",))
    out.mkdir(parents=True, exist_ok=True)
    targets = [out / f"{human_name(i)}{ext}" for i in range(cfg.orientations)]
    for path in [*targets, out / TRUTH_FILE]:
        check_output(path, force)  # refuse before the long work, not half-way through
    demos = simulate_human(robot, cfg, seed)
    files = []
    for d, path in zip(demos, targets, strict=True):
        d.truth.log = path.name
        files.append(write_log(path, d.log, format=format, compression=compression, force=force))
    truth = human_truth(robot, demos, cfg)
    write_truth(out / TRUTH_FILE, truth, force=force, provenance=provenance(seed=seed))
    return SynthResult(out, [*files, out / TRUTH_FILE], truth, summarise(truth))


def synth_protocol(
    out_dir: PathLike, robot: Robot, cfg: ProtocolConfig, *, seed: int, noise: float = 0.0, force: bool = False
) -> SynthResult:
    """The paper's protocol as ``dataset.h5`` (u with noise) and ``truth.h5`` in ``out_dir``.

    No logs: a protocol demonstration is several trajectories one after another, which a
    recording never is.
    """
    check_synth("protocol", cfg.orientations)
    cfg.assignment()  # refuses a layout the orientations and configurations cannot fill
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    for name in (DATASET_FILE, TRUTH_FILE):
        check_output(out / name, force)
    truth = simulate_protocol(robot, cfg, seed)
    prov = provenance(seed=seed)
    write_dataset(out / DATASET_FILE, observe(truth, noise, seed), force=force, provenance=prov)
    write_truth(out / TRUTH_FILE, truth, force=force, provenance=prov)
    return SynthResult(out, [out / DATASET_FILE, out / TRUTH_FILE], truth, summarise(truth))
