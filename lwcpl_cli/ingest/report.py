"""What ingest did to each log (:class:`DemoReport`), and the logs it skipped (:class:`Failure`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from lwcpl_cli.demos import Circle
from lwcpl_cli.ingest.crop import Crop
from lwcpl_cli.ingest.resample import CleanCounts


@dataclass
class DemoReport:
    """What happened to one log."""

    name: str
    source: str
    container: str = ""
    joint_topic: str = ""
    wrench_topic: str | None = None
    joint_messages: int = 0
    wrench_messages: int = 0
    clean: CleanCounts = field(default_factory=CleanCounts)
    malformed: int = 0
    no_robot_joints: int = 0
    extra_joints: list[str] = field(default_factory=list)
    log_rate_hz: float = 0.0
    rate_hz: float = 0.0
    resampled: int = 0
    gap_s: float = 0.0
    gaps: list[tuple[float, float]] = field(default_factory=list)
    segments: list[tuple[float, float, int]] = field(default_factory=list)
    dropped_runs: int = 0
    crop: Crop | None = None
    crop_start_s: float = 0.0
    crop_end_s: float = 0.0
    kept_samples: int = 0
    duration_s: float = 0.0
    joint_range: float = 0.0
    rms_u: float = 0.0
    velocity_source: str = "positions"
    velocity_agreement: float | None = None
    velocity_noise: tuple[float, float] | None = None  # estimated noise RMS of (log velocities, derivative of q), rad/s
    circle: Circle | None = None
    data_loss: str | None = None
    loss: dict[str, Any] | None = None
    warnings: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        c = self.circle
        return {
            "name": self.name, "source": self.source, "container": self.container,
            "joint_topic": self.joint_topic, "wrench_topic": self.wrench_topic,
            "joint_messages": self.joint_messages, "wrench_messages": self.wrench_messages,
            "non_finite": self.clean.non_finite, "duplicates": self.clean.duplicates,
            "reordered": self.clean.reordered, "malformed": self.malformed,
            "no_robot_joints": self.no_robot_joints, "extra_joints": self.extra_joints,
            "max_gap_s": self.clean.max_gap_s, "log_rate_hz": self.log_rate_hz, "rate_hz": self.rate_hz, "resampled": self.resampled,
            "gap_threshold_s": self.gap_s,
            "gaps": [{"start_s": a, "end_s": b, "length_s": b - a} for a, b in self.gaps],
            "segments": [{"start_s": a, "end_s": b, "samples": n} for a, b, n in self.segments],
            "dropped_runs": self.dropped_runs,
            "crop": None if self.crop is None else {
                "method": self.crop.method, "start_s": self.crop_start_s, "end_s": self.crop_end_s,
                "samples": self.kept_samples, "threshold": self.crop.threshold, "plane_tol": self.crop.plane_tol,
                "cut_before_s": self.crop_start_s, "cut_after_s": max(self.duration_s - self.crop_end_s, 0.0),
            },
            "duration_s": self.duration_s,
            "motion": {"joint_range_rad": self.joint_range, "rms_u_rad_s": self.rms_u},
            "velocity": {
                "source": self.velocity_source, "agreement": self.velocity_agreement,
                "noise_log_rad_s": None if self.velocity_noise is None else self.velocity_noise[0],
                "noise_positions_rad_s": None if self.velocity_noise is None else self.velocity_noise[1],
            },
            "circle": None if c is None else {
                "centre": c.centre.tolist(), "radius": c.radius, "normal": c.normal.tolist(), "rms": c.rms, "laps": c.laps,
            },
            "data_loss": self.data_loss, "loss": self.loss, "warnings": self.warnings,
        }


@dataclass
class Failure:
    """A log that could not be ingested (``keep_going``): its error and exit code."""

    source: str
    error: str
    exit_code: int
    params: tuple[str, ...] = ()  # the library parameters ``error`` names (LwcplError.params)

    def as_dict(self) -> dict[str, Any]:
        return {"source": self.source, "error": self.error, "exit_code": self.exit_code}


@dataclass
class IngestReport:
    demos: list[DemoReport]
    failures: list[Failure] = field(default_factory=list)

    @property
    def data_loss(self) -> list[str]:
        return [f"{d.source}: {d.data_loss}" for d in self.demos if d.data_loss]
