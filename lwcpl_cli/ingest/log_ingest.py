"""``ingest_logs``: robot logs → a Dataset of cleaned, resampled, cropped demonstrations.

Per log (one demonstration each, or one per constant-constraint segment with ``split``,
see :mod:`~lwcpl_cli.ingest.segment`): pick the joint-state (and wrench) topic; stream the
messages through name-keyed accumulation, cleaning and resampling onto a uniform grid
(:mod:`~lwcpl_cli.ingest.resample`); smooth and differentiate with Savitzky–Golay to get
q and u = q̇; crop to the in-contact moving part (:mod:`~lwcpl_cli.ingest.crop`); fit the
tool path's circle (:mod:`~lwcpl_cli.ingest.circle`). Everything dropped, cropped or lost
is recorded in the returned :class:`IngestReport`.

Real logs (never invent data):

- **Rate.** The grid rate is the log's median joint-state message rate, at most 100 Hz
  (``MAX_AUTO_RATE_HZ``), estimated from its first ``RATE_PROBE`` messages; ``--rate``
  above the log's own rate upsamples with a warning; a log below ``MIN_RATE_HZ`` (10 Hz) is
  refused (TooSparse, exit 2): a 5-sample Savitzky–Golay window would span more than 0.5 s,
  longer than a touch-down, and a 4 s wiping lap would have fewer than 40 points.
- **Gaps.** An interval between messages longer than max(5 message periods, 0.1 s) is a gap:
  no grid point is made inside it, the stream is cut into gap-free segments there, and
  smoothing, differentiation, speed and cropping run per segment. With ``segments="all"``
  every contact run of every segment is kept in the log's one demonstration (a ``segment``
  index per sample); ``"longest"`` keeps only the longest run.
- **Rest.** A robot whose joints do not move beyond encoder noise is refused
  (:mod:`~lwcpl_cli.ingest.motion`, RobotAtRest, exit 6), on the whole log and on the
  cropped part.
- **Velocity.** ``velocity="auto"`` uses the messages' own velocities when every kept
  sample has one, they agree with the derivative of the positions and are not noisier
  (:mod:`~lwcpl_cli.ingest.velocity`); ``"log"`` insists on them, ``"positions"`` never
  reads them.
- **Several joint topics.** ``joint_topic`` may name several topics: their joints are merged
  by name on the common grid (:mod:`~lwcpl_cli.ingest.joint_topics`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from lwcpl_cli.demos import Circle, Dataset, Demo
from lwcpl_cli.distributed import Runner, TaskError, run_tasks
from lwcpl_cli.errors import LwcplError, TopicError, UsageError
from lwcpl_cli.ingest.circle import fit_circle
from lwcpl_cli.ingest.crop import (
    Crop,
    contact_crops,
    force_contact,
    motion_contact,
    speed,
)
from lwcpl_cli.ingest.errors import NoContact, NotCircular, TooSparse
from lwcpl_cli.ingest.joint_topics import MergedJoints, MergedStream, topic_joints
from lwcpl_cli.ingest.motion import check_moves, motion_figures, moves
from lwcpl_cli.ingest.report import DemoReport, Failure, IngestReport
from lwcpl_cli.ingest.resample import Resampled, StreamResampler, merge_intervals
from lwcpl_cli.ingest.samples import JointMap, JointSamples, WrenchSamples
from lwcpl_cli.ingest.segment import split_segments
from lwcpl_cli.ingest.velocity import VELOCITIES, choose_velocity, smooth
from lwcpl_cli.kinematics import tool_positions
from lwcpl_cli.logs.errors import BadSamples, EmptyLog, JointMismatch
from lwcpl_cli.logs.reader import LogSource, open_log
from lwcpl_cli.logs.summary import source_warnings
from lwcpl_cli.logs.topics import JOINT, WRENCH, TopicShape, choose_topic, topic_shapes
from lwcpl_cli.outputs import sha256_file
from lwcpl_cli.robots import Robot

F64 = NDArray[np.float64]
TIME_SOURCES = ("log", "header")
ABSOLUTE_NS = 1e12  # --start/--end at or above this are absolute ns, below seconds from the start
Progress = Callable[[int, int], None]
SEGMENTS = ("all", "longest")
MIN_RATE_HZ = 10.0  # sparser joint states are refused
MAX_RATE_HZ = 10_000.0  # no joint-state driver publishes faster; a typo in --rate would fill memory
MAX_AUTO_RATE_HZ = 100.0  # the default grid: the log's own rate, at most this
RATE_PROBE = 2000  # messages read (undecoded) to estimate the log's rate before resampling
GAP_PERIODS, MIN_GAP_S = 5, 0.1  # a gap: longer than max(5 message periods, 0.1 s)
MIN_RADIUS_M = 1e-3  # a wiping circle smaller than this is no circle (refused, with the way out)
MIN_RUN_S = 1.0  # with segments="all", shorter contact runs than this (besides the longest) are dropped


@dataclass
class IngestOptions:
    """Parameters of ingest (validated by :meth:`check`)."""

    joint_topic: str | Sequence[str] | None = None  # several: joints split over topics, merged by name and time
    wrench_topic: str | None = None
    start: float | None = None
    end: float | None = None
    time_source: str = "log"
    rate_hz: float | None = None  # None: the log's own median rate, at most MAX_AUTO_RATE_HZ
    smooth_s: float = 0.15
    polyorder: int = 3
    crop: bool = True
    contact_force: float | None = None
    circle: bool = True
    split: bool = False
    min_laps: float = 0.5
    reorder_window_s: float = 1.0
    min_samples: int = 20
    segments: str = "all"
    velocity: str = "auto"
    keep_going: bool = False
    joint_map: str | None = None  # --joint-map old=new,... (see JointMap)
    wrench_log: str | None = None  # --wrench-log: the F/T recording in a log of its own, paired by log time

    @property
    def joint_topics(self) -> tuple[str, ...]:
        """The --joint-topic values (none: choose the only JointState topic)."""
        t = self.joint_topic
        return () if t is None else (t,) if isinstance(t, str) else tuple(t)

    @property
    def windowed(self) -> bool:
        return self.start is not None or self.end is not None

    def check(self) -> IngestOptions:
        if self.time_source not in TIME_SOURCES:
            raise UsageError(f"time_source {self.time_source!r}: expected one of {', '.join(TIME_SOURCES)}", params=("time_source",))
        if self.rate_hz is not None and not (math.isfinite(self.rate_hz) and MIN_RATE_HZ <= self.rate_hz <= MAX_RATE_HZ):
            raise UsageError(f"rate_hz must be between {MIN_RATE_HZ:g} and {MAX_RATE_HZ:g} Hz, got {self.rate_hz}", params=("rate_hz",))
        if self.start is not None and self.end is not None and self.end <= self.start:
            raise UsageError(f"end ({self.end}) must be after start ({self.start})", params=("end", "start"))
        if not (math.isfinite(self.smooth_s) and self.smooth_s >= 0) or self.polyorder < 1:
            raise UsageError(f"smooth_s must be a finite window >= 0 s, got {self.smooth_s}", params=("smooth_s",))
        if self.segments not in SEGMENTS:
            raise UsageError(f"segments {self.segments!r}: expected one of {', '.join(SEGMENTS)}", params=("segments",))
        if self.velocity not in VELOCITIES:
            raise UsageError(f"velocity {self.velocity!r}: expected one of {', '.join(VELOCITIES)}", params=("velocity",))
        if self.joint_map is not None:
            JointMap.parse(self.joint_map)
        twice = sorted({t for t in self.joint_topics if self.joint_topics.count(t) > 1})
        if twice:
            raise UsageError(f"--joint-topic {twice[0]} is given twice; give each joint topic once")
        return self


@dataclass
class Streams:
    """Resampled joint (and wrench, and logged velocity) streams of one log on one grid."""

    joints: Resampled
    wrench: Resampled | None
    t0_ns: int
    period_ns: int
    velocity: Resampled | None = None


def ingest_logs(paths: Sequence[str | Path], robot: Robot, options: IngestOptions | None = None, progress: Progress | None = None,
                runner: Runner | None = None) -> tuple[Dataset, IngestReport]:
    """Ingest each log as one demonstration (or one per segment with ``segments``).

    Parameters
    ----------
    paths : sequence of str or Path
        MCAP files, ROS 1 bags or ROS 2 bag folders.
    robot : Robot
        The robot whose joint states the logs hold; joints are put in its model order.
    options : IngestOptions, optional
        Topics, time window, rate, smoothing, velocity source, cropping, circle fitting;
        None for the defaults. With ``keep_going`` a log that fails is recorded in
        ``report.failures`` and the others are ingested; when every log fails, the first
        error is raised.
    progress : callable (done, total), optional
        Called with the messages read so far (joint states and wrenches) and the number to
        read; only when the logs are read here, in order.
    runner : Runner, optional
        Where the logs are read, one task each (:mod:`lwcpl_cli.distributed`; default: here,
        in order).

    Returns
    -------
    dataset : Dataset
        One Demo per log (or segment): t (K,) s on a uniform grid, q and u (K, n) rad and
        rad/s, the fitted circle (centre (3,), radius, normal (3,)) or None.
    report : IngestReport
        Per log: what was dropped, cropped, lost or fitted, and the failures.
    """
    opts = (options or IngestOptions()).check()
    items = ingest_items(paths)
    task = partial(_ingest_task, robot=robot, opts=opts, progress=progress if runner is None else None)
    return collect_ingested(items, run_tasks(task, items, runner, label="ingest", stop_on_error=not opts.keep_going, batch=True), robot)


def ingest_items(paths: Sequence[str | Path]) -> list[tuple[str | Path, str]]:
    """(path, demonstration name) of each log: the items of :func:`ingest_logs`'s tasks."""
    return list(zip(paths, _demo_names(paths), strict=True))


