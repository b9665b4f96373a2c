"""``ingest_logs``: robot logs → a Dataset of cleaned, resampled, cropped demonstrations.

Per log (one demonstration each, or one per constant-constraint segment with ``split``,
see :mod:`~lwcpl_cli.ingest.segment`): pick the joint-state (and wrench) topic; stream the
messages through name-keyed accumulation, cleaning and resampling onto a uniform grid
(:mod:`~lwcpl_cli.ingest.resample`); smooth and differentiate with Savitzky–Golay to get
q and u = q̇; crop to the in-contact moving part (:mod:`~lwcpl_cli.ingest.crop`); fit the
tool path's circle (:mod:`~lwcpl_cli.ingest.circle`). Everything dropped, cropped or lost
is recorded in the returned :class:`IngestReport`.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.signal import savgol_filter

from lwcpl_cli.artifacts.dataset import Circle, Dataset, Demo
from lwcpl_cli.errors import LwcplError, UsageError
from lwcpl_cli.ingest.circle import fit_circle
from lwcpl_cli.ingest.crop import Crop, crop_by_force, crop_by_motion, odd_window, speed
from lwcpl_cli.ingest.errors import NoContact
from lwcpl_cli.ingest.resample import CleanCounts, Resampled, StreamResampler
from lwcpl_cli.ingest.samples import JointSamples, WrenchSamples
from lwcpl_cli.ingest.segment import split_segments
from lwcpl_cli.logs.errors import BadSamples, EmptyLog
from lwcpl_cli.logs.reader import LogSource, open_log
from lwcpl_cli.logs.topics import JOINT, WRENCH, choose_topic, topic_shapes
from lwcpl_cli.robots import Robot

F64 = NDArray[np.float64]
TIME_SOURCES = ("log", "header")
ABSOLUTE_NS = 1e12  # --start/--end at or above this are absolute ns, below seconds from the start
Progress = Callable[[int, int], None]


@dataclass
class IngestOptions:
    """Parameters of ingest (validated by :meth:`check`)."""

    joint_topic: str | None = None
    wrench_topic: str | None = None
    start: float | None = None
    end: float | None = None
    time_source: str = "log"
    rate_hz: float = 100.0
    smooth_s: float = 0.15
    polyorder: int = 3
    crop: bool = True
    contact_force: float | None = None
    circle: bool = True
    split: bool = False
    min_laps: float = 0.5
    reorder_window_s: float = 1.0
    min_samples: int = 20

    @property
    def windowed(self) -> bool:
        return self.start is not None or self.end is not None

    def check(self) -> IngestOptions:
        if self.time_source not in TIME_SOURCES:
            raise UsageError(f"--time-source {self.time_source!r}: expected one of {', '.join(TIME_SOURCES)}")
        if not self.rate_hz > 0:
            raise UsageError(f"--rate must be > 0 Hz, got {self.rate_hz}")
        if self.start is not None and self.end is not None and self.end <= self.start:
            raise UsageError(f"--end ({self.end}) must be after --start ({self.start})")
        if self.smooth_s < 0 or self.polyorder < 1:
            raise UsageError("smoothing window must be >= 0 s and polyorder >= 1")
        return self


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
    rate_hz: float = 0.0
    resampled: int = 0
    crop: Crop | None = None
    crop_start_s: float = 0.0
    crop_end_s: float = 0.0
    duration_s: float = 0.0
    circle: Circle | None = None
    data_loss: str | None = None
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
            "max_gap_s": self.clean.max_gap_s, "rate_hz": self.rate_hz, "resampled": self.resampled,
            "crop": None if self.crop is None else {
                "method": self.crop.method, "start_s": self.crop_start_s, "end_s": self.crop_end_s,
                "samples": self.crop.n_samples, "threshold": self.crop.threshold, "plane_tol": self.crop.plane_tol,
                "cut_before_s": self.crop_start_s, "cut_after_s": max(self.duration_s - self.crop_end_s, 0.0),
            },
            "duration_s": self.duration_s,
            "circle": None if c is None else {
                "centre": c.centre.tolist(), "radius": c.radius, "normal": c.normal.tolist(), "rms": c.rms, "laps": c.laps,
            },
            "data_loss": self.data_loss, "warnings": self.warnings,
        }


@dataclass
class IngestReport:
    demos: list[DemoReport]

    @property
    def data_loss(self) -> list[str]:
        return [f"{d.source}: {d.data_loss}" for d in self.demos if d.data_loss]


@dataclass
class Streams:
    """Resampled joint (and wrench) streams of one log on one grid."""

    joints: Resampled
    wrench: Resampled | None
    t0_ns: int
    period_ns: int


def ingest_logs(paths: Sequence[str | Path], robot: Robot, options: IngestOptions | None = None, progress: Progress | None = None) -> tuple[Dataset, IngestReport]:
    """Ingest each log as one demonstration; return the Dataset and the report."""
    opts = (options or IngestOptions()).check()
    demos, reports = [], []
    for path, name in zip(paths, _demo_names(paths), strict=True):
        for demo, report in ingest_log(path, robot, opts, name=name, progress=progress):
            demos.append(demo)
            reports.append(report)
    ds = Dataset(demos=demos, robot=robot.describe(), attrs={})
    return ds, IngestReport(reports)


def _demo_names(paths: Sequence[str | Path]) -> list[str]:
    names: list[str] = []
    for p in paths:
        stem = Path(p).name.split(".")[0] or "demo"
        name, k = stem, 1
        while name in names:
            k += 1
            name = f"{stem}_{k}"
        names.append(name)
    return names


def ingest_log(path: str | Path, robot: Robot, opts: IngestOptions, *, name: str = "demo", progress: Progress | None = None) -> list[tuple[Demo, DemoReport]]:
    """One log → one Demo, or one per constant-constraint segment with ``opts.split``."""
    report = DemoReport(name=name, source=str(path))
    try:
        with open_log(path) as source:
            report.container = source.container
            streams = read_streams(source, robot, opts, report, progress)
        return _demos_from_streams(streams, robot, opts, report, Path(path))
    except LwcplError as exc:  # say which log, once
        if str(path) not in exc.message:
            exc.message = f"{path}: {exc.message}"
        raise


def read_streams(source: LogSource, robot: Robot, opts: IngestOptions, report: DemoReport, progress: Progress | None = None) -> Streams:
    """Choose the topics, stream the messages, and resample (bounded memory)."""
    shapes = topic_shapes(source)
    jt = choose_topic(source, shapes, JOINT, opts.joint_topic, "--joint-topic")
    wt = choose_topic(source, shapes, WRENCH, opts.wrench_topic, "--wrench-topic")
    assert jt is not None  # choose_topic raises for a missing joint topic
    report.joint_topic, report.wrench_topic = jt, wt
    period = int(round(1e9 / opts.rate_hz))
    window = int(opts.reorder_window_s * 1e9)
    header = opts.time_source == "header"
    joints = JointSamples(robot.joint_names, StreamResampler(robot.nq, period, window, "joint states"), use_header=header)
    wrench = WrenchSamples(StreamResampler(6, period, window, "wrench"), use_header=header) if wt else None
    # with a time window the share of the messages it holds is not known up front
    total = 0 if opts.windowed else sum(c.count for c in source.channels() if c.topic in (jt, wt))
    _pump(source, [t for t in (jt, wt) if t], jt, joints, wrench, opts, report, progress, total)
    if report.joint_messages == 0:
        raise EmptyLog(f"no joint-state messages on {jt} in the chosen time window", path=report.source)
    joints.check_names(robot.name, jt)
    return _finish_streams(source, joints, wrench, report, period)


def _window(opts: IngestOptions, first_ns: int) -> tuple[int | None, int | None]:
    def bound(v: float | None) -> int | None:
        if v is None:
            return None
        return int(v) if abs(v) >= ABSOLUTE_NS else first_ns + int(round(v * 1e9))

    return bound(opts.start), bound(opts.end)


def _first_log_ns(source: LogSource, topics: list[str]) -> int:
    """Log time of the first message on ``topics`` (the origin of relative --start/--end)."""
    for m in source.iter_messages(topics, decode=False):
        return m.log_ns
    return 0  # no messages at all: the caller reports the empty log


def _pump(
    source: LogSource, topics: list[str], jt: str, joints: JointSamples, wrench: WrenchSamples | None,
    opts: IngestOptions, report: DemoReport, progress: Progress | None, total: int,
) -> None:
    lo, hi = _window(opts, _first_log_ns(source, topics)) if opts.windowed else (None, None)
    n_j = n_w = 0
    # the window goes to the reader: an indexed MCAP or a bag reads only the chunks it overlaps
    for m in source.iter_messages(topics, lo, hi):
        if m.topic == jt:
            joints.add(m.log_ns, m.msg)
            n_j += 1
        elif wrench is not None:
            wrench.add(m.log_ns, m.msg)
            n_w += 1
        if progress is not None and (n_j + n_w) % 8192 == 0:
            progress(n_j + n_w, total)
    joints.flush()
    if wrench is not None:
        wrench.flush()
    report.joint_messages, report.wrench_messages = n_j, n_w


def _finish_streams(source: LogSource, joints: JointSamples, wrench: WrenchSamples | None, report: DemoReport, period: int) -> Streams:
    loss = source.loss
    report.data_loss = loss.describe(report.joint_messages + report.wrench_messages) if loss else None
    mismatch = getattr(source, "mismatch", None)
    if mismatch is not None and mismatch():
        report.warnings.append("metadata.yaml counts differ from the storage: " + "; ".join(mismatch()))
    report.malformed, report.no_robot_joints = joints.malformed, joints.no_robot_joints
    report.extra_joints = sorted(joints.extra_joints)
    jr = joints.resampler
    j = jr.finish()
    report.clean = jr.counts
    w = wrench.resampler.finish() if wrench is not None else None
    if w is not None and w.index.size == 0:
        w = None
    assert jr.first_ns is not None
    return Streams(j, w, jr.first_ns, period)


def _aligned(s: Streams) -> tuple[NDArray[np.int64], F64, F64 | None]:
    """Grid indices, q and wrench on the grid points both streams cover (views, no copies)."""
    idx, q = s.joints.index, s.joints.values
    if s.wrench is None:
        return idx, q, None
    lo, hi = max(idx[0], s.wrench.index[0]), min(idx[-1], s.wrench.index[-1])
    if hi < lo:
        return idx, q, None
    j0, w0, n = int(lo - idx[0]), int(lo - s.wrench.index[0]), int(hi - lo + 1)  # both grids are contiguous
    return idx[j0 : j0 + n], q[j0 : j0 + n], s.wrench.values[w0 : w0 + n]


def _demos_from_streams(s: Streams, robot: Robot, opts: IngestOptions, report: DemoReport, path: Path) -> list[tuple[Demo, DemoReport]]:
    idx, q_raw, w = _aligned(s)
    _check_enough(q_raw.shape[0], opts, report)
    if s.wrench is not None and w is None:
        report.warnings.append("the wrench does not overlap the joint states in time: ignored")
    t = (idx * s.period_ns - s.t0_ns) / 1e9
    q, u = smooth(q_raw, opts.rate_hz, opts.smooth_s, opts.polyorder)
    del q_raw
    s.joints = Resampled(s.joints.index[:0], s.joints.values[:0])  # let the raw grid go: memory is per sample
    report.rate_hz, report.resampled = opts.rate_hz, int(q.shape[0])
    report.duration_s = float(t[-1])
    points = tool_positions(robot, q)
    spd = speed(points, opts.rate_hz)
    crops = _crops(points, spd, w, opts, report)
    sha = sha256_log(path)
    out = []
    for k, crop in enumerate(crops):
        rep = replace(report, name=f"{report.name}_{k + 1:02d}", warnings=list(report.warnings)) if opts.split else report
        _check_enough(crop.n_samples, opts, rep, after_crop=True)
        rep.crop, rep.crop_start_s, rep.crop_end_s = crop, float(t[crop.start]), float(t[crop.stop - 1])
        sl = slice(crop.start, crop.stop)
        rep.circle = fit_circle(points[sl], min_laps=opts.min_laps) if opts.circle else None
        demo = Demo(
            name=rep.name, t=t[sl], q=q[sl], u=u[sl], wrench=None if w is None else w[sl], circle=rep.circle,
            source=str(path), source_sha256=sha, rate_hz=opts.rate_hz, crop_start=rep.crop_start_s, crop_end=rep.crop_end_s,
        )
        out.append((demo, rep))
    return out


def _crops(points: F64, spd: F64, w: F64 | None, opts: IngestOptions, report: DemoReport) -> list[Crop]:
    if not opts.crop:
        return [Crop(0, points.shape[0], "none")]
    if not opts.split:
        return [_crop(points, spd, w, opts)]
    if w is not None:
        contact = w[:, 2] > (opts.contact_force if opts.contact_force is not None else max(0.5, 0.25 * float(np.percentile(w[:, 2], 95))))
    else:
        contact = spd > 0.25 * float(np.percentile(spd, 75))
    crops = split_segments(points, contact, spd, opts.rate_hz)
    if not crops:
        raise NoContact(f"--split found no constant-constraint segment of at least 3 s in {report.source}")
    return crops


def _check_enough(k: int, opts: IngestOptions, report: DemoReport, after_crop: bool = False) -> None:
    if k >= opts.min_samples:
        return
    c = report.clean
    if c.received and c.non_finite == c.received:
        raise BadSamples(f"all {c.received} joint-state samples on {report.joint_topic} hold NaN or inf: nothing to ingest", path=report.source)
    where = "after cropping to the in-contact part" if after_crop else "after cleaning and resampling"
    raise BadSamples(
        f"only {k} samples {where} (need {opts.min_samples}); of {report.joint_messages} messages "
        f"{c.non_finite} non-finite, {c.duplicates} duplicates, {report.malformed} malformed; "
        "use a longer log or a wider --start/--end",
        path=report.source,
    )


def smooth(q: F64, rate_hz: float, window_s: float, polyorder: int) -> tuple[F64, F64]:
    """Savitzky–Golay smoothed q and its derivative u = q̇, each (K, n); window in s."""
    wl = odd_window(window_s * rate_hz, q.shape[0])
    if wl <= polyorder:
        return q.copy(), np.gradient(q, 1.0 / rate_hz, axis=0)
    qs = savgol_filter(q, wl, polyorder, axis=0, mode="interp")
    u = savgol_filter(q, wl, polyorder, deriv=1, delta=1.0 / rate_hz, axis=0, mode="interp")
    return qs, u


def tool_positions(robot: Robot, q: F64, block: int = 20_000) -> F64:
    """Tool-point positions (K, 3), computed in blocks to bound memory (Jacobians are big)."""
    from lwcpl_cli.kinematics import tool_states

    return np.concatenate([tool_states(robot, q[i : i + block]).position for i in range(0, q.shape[0], block)])


def _crop(points: F64, spd: F64, w: F64 | None, opts: IngestOptions) -> Crop:
    if w is not None:
        return crop_by_force(w[:, 2], spd, opts.rate_hz, threshold=opts.contact_force)
    return crop_by_motion(points, spd, opts.rate_hz)


def sha256_log(path: Path) -> str:
    """sha256 of a log file, or of a bag directory's files (sorted by name)."""
    h = hashlib.sha256()
    files = sorted(p for p in path.iterdir() if p.is_file()) if path.is_dir() else [path]
    for f in files:
        with open(f, "rb") as fh:
            while block := fh.read(1 << 20):
                h.update(block)
    return h.hexdigest()
