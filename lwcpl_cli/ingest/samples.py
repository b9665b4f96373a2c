"""From decoded messages to blocks of samples: joints keyed by name into the robot's order.

The per-message work is only field access and list appends; every ``block`` messages the
lists become numpy arrays (one fancy-indexed assignment per distinct joint-name tuple) and
go to a :class:`~lwcpl_cli.ingest.resample.StreamResampler`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from lwcpl_cli.ingest.resample import StreamResampler
from lwcpl_cli.logs.decoders import field as get
from lwcpl_cli.logs.decoders import stamp_ns, wrench_part, wrench_values
from lwcpl_cli.errors import UsageError
from lwcpl_cli.logs.errors import JointMismatch

BLOCK = 8192


@dataclass
class JointMap:
    """``--joint-map``: log joint names → robot joint names.

    ``old=new`` renames the joint ``old``; a key that is not a whole joint name of the log
    acts as a prefix (``fr3_=panda_`` turns ``fr3_joint1`` into ``panda_joint1``, and
    ``left_=`` strips the prefix of one arm of a two-arm log); the longest matching prefix
    wins. ``used`` records the keys that matched.
    """

    pairs: dict[str, str]
    used: set[str] = field(default_factory=set)

    @classmethod
    def parse(cls, text: str) -> JointMap:
        pairs: dict[str, str] = {}
        for entry in (e.strip() for e in text.split(",")):
            old, sep, new = entry.partition("=")
            if not entry or not sep or not old.strip():  # an empty new name strips a prefix (left_=)
                raise UsageError(f"--joint-map {text!r}: expected old=new[,old=new...] (a key may be a prefix: fr3_=panda_, left_=), got {entry!r}")
            pairs[old.strip()] = new.strip()
        return cls(pairs)

    def __call__(self, name: str) -> str:
        if name in self.pairs:
            self.used.add(name)
            return self.pairs[name]
        for old in sorted((k for k in self.pairs if name.startswith(k)), key=len, reverse=True)[:1]:
            self.used.add(old)
            return self.pairs[old] + name[len(old):]
        return name

    @property
    def unused(self) -> list[str]:
        return [k for k in self.pairs if k not in self.used]


@dataclass
class NameMap:
    """Where the joints of one name tuple go: source positions → robot columns."""

    src: NDArray[np.intp]
    dst: NDArray[np.intp]
    extra: tuple[str, ...]


@dataclass
class JointSamples:
    """Accumulates JointState messages for the robot joints ``joint_names``."""

    joint_names: tuple[str, ...]
    resampler: StreamResampler
    use_header: bool = False
    velocity: StreamResampler | None = None  # also collect the messages' velocities (same grid)
    rename: JointMap | None = None  # --joint-map, applied to the log's names
    block: int = BLOCK
    malformed: int = 0
    no_robot_joints: int = 0
    no_stamp: int = 0
    extra_joints: set[str] = field(default_factory=set)
    log_names: set[str] = field(default_factory=set)
    seen: NDArray[np.bool_] = field(init=False)

    def __post_init__(self) -> None:
        self._index = {n: i for i, n in enumerate(self.joint_names)}
        self._maps: dict[tuple[str, ...], int] = {}
        self._map_list: list[NameMap] = []
        self._t: list[int] = []
        self._k: list[int] = []
        self._p: list[Sequence[float]] = []
        self._v: list[Sequence[float]] = []
        self.seen = np.zeros(len(self.joint_names), dtype=bool)

    def add(self, log_ns: int, msg: Any) -> None:
        names = tuple(get(msg, "name"))
        key = self._maps.get(names)
        if key is None:
            key = self._new_map(names)
        t = log_ns
        if self.use_header:
            h = stamp_ns(msg)
            if h is None:
                self.no_stamp += 1
            else:
                t = h
        self._t.append(t)
        self._k.append(key)
        self._p.append(get(msg, "position"))
        if self.velocity is not None:
            v = get(msg, "velocity")
            self._v.append(() if v is None else v)
        if len(self._t) >= self.block:
            self.flush()

    def _new_map(self, log_names: tuple[str, ...]) -> int:
        names = tuple(map(self.rename, log_names)) if self.rename is not None else log_names
        src = [i for i, n in enumerate(names) if n in self._index]
        dst = [self._index[names[i]] for i in src]
        extra = tuple(n for n in names if n not in self._index)
        self.extra_joints.update(extra)
        self.log_names.update(names)
        self.seen[dst] = True
        self._map_list.append(NameMap(np.asarray(src, dtype=np.intp), np.asarray(dst, dtype=np.intp), extra))
        self._maps[log_names] = len(self._map_list) - 1
        return self._maps[log_names]

    def flush(self) -> None:
        if not self._t:
            return
        t = np.asarray(self._t, dtype=np.int64)
        keys = np.asarray(self._k)
        values = np.zeros((t.size, len(self.joint_names)))
        carried = np.zeros(values.shape, dtype=bool)
        keep = np.ones(t.size, dtype=bool)
        groups = [(self._map_list[key], np.flatnonzero(keys == key)) for key in np.unique(keys)]
        for m, rows in groups:
            self._fill(m, rows, values, carried, keep)
        if self.velocity is not None:
            self._push_velocity(t, keep, groups)
        self._t, self._k, self._p, self._v = [], [], [], []
        self.resampler.push(t[keep], values[keep], carried[keep])

    def _push_velocity(self, t: NDArray[np.int64], keep: NDArray[np.bool_], groups: list[tuple[NameMap, NDArray[np.intp]]]) -> None:
        """The velocities of the kept messages whose velocity array has one entry per name."""
        if self.velocity is None:  # only called when velocities are collected
            raise RuntimeError("_push_velocity without a velocity resampler")
        values = np.zeros((t.size, len(self.joint_names)))
        carried = np.zeros(values.shape, dtype=bool)
        for m, rows in groups:
            width = len(m.src) + len(m.extra)
            good = rows[keep[rows]]
            good = good[np.fromiter((len(self._v[r]) == width for r in good), dtype=bool, count=good.size)]
            if m.dst.size == 0 or good.size == 0:
                continue
            try:
                block = np.asarray([self._v[r] for r in good], dtype=np.float64).reshape(good.size, width)
            except (TypeError, ValueError):
                block = np.asarray([_floats(self._v[r], width) for r in good]).reshape(good.size, width)
            values[np.ix_(good, m.dst)] = block[:, m.src]
            carried[np.ix_(good, m.dst)] = True
        has = carried.any(axis=1)
        self.velocity.push(t[has], values[has], carried[has])

    def _fill(self, m: NameMap, rows: NDArray[np.intp], values: NDArray[np.float64], carried: NDArray[np.bool_], keep: NDArray[np.bool_]) -> None:
        width = len(m.src) + len(m.extra)
        ok = np.fromiter((len(self._p[r]) == width for r in rows), dtype=bool, count=rows.size)
        self.malformed += int((~ok).sum())
        if m.dst.size == 0:
            self.no_robot_joints += int(ok.sum())
        good = rows[ok]
        keep[rows[~ok]] = False
        if m.dst.size == 0 or good.size == 0:
            keep[good] = False
            return
        try:
            block = np.asarray([self._p[r] for r in good], dtype=np.float64).reshape(good.size, width)
        except (TypeError, ValueError):  # a non-numeric position somewhere: count the rows, drop them
            block = np.asarray([_floats(self._p[r], width) for r in good]).reshape(good.size, width)
            bad = ~np.isfinite(block).any(axis=1) & np.isnan(block).all(axis=1)
            self.malformed += int(bad.sum())
            keep[good[bad]] = False
        values[np.ix_(good, m.dst)] = block[:, m.src]
        carried[np.ix_(good, m.dst)] = True

    def check_names(self, robot_name: str, topic: str) -> None:
        """Raise JointMismatch when some robot joint never appeared."""
        missing = [n for n, s in zip(self.joint_names, self.seen, strict=True) if not s]
        if not missing:
            return
        got = ", ".join(sorted(self.log_names)) or "none"
        raise JointMismatch(
            f"joint names on {topic} do not match robot {robot_name}: missing {', '.join(missing)}; "
            f"the log has {got}; choose the robot with --robot or --urdf, or rename joints with --joint-map old=new "
            "(a key may be a prefix: fr3_=panda_)"
        )


def _floats(row: Sequence[Any], width: int) -> list[float]:
    try:
        return [float(x) for x in row]
    except (TypeError, ValueError):
        return [np.nan] * width


@dataclass
class WrenchSamples:
    """Accumulates wrench messages as [fx fy fz tx ty tz]."""

    resampler: StreamResampler
    use_header: bool = False
    block: int = BLOCK
    frames: set[str] = field(default_factory=set)

    def __post_init__(self) -> None:
        self._t: list[int] = []
        self._w: list[list[float]] = []

    def add(self, log_ns: int, msg: Any) -> None:
        t = stamp_ns(msg) if self.use_header else None
        self._t.append(log_ns if t is None else t)
        self._w.append(wrench_values(wrench_part(msg)))
        if not self.frames:
            header = get(msg, "header")
            self.frames.add(str(get(header, "frame_id") if header is not None else get(msg, "frame_id") or ""))
        if len(self._t) >= self.block:
            self.flush()

    def flush(self) -> None:
        if not self._t:
            return
        w = np.asarray(self._w, dtype=np.float64)
        self.resampler.push(np.asarray(self._t, dtype=np.int64), w, np.ones(w.shape, dtype=bool))
        self._t, self._w = [], []
