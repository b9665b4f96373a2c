"""Streaming cleaning and resampling onto a uniform grid, in bounded memory.

Samples arrive in blocks (``push``) in roughly increasing time. Each column (a joint, or a
wrench component) has its own samples: a message carrying a subset of joints fills only
its columns (``carried``), so publishers with different subsets merge by name here.

Per block: entries that are NaN/inf are dropped (rows counted); the block is merged into a
pending buffer sorted by time; everything older than ``newest − reorder_window`` is final
(later arrivals that old are a clock jump: TimeWentBackwards); per column, duplicate times
keep the first entry (rows counted); final entries are interpolated linearly onto the grid
``k · period_ns`` (absolute nanoseconds, so different streams share one grid) up to the
newest time every column has reached. Memory: the output grid plus one block plus the
reorder window, whatever the log's length.

Gaps: with ``gap_ns`` set, every interval between consecutive samples of a column longer
than ``gap_ns`` is recorded (``gaps``, merged over columns, as (last before, first after)
ns) and no grid point strictly inside it is emitted: nothing is interpolated across a gap,
and the output index jumps there (ingest cuts the stream into segments at the jumps).
The message intervals (row times) go into a log-binned histogram (0.1 % bins) for the
stream's median message period (``median_period_ns``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from lwcpl_cli.logs.errors import TimeWentBackwards

I64 = NDArray[np.int64]
F64 = NDArray[np.float64]
B = NDArray[np.bool_]


@dataclass
class CleanCounts:
    """What cleaning removed, in samples (messages)."""

    received: int = 0
    non_finite: int = 0
    duplicates: int = 0
    reordered: int = 0
    max_gap_s: float = 0.0


@dataclass
class Resampled:
    """Output of a stream: grid indices (G,) (time = index · period_ns, increasing, with jumps
    at gaps) and values (G, n); ``gaps`` the (last sample before, first after) ns of each."""

    index: I64
    values: F64
    gaps: list[tuple[int, int]] = field(default_factory=list)


def invented(index: I64, period_ns: int, gaps: list[tuple[int, int]]) -> B:
    """Grid points (index · period_ns) strictly inside a gap (a, b): interpolated, not measured."""
    out = np.zeros(index.shape[0], dtype=bool)
    if not gaps or index.size == 0:
        return out
    g = np.asarray(gaps, dtype=np.int64)
    first = -(-(g[:, 0] + 1) // period_ns)  # first grid index after a
    last = (g[:, 1] - 1) // period_ns  # last grid index before b
    for a, b in zip((first - index[0]).tolist(), (last - index[0]).tolist(), strict=True):  # gaps, not samples
        if b >= a:
            out[max(a, 0) : max(b + 1, 0)] = True
    return out


def merge_intervals(intervals: list[tuple[int, int]]) -> list[tuple[int, int]]:
    """Union of (start, end) intervals, sorted."""
    out: list[tuple[int, int]] = []
    for a, b in sorted(intervals):
        if out and a <= out[-1][1]:
            out[-1] = (out[-1][0], max(out[-1][1], b))
        else:
            out.append((a, b))
    return out


LOG_BIN = np.log(1.001)


@dataclass
class StreamResampler:
    """Clean and resample one stream of ``n`` columns onto the grid of ``period_ns``.

    reorder_window_ns : how far back in time a late sample may arrive and still be sorted in
    """

    n: int
    period_ns: int
    reorder_window_ns: int = 1_000_000_000
    label: str = "joint states"
    counts: CleanCounts = field(default_factory=CleanCounts)
    gap_ns: int | None = None

    def __post_init__(self) -> None:
        self._t = np.empty(0, dtype=np.int64)
        self._v = np.empty((0, self.n))
        self._c = np.empty((0, self.n), dtype=bool)
        self._newest: int | None = None
        self._final_until: int | None = None  # entries with t <= this are final
        self._carry_t = np.full(self.n, np.iinfo(np.int64).min)  # last final entry per column
        self._carry_v = np.full(self.n, np.nan)
        self._next_index: int | None = None
        self._out = _Growing(self.n)
        self._last_arrival: int | None = None
        self._last_final: int | None = None  # newest final row time (message intervals)
        self._hist = np.zeros(0, dtype=np.int64)  # message intervals, log bins of 0.1 %
        self._gaps: list[tuple[int, int]] = []
        self.first_ns: int | None = None

    # ------------------------------------------------------------ input

    def push(self, t: I64, values: F64, carried: B) -> None:
        """Add a block: t (m,) ns, values (m, n), carried (m, n) (False = not in the message)."""
        if t.size == 0:
            return
        self.counts.received += int(t.size)
        bad = carried & ~np.isfinite(values)
        self.counts.non_finite += int(bad.any(axis=1).sum())
        carried = carried & ~bad
        self._check_order(t)
        order = np.argsort(np.concatenate([self._t, t]), kind="stable")
        self._t = np.concatenate([self._t, t])[order]
        self._v = np.concatenate([self._v, values])[order]
        self._c = np.concatenate([self._c, carried])[order]
        assert self._newest is not None  # _check_order has just set it
        self._finalise(self._newest - self.reorder_window_ns)

    def _check_order(self, t: I64) -> None:
        prev = np.concatenate([[self._last_arrival if self._last_arrival is not None else t[0]], t[:-1]])
        self.counts.reordered += int((t < prev).sum())
        running = np.maximum.accumulate(np.concatenate([[self._newest if self._newest is not None else t[0]], t]))[1:]
        back = running - t
        worst = int(back.argmax())
        if back[worst] > self.reorder_window_ns:
            raise TimeWentBackwards(
                f"{self.label}: time goes backwards by {back[worst] / 1e9:.3f} s at sample {self.counts.received - t.size + worst} "
                f"(more than the {self.reorder_window_ns / 1e9:g} s reorder window): two recordings or a clock reset? "
                "cut the log with --start/--end, or try --time-source log"
            )
        self._newest = int(running[-1])
        self._last_arrival = int(t[-1])
        first = int(t.min())
        self.first_ns = first if self.first_ns is None else min(self.first_ns, first)

    def finish(self) -> Resampled:
        """Finalise everything pending; the stream's grid indices and values."""
        if self._newest is not None:
            self._finalise(self._newest)
        out = self._out.result()
        out.gaps = merge_intervals(self._gaps)
        return out

    @property
    def newest_ns(self) -> int | None:
        """The latest sample time seen, ns."""
        return self._newest

    @property
    def median_period_ns(self) -> float | None:
        """Median interval between consecutive (final, distinct) message times, ns (±0.05 %)."""
        total = int(self._hist.sum())
        if total == 0:
            return None
        k = int(np.searchsorted(np.cumsum(self._hist), (total + 1) / 2))
        return float(np.exp(k * LOG_BIN))

    def _count_intervals(self, t: I64) -> None:
        tt = t if self._last_final is None else np.concatenate([[self._last_final], t])
        dt = np.diff(tt)
        dt = dt[dt > 0]
        self._last_final = int(t[-1])
        if dt.size:
            bins = np.rint(np.log(dt.astype(np.float64)) / LOG_BIN).astype(np.int64)
            counts = np.bincount(bins)
            if counts.size > self._hist.size:
                self._hist = np.concatenate([self._hist, np.zeros(counts.size - self._hist.size, dtype=np.int64)])
            self._hist[: counts.size] += counts

    # ------------------------------------------------------------ finalising

    def _finalise(self, until: int) -> None:
        k = int(np.searchsorted(self._t, until, side="right"))
        if k == 0:
            return
        t, v, c = self._t[:k], self._v[:k], self._c[:k]
        self._t, self._v, self._c = self._t[k:], self._v[k:], self._c[k:]
        c = self._drop_duplicates(t, c)
        self._count_intervals(t)
        self._emit(t, v, c)
        self._final_until = until

    def _drop_duplicates(self, t: I64, c: B) -> B:
        """Per column keep the first entry at each time; count rows left with nothing."""
        keep = c.copy()
        for j in range(self.n):  # n columns (7), not samples
            rows = np.flatnonzero(c[:, j])
            tj = t[rows]
            prev = np.concatenate([[self._carry_t[j]], tj[:-1]])
            keep[rows[tj <= prev], j] = False
        self.counts.duplicates += int((c.any(axis=1) & ~keep.any(axis=1)).sum())
        return keep

    def _emit(self, t: I64, v: F64, c: B) -> None:
        ref = int(t[0])
        xs, ys, ends = [], [], []
        for j in range(self.n):
            rows = np.flatnonzero(c[:, j])
            has_carry = self._carry_t[j] > np.iinfo(np.int64).min
            tj = np.concatenate([[self._carry_t[j]], t[rows]]) if has_carry else t[rows]
            vj = np.concatenate([[self._carry_v[j]], v[rows, j]]) if has_carry else v[rows, j]
            xs.append(tj)
            ys.append(vj)
            ends.append(tj[-1] if tj.size else None)
            if rows.size:
                self._carry_t[j], self._carry_v[j] = t[rows[-1]], v[rows[-1], j]
        if any(e is None for e in ends):
            return  # some column has no sample yet: wait (its carry stays unset)
        gaps = self._note_gaps(xs)
        starts = max(int(x[0]) for x in xs)
        first = -(-starts // self.period_ns) if self._next_index is None else self._next_index
        last = min(int(e) for e in ends if e is not None) // self.period_ns
        if last < first:
            return
        grid = np.arange(first, last + 1, dtype=np.int64)
        if gaps:  # no grid point inside a gap: nothing is interpolated across it
            grid = grid[~invented(grid, self.period_ns, gaps)]
        gt = (grid * self.period_ns - ref).astype(np.float64)
        out = np.empty((grid.size, self.n))
        for j in range(self.n):
            xj = (xs[j] - ref).astype(np.float64)
            out[:, j] = np.interp(gt, xj, ys[j])
        self._out.append(grid, out)
        self._next_index = last + 1

    def _note_gaps(self, xs: list[I64]) -> list[tuple[int, int]]:
        """Record the largest interval and every interval longer than ``gap_ns``; this block's gaps."""
        found: list[tuple[int, int]] = []
        for x in xs:
            if x.size < 2:
                continue
            dx = np.diff(x)
            self.counts.max_gap_s = max(self.counts.max_gap_s, float(dx.max()) / 1e9)
            if self.gap_ns is not None:
                found.extend((int(x[i]), int(x[i + 1])) for i in np.flatnonzero(dx > self.gap_ns).tolist())
        found = merge_intervals(found)
        self._gaps.extend(found)
        return found


class _Growing:
    """Output arrays grown in place (``ndarray.resize`` → realloc, which large allocations
    do by remapping pages): no concatenation at the end, so no second copy of the output."""

    def __init__(self, n: int) -> None:
        self.index = np.empty(0, dtype=np.int64)
        self.values = np.empty((0, n))
        self.size = 0

    def append(self, index: I64, values: F64) -> None:
        end = self.size + index.size
        if end > self.index.shape[0]:
            cap = max(end, self.index.shape[0] + max(self.index.shape[0] // 8, 65_536))  # overshoot <= 1/8
            self.index.resize(cap, refcheck=False)
            self.values.resize((cap, self.values.shape[1]), refcheck=False)
        self.index[self.size : end] = index
        self.values[self.size : end] = values
        self.size = end

    def result(self) -> Resampled:
        self.index.resize(self.size, refcheck=False)
        self.values.resize((self.size, self.values.shape[1]), refcheck=False)
        return Resampled(self.index, self.values)