def ingest_task(robot: Robot, opts: IngestOptions) -> Callable[[tuple[str | Path, str]], list[tuple[Demo, DemoReport]]]:
    """The task of one item of :func:`ingest_items`: its demonstrations and their reports."""
    return partial(_ingest_task, robot=robot, opts=opts.check(), progress=None)


def collect_ingested(items: Sequence[tuple[str | Path, str]], outcomes: Sequence[Any], robot: Robot) -> tuple[Dataset, IngestReport]:
    """The dataset and report of :func:`ingest_logs` from each item's outcome (its
    demonstrations, or a TaskError), in item order."""
    demos, reports, failures, first = [], [], [], None
    for (path, _), got in zip(items, outcomes, strict=True):
        if isinstance(got, TaskError):
            failures.append(Failure(str(path), got.error.message, got.error.exit_code, got.error.params))
            first = first or got.error
            continue
        for demo, report in got:
            demos.append(demo)
            reports.append(report)
    if not demos and first is not None:
        if len(failures) > 1:
            raise first.reworded(f"{first.message} (and {len(failures) - 1} other logs failed: nothing to write)") from first
        raise first
    ds = Dataset(demos=demos, robot=robot.describe(), attrs={})
    return ds, IngestReport(reports, failures)


def _ingest_task(item: tuple[str | Path, str], robot: Robot, opts: IngestOptions, progress: Progress | None) -> list[tuple[Demo, DemoReport]]:
    path, name = item
    return ingest_log(path, robot, opts, name=name, progress=progress)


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
    except LwcplError as exc:  # say which log, once, and first what it lost
        message = exc.message
        if report.data_loss and report.data_loss not in message:
            message = f"{report.data_loss}; then: {message}"
        if str(path) not in message:
            message = f"{path}: {message}"
        if message == exc.message:
            raise
        raise exc.reworded(message) from exc


