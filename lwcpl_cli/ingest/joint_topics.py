"""Joint states split over several topics (``--joint-topic A --joint-topic B``), merged by name and time.

Each topic contributes the robot joints named in its first message (after ``--joint-map``)
and is cleaned and resampled by a :class:`~lwcpl_cli.ingest.resample.StreamResampler` of its
own, with its own gaps, onto the absolute grid ``k · period_ns`` that every stream shares.
The merged stream holds the grid points that every topic covers:

- a gap on one topic is a gap of the merged stream (nothing is interpolated across it);
- where the topics' spans differ by more than a gap, the part not covered by all of them is
  left out, with a warning naming the topic;
- topics that share no time at all are refused (:class:`~lwcpl_cli.logs.errors.BadSamples`, exit 6);
- a joint carried by two topics is taken from the first one given, and only when the two
  agree to within ``AGREE_RAD`` at every shared grid point (the same measurement republished,
  e.g. an aggregated ``/joint_states`` beside a controller's state); otherwise it is refused
  (:class:`~lwcpl_cli.ingest.errors.JointConflict`, exit 2), naming the joint and both topics;
- a topic that carries none of the robot's joints is ignored, with a warning; a robot joint
  that appears on a topic only after its first message is ignored there, with a warning.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from lwcpl_cli.ingest.errors import JointConflict
from lwcpl_cli.ingest.resample import CleanCounts, Resampled, StreamResampler, merge_intervals
from lwcpl_cli.ingest.samples import JointMap, JointSamples
from lwcpl_cli.logs.decoders import field as get
from lwcpl_cli.logs.errors import BadSamples, JointMismatch

AGREE_RAD = 1e-3  # a joint on two topics: the same measurement when they differ by no more than this
I64 = NDArray[np.int64]


def topic_joints(first: Any, robot_names: Sequence[str], rename: JointMap | None) -> tuple[str, ...]:
    """The robot joints that a topic's first message names, in the robot's order."""
    names = [str(n) for n in (get(first, "name") or ())]
    have = set(map(rename, names) if rename is not None else names)
    return tuple(n for n in robot_names if n in have)


@dataclass
class _Part:
    topic: str
    joints: tuple[str, ...]
    samples: JointSamples
    out: Resampled | None = None
    velocity: Resampled | None = None


@dataclass
class MergedJoints:
    """Several topics' joint states as one stream of the robot's joints (JointSamples' interface)."""

    robot_names: tuple[str, ...]
    parts: list[_Part]
    gap_ns: int
    period_ns: int
    log_names: set[str] = field(default_factory=set)
    notes: list[str] = field(default_factory=list)  # warnings for the report

    @classmethod
    def build(
        cls, first: Mapping[str, Any], robot_names: tuple[str, ...], make: Callable[[int, str], StreamResampler],
        *, use_header: bool, velocity: bool, rename: JointMap | None, gap_ns: int, period_ns: int,
    ) -> MergedJoints:
        """``first``: topic → its first message, in the order given; ``make(n, label)`` a resampler."""
        parts, notes, log_names = [], [], set[str]()
        for topic, msg in first.items():
            names = [str(n) for n in (get(msg, "name") or ())]
            log_names.update(map(rename, names) if rename is not None else names)
            joints = topic_joints(msg, robot_names, rename)
            if not joints:
                notes.append(f"--joint-topic {topic} carries none of the robot's joints (it has {', '.join(names) or 'none'}): ignored")
                continue
            vel = make(len(joints), f"velocities on {topic}") if velocity else None
            samples = JointSamples(joints, make(len(joints), f"joint states on {topic}"), use_header=use_header, velocity=vel, rename=rename)
            parts.append(_Part(topic, joints, samples))
        return cls(robot_names, parts, gap_ns, period_ns, log_names, notes)

    @property
    def sinks(self) -> dict[str, JointSamples]:
        """topic → the samples its messages go to."""
        return {p.topic: p.samples for p in self.parts}

    @property
    def topics(self) -> str:
        return " + ".join(p.topic for p in self.parts)

    # ------------------------------------------------------------ JointSamples' interface

    def flush(self) -> None:
        for p in self.parts:
            p.samples.flush()

    @property
    def malformed(self) -> int:
        return sum(p.samples.malformed for p in self.parts)

    @property
    def no_robot_joints(self) -> int:
        return sum(p.samples.no_robot_joints for p in self.parts)

    @property
    def extra_joints(self) -> set[str]:
        return {n for p in self.parts for n in p.samples.extra_joints if n not in self.robot_names}

    @property
    def resampler(self) -> MergedStream:
        if not hasattr(self, "_stream"):
            self._stream = MergedStream(self, velocity=False)
        return self._stream

    @property
    def velocity(self) -> MergedStream | None:
        if not self.parts or self.parts[0].samples.velocity is None:
            return None
        if not hasattr(self, "_velocity"):
            self._velocity = MergedStream(self, velocity=True)
        return self._velocity

    def check_names(self, robot_name: str, topic: str) -> None:
        """Raise JointMismatch when some robot joint is on none of the topics."""
        have = {n for p in self.parts for n in p.joints}
        missing = [n for n in self.robot_names if n not in have]
        if missing:
            per_topic = "; ".join(f"{p.topic} has {', '.join(p.joints)}" for p in self.parts) or "none of them has a robot joint"
            raise JointMismatch(
                f"joint names on {topic} do not match robot {robot_name}: missing {', '.join(missing)} on every topic "
                f"({per_topic}; the log has {', '.join(sorted(self.log_names)) or 'none'}); add the topic that carries them "
                "with another --joint-topic, choose the robot with --robot or --urdf, or rename joints with --joint-map"
            )
        for p in self.parts:
            late = sorted(n for n in p.samples.extra_joints if n in self.robot_names)
            if late:
                self.notes.append(f"{p.topic}: {', '.join(late)} appear only after its first message: ignored on that topic")


class MergedStream:
    """The merged positions (or velocities) of :class:`MergedJoints` (StreamResampler's interface)."""

    def __init__(self, merged: MergedJoints, *, velocity: bool) -> None:
        self._m = merged
        self._velocity = velocity

    def _resamplers(self) -> list[StreamResampler]:
        out = [p.samples.velocity if self._velocity else p.samples.resampler for p in self._m.parts]
        return [r for r in out if r is not None]

    @property
    def counts(self) -> CleanCounts:
        total = CleanCounts()
        for r in self._resamplers():
            c = r.counts
            total.received += c.received
            total.non_finite += c.non_finite
            total.duplicates += c.duplicates
            total.reordered += c.reordered
            total.max_gap_s = max(total.max_gap_s, c.max_gap_s)
        return total

    @property
    def median_period_ns(self) -> float | None:
        """The slowest topic's: the merged grid cannot be denser than its sparsest stream."""
        periods = [p for p in (r.median_period_ns for r in self._resamplers()) if p is not None]
        return max(periods) if periods else None

    @property
    def first_ns(self) -> int | None:
        firsts = [r.first_ns for r in self._resamplers() if r.first_ns is not None]
        return min(firsts) if firsts else None

    @property
    def newest_ns(self) -> int | None:
        newest = [r.newest_ns for r in self._resamplers() if r.newest_ns is not None]
        return max(newest) if newest else None

    def finish(self) -> Resampled:
        parts = self._m.parts
        outs = [r.finish() for r in self._resamplers()]
        if self._velocity:
            # some topic has no velocities: none for the merged stream
            if len(outs) < len(parts) or any(o.index.size == 0 for o in outs):
                return Resampled(np.empty(0, dtype=np.int64), np.empty((0, len(self._m.robot_names))))
            return _merge(parts, outs, self._m.robot_names, None)
        _check_overlap(parts, outs, self.first_ns or 0)
        merged = _merge(parts, outs, self._m.robot_names, self.first_ns or 0)
        self._m.notes += _span_notes(parts, outs, merged.index, self._m.period_ns, self._m.gap_ns, self.first_ns or 0)
        return merged


def _common(indices: list[I64]) -> I64:
    """Grid indices present in every stream (each sorted and unique)."""
    if all(i.size and int(i[-1] - i[0]) + 1 == i.size for i in indices):  # gap-free: a range
        lo, hi = max(int(i[0]) for i in indices), min(int(i[-1]) for i in indices)
        return np.arange(lo, hi + 1, dtype=np.int64) if hi >= lo else np.empty(0, dtype=np.int64)
    common = indices[0]
    for i in indices[1:]:
        common = np.intersect1d(common, i, assume_unique=True)
    return common


def _merge(parts: list[_Part], outs: list[Resampled], robot_names: tuple[str, ...], t0: int | None) -> Resampled:
    """Columns by name on the common grid; a joint on two topics must agree (checked unless ``t0`` is None)."""
    common = _common([o.index for o in outs])
    col = {n: j for j, n in enumerate(robot_names)}
    values = np.empty((common.size, len(robot_names)))
    owner: dict[str, str] = {}
    for p, o in zip(parts, outs, strict=True):
        rows = np.searchsorted(o.index, common)
        for k, name in enumerate(p.joints):  # joints (≤ 7 per topic), not samples
            v = o.values[rows, k]
            if name not in owner:
                owner[name], values[:, col[name]] = p.topic, v
            elif t0 is not None:
                _agree(name, (owner[name], p.topic), values[:, col[name]], v, common * p.samples.resampler.period_ns - t0)
    gaps = merge_intervals([g for o in outs for g in o.gaps])
    return Resampled(common, values, gaps)


def _agree(name: str, topics: tuple[str, str], a: NDArray[np.float64], b: NDArray[np.float64], t_ns: I64) -> None:
    if a.size == 0:
        return
    first, second = topics
    diff = np.abs(a - b)
    worst = int(diff.argmax())
    if diff[worst] > AGREE_RAD:
        at = int(t_ns[worst]) / 1e9
        raise JointConflict(
            f"joint {name} is on both {first} and {second}, and they disagree by up to {diff[worst]:.3g} rad "
            f"(at {at:.2f} s; at most {AGREE_RAD:g} rad is taken as the same measurement): pass only the topic "
            f"that carries this robot's {name} (a two-arm log whose arms share joint names: one arm per run)"
        )


def _check_overlap(parts: list[_Part], outs: list[Resampled], t0: int) -> None:
    """Refuse topics that share no time (or one with no usable sample), naming them."""
    empty = [(p, o) for p, o in zip(parts, outs, strict=True) if o.index.size == 0]
    if empty:
        p = empty[0][0]
        c, s = p.samples.resampler.counts, p.samples
        n = c.received + s.malformed + s.no_robot_joints  # rows dropped before resampling, and the rest
        raise BadSamples(f"no usable joint-state samples on {p.topic}: of its {n} messages {s.malformed} malformed, "
                         f"{s.no_robot_joints} without its joints, {c.non_finite} with NaN or inf")
    if _common([o.index for o in outs]).size:
        return
    period = parts[0].samples.resampler.period_ns
    spans = ", ".join(f"{p.topic} {(o.index[0] * period - t0) / 1e9:.2f}–{(o.index[-1] * period - t0) / 1e9:.2f} s" for p, o in zip(parts, outs, strict=True))
    raise BadSamples(f"the joint topics share no time ({spans}): no sample has every joint; record them together, or pass one --joint-topic")


def _span_notes(parts: list[_Part], outs: list[Resampled], common: I64, period: int, gap_ns: int, t0: int) -> list[str]:
    """Warnings for topics whose span or gaps cost samples the other topics had."""
    def s(ns: int) -> str:
        return f"{(ns - t0) / 1e9:.2f}"

    lo, hi = int(common[0]) * period, int(common[-1]) * period
    spans = [(p.topic, int(o.index[0]) * period, int(o.index[-1]) * period) for p, o in zip(parts, outs, strict=True)]
    notes = []
    if any(lo - a > gap_ns or b - hi > gap_ns for _, a, b in spans):
        each = ", ".join(f"{t} {s(a)}–{s(b)} s" for t, a, b in spans)
        notes.append(f"the joint topics share only {s(lo)}–{s(hi)} s ({each}): the rest is left out")
    for p, o in zip(parts, outs, strict=True):
        if o.gaps:
            notes.append(f"{p.topic} has {len(o.gaps)} recording gap{'s' if len(o.gaps) > 1 else ''}: every joint topic is cut there")
    return notes