def read_streams(source: LogSource, robot: Robot, opts: IngestOptions, report: DemoReport, progress: Progress | None = None) -> Streams:
    """Choose the topics, stream the messages, and resample (bounded memory)."""
    shapes = topic_shapes(source)
    # choose_topic raises for a missing joint topic (None is for an absent wrench)
    jts = [j for t in opts.joint_topics or [None] if (j := choose_topic(source, shapes, JOINT, t, "joint_topic"))]
    # with --wrench-log the wrench comes from that log (and --wrench-topic names its topic there)
    wt = None if opts.wrench_log else choose_topic(source, shapes, WRENCH, opts.wrench_topic, "wrench_topic")
    jt = " + ".join(jts)
    report.joint_topic, report.wrench_topic = jt, wt
    topics = [t for t in (*jts, wt) if t]
    lo, hi = _window(opts, _first_log_ns(source, topics)) if opts.windowed else (None, None)
    # several joint topics: the slowest one sets the rate, the gaps and the sparse-log floor
    msg_period, slowest = max(((message_period_ns(source, t, lo, hi), t) for t in jts), key=lambda p: p[0] or 0.0)
    period = int(round(1e9 / _choose_rate(msg_period, opts, report, slowest)))
    gap = int(max(GAP_PERIODS * (msg_period or period), MIN_GAP_S * 1e9))
    report.gap_s = gap / 1e9
    window = int(opts.reorder_window_s * 1e9)
    header = opts.time_source == "header"
    rename = JointMap.parse(opts.joint_map) if opts.joint_map else None
    joints, sinks = _joint_samples(shapes, jts, robot, opts, rename, period, gap)
    wrench = None
    if wt:
        wrench = _wrench_samples(source, wt, (lo, hi), period, window, gap, header)
    # with a time window the share of the messages it holds is not known up front
    total = 0 if opts.windowed else sum(c.count for c in source.channels() if c.topic in topics)
    _pump(source, topics, sinks, wrench, (lo, hi), report, progress, total)
    if opts.wrench_log:
        wrench = _wrench_from_log(opts, period, window, gap, header, (lo, hi), report)
    if report.joint_messages == 0:
        raise EmptyLog(f"no joint-state messages on {jt} in the chosen time window", path=report.source)
    try:
        joints.check_names(robot.name, jt)
    except JointMismatch as exc:
        raise exc.reworded(exc.message + _other_joint_topics(shapes, jts, robot, rename)) from exc
    if rename is not None and rename.unused:
        report.warnings.append(f"--joint-map: {', '.join(rename.unused)} matched no joint on {jt}")
    streams = _finish_streams(source, joints, wrench, report, period)
    if isinstance(joints, MergedJoints):
        report.warnings += joints.notes
    return streams


def _joint_samples(
    shapes: list[TopicShape], jts: list[str], robot: Robot, opts: IngestOptions, rename: JointMap | None, period: int, gap: int,
) -> tuple[JointSamples | MergedJoints, dict[str, JointSamples]]:
    """The joint-state accumulator, and where each joint topic's messages go."""
    window = int(opts.reorder_window_s * 1e9)

    def resampler(n: int, label: str) -> StreamResampler:
        return StreamResampler(n, period, window, label, gap_ns=gap)

    header, with_velocity = opts.time_source == "header", opts.velocity != "positions"
    if len(jts) == 1:
        joints = JointSamples(robot.joint_names, resampler(robot.nq, "joint states"), use_header=header,
                              velocity=resampler(robot.nq, "velocities") if with_velocity else None, rename=rename)
        return joints, {jts[0]: joints}
    first = {t: next(s.first for s in shapes if s.channel.topic == t) for t in jts}
    merged = MergedJoints.build(first, robot.joint_names, resampler, use_header=header, velocity=with_velocity, rename=rename,
                                gap_ns=gap, period_ns=period)
    return merged, merged.sinks


def _other_joint_topics(shapes: list[TopicShape], chosen: list[str], robot: Robot, rename: JointMap | None) -> str:
    """A hint naming the JointState topics not chosen that carry robot joints (joints split over topics)."""
    others = [(s.channel.topic, topic_joints(s.first, robot.joint_names, rename)) for s in shapes if s.shape == JOINT and s.channel.topic not in chosen]
    others = [(t, j) for t, j in others if j]
    if not others:
        return ""
    return "; " + "; ".join(f"{t} carries {', '.join(j)}" for t, j in others) + ": add it with another --joint-topic to merge the topics"


def message_period_ns(source: LogSource, topic: str, lo: int | None = None, hi: int | None = None, probe: int = RATE_PROBE) -> float | None:
    """Median interval between the first ``probe`` messages on ``topic`` (log time, ns), or None."""
    t = []
    for m in source.iter_messages([topic], lo, hi, decode=False):
        t.append(m.log_ns)
        if len(t) >= probe:
            break
    dt = np.diff(np.sort(np.asarray(t, dtype=np.int64)))
    dt = dt[dt > 0]
    return float(np.median(dt)) if dt.size else None


def _choose_rate(msg_period_ns: float | None, opts: IngestOptions, report: DemoReport, topic: str | None = None) -> float:
    """The grid rate: the log's own (at most MAX_AUTO_RATE_HZ) or --rate; refuse a sparse log."""
    if msg_period_ns is None:  # fewer than two messages: the sample count check says so later
        report.rate_hz = opts.rate_hz or MAX_AUTO_RATE_HZ
        return report.rate_hz
    log_rate = 1e9 / msg_period_ns
    report.log_rate_hz = log_rate
    if log_rate < MIN_RATE_HZ:
        raise TooSparse(
            f"the joint states on {topic or report.joint_topic} arrive at {log_rate:.3g} Hz (median interval {msg_period_ns / 1e9:.3g} s), "
            f"below the {MIN_RATE_HZ:g} Hz floor: too sparse to smooth, differentiate and crop without inventing samples; "
            f"record the joint states at {MIN_RATE_HZ:g} Hz or more",
            path=report.source,
        )
    if opts.rate_hz is None:
        report.rate_hz = min(MAX_AUTO_RATE_HZ, log_rate)
    else:
        report.rate_hz = opts.rate_hz
        if opts.rate_hz > 1.05 * log_rate:
            report.warnings.append(
                f"--rate {opts.rate_hz:g} Hz upsamples joint states logged at {log_rate:.1f} Hz: "
                f"{100 * (1 - log_rate / opts.rate_hz):.0f} % of the samples are interpolated between messages"
            )
    return report.rate_hz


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
    source: LogSource, topics: list[str], sinks: dict[str, JointSamples], wrench: WrenchSamples | None,
    bounds: tuple[int | None, int | None], report: DemoReport, progress: Progress | None, total: int,
) -> None:
    lo, hi = bounds
    n_j = n_w = 0
    # the window goes to the reader: an indexed MCAP or a bag reads only the chunks it overlaps
    for m in source.iter_messages(topics, lo, hi):
        joints = sinks.get(m.topic)
        if joints is not None:
            joints.add(m.log_ns, m.msg)
            n_j += 1
        elif wrench is not None:
            wrench.add(m.log_ns, m.msg)
            n_w += 1
        if progress is not None and (n_j + n_w) % 8192 == 0:
            progress(n_j + n_w, total)
    for joints in sinks.values():
        joints.flush()
    if wrench is not None:
        wrench.flush()
    report.joint_messages, report.wrench_messages = n_j, n_w


def _wrench_samples(
    source: LogSource, topic: str, bounds: tuple[int | None, int | None], period: int, window: int, gap: int, header: bool,
) -> WrenchSamples:
    """The wrench stream on the joint states' grid; its gaps measured on its own message rate."""
    w_gap = int(max(GAP_PERIODS * (message_period_ns(source, topic, *bounds) or period), gap))
    return WrenchSamples(StreamResampler(6, period, window, "wrench", gap_ns=w_gap), use_header=header)


def _wrench_from_log(
    opts: IngestOptions, period: int, window: int, gap: int, header: bool, bounds: tuple[int | None, int | None],
    report: DemoReport,
) -> WrenchSamples:
    """The wrench of ``--wrench-log``, on the joint states' grid (grid points are absolute log
    times, so the two logs pair where their clocks agree and only there)."""
    if opts.wrench_log is None:
        raise UsageError("wrench_log is not set: there is no wrench log to read", params=("wrench_log",))
    with open_log(opts.wrench_log) as wsrc:
        wt = choose_topic(wsrc, topic_shapes(wsrc), WRENCH, opts.wrench_topic, "wrench_topic")
        if wt is None:
            raise TopicError(f"--wrench-log {opts.wrench_log}: no WrenchStamped-shaped topic", path=str(opts.wrench_log))
        lo, hi = bounds
        wrench = _wrench_samples(wsrc, wt, bounds, period, window, gap, header)
        n = 0
        for m in wsrc.iter_messages([wt], lo, hi):
            wrench.add(m.log_ns, m.msg)
            n += 1
        wrench.flush()
        if wsrc.loss:
            report.warnings.append(f"--wrench-log {opts.wrench_log}: {wsrc.loss.describe(n)}")
    if n == 0:
        raise EmptyLog(f"--wrench-log {opts.wrench_log}: no messages on {wt} in the joint states' time window",
                       path=str(opts.wrench_log))
    report.wrench_topic, report.wrench_messages = f"{wt} ({opts.wrench_log})", n
    return wrench


def _finish_streams(source: LogSource, joints: JointSamples | MergedJoints, wrench: WrenchSamples | None, report: DemoReport, period: int) -> Streams:
    report.malformed, report.no_robot_joints = joints.malformed, joints.no_robot_joints
    report.extra_joints = sorted(joints.extra_joints)
    jr = joints.resampler
    j = jr.finish()
    report.clean = jr.counts
    loss = source.loss
    if loss:
        report.data_loss = loss.describe(report.joint_messages + report.wrench_messages)
        report.loss = loss_record(loss, report, jr)
    report.warnings += source_warnings(source)  # a damaged MCAP summary: read in full, but said
    if mismatch := source.mismatch():
        report.warnings.append("metadata.yaml counts differ from the storage: " + "; ".join(mismatch))
    full = jr.median_period_ns
    if full is not None and report.log_rate_hz and 1e9 / full < 0.95 * report.log_rate_hz:
        report.warnings.append(
            f"the joint states arrive at {1e9 / full:.1f} Hz over the whole log, {report.log_rate_hz:.1f} Hz over its first "
            f"{RATE_PROBE} messages: the rate was chosen from those; pass --rate to choose it"
        )
    if full is not None:
        report.log_rate_hz = 1e9 / full
    w = wrench.resampler.finish() if wrench is not None else None
    if w is not None and w.index.size == 0:
        w = None
    v = joints.velocity.finish() if joints.velocity is not None else None
    if jr.first_ns is None:  # finish() raised already when no joint state was kept
        raise RuntimeError("the joint-state resampler kept no sample")
    return Streams(j, w, jr.first_ns, period, v if v is not None and v.index.size else None)


def loss_record(loss: Any, report: DemoReport, jr: StreamResampler | MergedStream) -> dict[str, Any]:
    """What a damaged log lost, for the dataset: bytes, messages, time spans (s from the first sample)."""
    origin = getattr(loss, "origin_ns", None) or jr.first_ns or 0
    spans = [
        [(d.start_ns - origin) / 1e9, (d.end_ns - origin) / 1e9]
        for d in getattr(loss, "damaged", []) if getattr(d, "start_ns", None) is not None and getattr(d, "end_ns", None) is not None
    ]
    lost = getattr(loss, "messages_lost", None)
    newest = jr.newest_ns
    return {
        "message": report.data_loss,
        "bytes_lost": int(loss.bytes_damaged), "bytes_total": int(loss.bytes_total),
        "messages_read": report.joint_messages + report.wrench_messages,
        "messages_salvaged": int(getattr(loss, "messages_salvaged", 0) or 0),
        "messages_lost": None if lost is None else int(lost),
        "lost_spans_s": spans,
        "read_until_s": None if newest is None or jr.first_ns is None else (newest - jr.first_ns) / 1e9,
    }


def _aligned(s: Streams) -> tuple[NDArray[np.int64], F64, F64 | None]:
    """Grid indices, q and wrench on the grid points both streams cover (views when both grids are gap-free)."""
    idx, q = s.joints.index, s.joints.values
    if s.wrench is None or idx.size == 0:  # no joint sample at all: the sample count says why
        return idx, q, None
    widx = s.wrench.index
    if _contiguous(idx) and _contiguous(widx):
        lo, hi = max(idx[0], widx[0]), min(idx[-1], widx[-1])
        if hi < lo:
            return idx, q, None
        j0, w0, n = int(lo - idx[0]), int(lo - widx[0]), int(hi - lo + 1)
        return idx[j0 : j0 + n], q[j0 : j0 + n], s.wrench.values[w0 : w0 + n]
    common, ji, wi = np.intersect1d(idx, widx, assume_unique=True, return_indices=True)
    if common.size == 0:
        return idx, q, None
    return common, q[ji], s.wrench.values[wi]


def _contiguous(idx: NDArray[np.int64]) -> bool:
    return idx.size == 0 or int(idx[-1] - idx[0]) + 1 == idx.size


def _pieces(idx: NDArray[np.int64]) -> list[tuple[int, int]]:
    """(start, stop) rows of the gap-free pieces of a grid index (it jumps at gaps)."""
    cuts = (np.flatnonzero(np.diff(idx) > 1) + 1).tolist()
    return list(zip([0, *cuts], [*cuts, idx.size], strict=True))


@dataclass
class Samples:
    """One log's samples after gap splitting: t (K,), q, u (K, n), wrench (K, 6) or None,
    tool points (K, 3), tool speed (K,), and the rows (start, stop) of each gap-free piece."""

    t: F64
    q: F64
    u: F64
    wrench: F64 | None
    points: F64
    speed: F64
    pieces: list[tuple[int, int]]


def _demos_from_streams(s: Streams, robot: Robot, opts: IngestOptions, report: DemoReport, path: Path) -> list[tuple[Demo, DemoReport]]:
    idx, q_raw, w = _aligned(s)
    _check_enough(q_raw.shape[0], opts, report)
    if s.wrench is not None and w is None:
        report.warnings.append("the wrench does not overlap the joint states in time: ignored")
    smp = _samples(s, idx, q_raw, w, robot, opts, report)
    del q_raw
    s.joints = Resampled(s.joints.index[:0], s.joints.values[:0])  # let the raw grid go: memory is per sample
    report.joint_range, report.rms_u = motion_figures(smp.q, smp.u)
    check_moves(report.joint_range, report.rms_u, "")
    sha = sha256_file(path)
    out = []
    for k, crops in enumerate(_crops(smp, w is not None, opts, report)):
        rep = replace(report, name=f"{report.name}_{k + 1:02d}", warnings=list(report.warnings)) if opts.split else report
        out.append((_demo(smp, crops, opts, rep, path, sha), rep))
    return out


def _samples(s: Streams, idx: NDArray[np.int64], q_raw: F64, w: F64 | None, robot: Robot, opts: IngestOptions, report: DemoReport) -> Samples:
    """Cut at gaps, smooth and differentiate each gap-free piece, choose the velocity source."""
    rate = report.rate_hz
    _note_gaps(s, report)
    shortest = max(opts.min_samples, opts.polyorder + 2)
    pieces = [(a, b) for a, b in _pieces(idx) if b - a >= shortest]
    dropped = len(_pieces(idx)) - len(pieces)
    if dropped:
        report.warnings.append(f"{dropped} gap-free pieces shorter than {shortest} samples dropped")
    if not pieces:
        raise BadSamples(
            f"no gap-free stretch of at least {shortest} samples: the joint states have {len(report.gaps)} gaps "
            f"longer than {report.gap_s:g} s", path=report.source,
        )
    window_s = _window_s(opts, rate, report)
    rows = np.concatenate([np.arange(a, b) for a, b in pieces]) if len(pieces) > 1 or pieces[0] != (0, idx.size) else None
    k = idx.size if rows is None else rows.size
    q, u = np.empty((k, robot.nq)), np.empty((k, robot.nq))
    new_pieces, o = [], 0
    for a, b in pieces:  # pieces, not samples: nothing is smoothed or differentiated across a gap
        q[o : o + b - a], u[o : o + b - a] = smooth(q_raw[a:b], rate, window_s, opts.polyorder)
        new_pieces.append((o, o + b - a))
        o += b - a
    gi = idx if rows is None else idx[rows]
    t = (gi * s.period_ns - s.t0_ns) / 1e9
    report.resampled = k
    report.duration_s = float(t[-1])
    u = _velocity(s, gi, u, q_raw if rows is None else q_raw[rows], new_pieces, rate, window_s, opts, report)
    points = tool_positions(robot, q)
    spd = np.concatenate([speed(points[a:b], rate) for a, b in new_pieces])
    wk = None if w is None else (w if rows is None else w[rows])
    return Samples(t, q, u, wk, points, spd, new_pieces)


def _note_gaps(s: Streams, report: DemoReport) -> None:
    gaps = merge_intervals(list(s.joints.gaps) + (list(s.wrench.gaps) if s.wrench is not None else []))
    report.gaps = [((a - s.t0_ns) / 1e9, (b - s.t0_ns) / 1e9) for a, b in gaps]
    if gaps:
        longest = max(report.gaps, key=lambda g: g[1] - g[0])
        report.warnings.append(
            f"{len(gaps)} recording gap{'s' if len(gaps) > 1 else ''} longer than {report.gap_s:g} s "
            f"(longest {longest[1] - longest[0]:.2f} s at {longest[0]:.2f} s): nothing is interpolated across "
            f"{'them' if len(gaps) > 1 else 'it'}; the log is cut into {len(gaps) + 1} pieces there"
        )


def _window_s(opts: IngestOptions, rate: float, report: DemoReport) -> float:
    """The smoothing window, widened to polyorder + 2 samples when the rate is low."""
    if opts.smooth_s == 0 or round(opts.smooth_s * rate) >= opts.polyorder + 2:
        return opts.smooth_s
    wider = (opts.polyorder + 2) / rate
    report.warnings.append(
        f"--smooth {opts.smooth_s:g} s is {opts.smooth_s * rate:.1f} samples at {rate:.1f} Hz: "
        f"widened to {opts.polyorder + 2} samples ({wider:.2f} s) for the order-{opts.polyorder} Savitzky–Golay filter"
    )
    return wider


def _velocity(s: Streams, gi: NDArray[np.int64], u_pos: F64, q_rows: F64, pieces: list[tuple[int, int]], rate: float, window_s: float, opts: IngestOptions, report: DemoReport) -> F64:
    """u from the log's velocities or the positions (:func:`~lwcpl_cli.ingest.velocity.choose_velocity`)."""
    v, missing = None, ""
    if opts.velocity != "positions":
        v, missing = _log_velocity(s.velocity, gi)
    try:
        u, choice = choose_velocity(opts.velocity, v, u_pos, q_rows, pieces, rate, window_s, opts.polyorder, missing=missing)
    except UsageError as exc:
        raise exc.reworded(f"{exc.message} ({report.joint_topic})") from exc
    report.velocity_source, report.velocity_agreement, report.velocity_noise = choice.source, choice.agreement, choice.noise
    report.warnings += choice.warnings
    return u


def _log_velocity(v: Resampled | None, gi: NDArray[np.int64]) -> tuple[F64 | None, str]:
    """The logged velocities at grid indices ``gi``, or None and why not."""
    if v is None:
        return None, "the log has no velocities"
    at = np.minimum(np.searchsorted(v.index, gi), v.index.size - 1)
    if not np.array_equal(v.index[at], gi):
        return None, "the log's velocities do not cover every sample"
    return v.values[at], ""


def _crops(smp: Samples, has_wrench: bool, opts: IngestOptions, report: DemoReport) -> list[list[Crop]]:
    """The crops of each demonstration (one list per demonstration), in sample rows."""
    rate = report.rate_hz
    if not opts.crop:
        return [[Crop(a, b, "none") for a, b in smp.pieces]]
    if has_wrench:
        if smp.wrench is None:  # has_wrench says the samples carry one
            raise RuntimeError("a crop by force without wrench samples")
        mask, thr = force_contact(smp.wrench[:, 2], threshold=opts.contact_force)
        template, bridge = Crop(0, 0, "force", thr), int(0.2 * rate)
    else:
        mask, vthr, tol = motion_contact(smp.points, smp.speed)
        template, bridge = Crop(0, 0, "motion", vthr, tol), int(0.5 * rate)
    if opts.split:  # without a wrench, moving is contact: the plane test would join the planes it is to split
        return _split(smp, mask if has_wrench else smp.speed > template.threshold, rate, report)
    runs = contact_crops(mask, smp.speed, smp.pieces, bridge, 3, template)
    if not runs:
        raise NoContact("no in-contact run of at least 3 samples; keep every sample with --no-crop")
    longest = max(runs, key=lambda c: c.n_samples)
    shortest = max(opts.min_samples, int(MIN_RUN_S * rate))
    keep = [longest] if opts.segments == "longest" else [c for c in runs if c is longest or c.n_samples >= shortest]
    keep = [c for c in keep if c is longest or moves(smp.q[c.start : c.stop], smp.u[c.start : c.stop])]
    report.dropped_runs = len(runs) - len(keep)
    return [keep]


def _split(smp: Samples, contact: NDArray[np.bool_], rate: float, report: DemoReport) -> list[list[Crop]]:
    crops = []
    for a, b in smp.pieces:
        crops += [Crop(a + c.start, a + c.stop, c.method) for c in split_segments(smp.points[a:b], contact[a:b], smp.speed[a:b], rate)]
    if not crops:
        raise NoContact(f"--split found no constant-constraint segment of at least 3 s in {report.source}")
    return [[c] for c in crops]


def _demo(smp: Samples, crops: list[Crop], opts: IngestOptions, rep: DemoReport, path: Path, sha: str) -> Demo:
    """One demonstration from its crops (views for one crop, copies for several)."""
    n = sum(c.n_samples for c in crops)
    _check_enough(n, opts, rep, after_crop=True)
    first, last = crops[0], crops[-1]
    rep.crop = Crop(first.start, last.stop, first.method, first.threshold, first.plane_tol)
    rep.crop_start_s, rep.crop_end_s, rep.kept_samples = float(smp.t[first.start]), float(smp.t[last.stop - 1]), n
    rep.segments = [(float(smp.t[c.start]), float(smp.t[c.stop - 1]), c.n_samples) for c in crops]
    sel: slice | NDArray[np.intp] = slice(first.start, first.stop) if len(crops) == 1 else np.concatenate([np.arange(c.start, c.stop) for c in crops])
    segment = np.repeat(np.arange(len(crops), dtype=np.int32), [c.n_samples for c in crops])
    q, u = smp.q[sel], smp.u[sel]
    if opts.crop:
        check_moves(*motion_figures(q, u), " in the in-contact part")
    rep.circle = _circle(smp.points[sel], segment, opts) if opts.circle else None
    return Demo(
        name=rep.name, t=smp.t[sel], q=q, u=u, wrench=None if smp.wrench is None else smp.wrench[sel], circle=rep.circle,
        source=str(path), source_sha256=sha, rate_hz=rep.rate_hz, crop_start=rep.crop_start_s, crop_end=rep.crop_end_s,
        segment=segment, gaps=list(rep.gaps), velocity_source=rep.velocity_source, velocity_agreement=rep.velocity_agreement,
        data_loss=rep.loss,
    )


def _circle(points: F64, segment: NDArray[np.int32], opts: IngestOptions) -> Circle:
    try:
        circle = fit_circle(points, min_laps=opts.min_laps, segment=segment)
        if circle.radius < MIN_RADIUS_M:
            raise NotCircular(f"the tool path circles no more than {1e3 * circle.radius:.2f} mm (at least {1e3 * MIN_RADIUS_M:g} mm needed)")
        return circle
    except NotCircular as exc:
        raise exc.reworded(
            f"{exc.message}; if the demonstrations are not circles (lines, letters, free wiping), ingest with --no-circle "
            "(and fit with --regressors linear)"
        ) from exc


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


