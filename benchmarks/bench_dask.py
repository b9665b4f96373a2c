"""`--dask local:2` beside `--jobs 2` and serial, side by side in one run, and the per-task overhead.

    python benchmarks/bench_dask.py                         # the full size (idle machine: ≈30 min, Table I twice)
    python benchmarks/bench_dask.py --trials 10 --logs 20   # a quick check (10 min on the busy machine)

Figures (wall clock, ``time.perf_counter``; each run in this process, one after the other;
``--repeat`` keeps the best of that many):

1. **Table I**: ``run_benchmark(trials, parts=("table1",))`` with ``--jobs 2`` (the spawned
   ProcessPoolExecutor) and on a 2-worker ``LocalCluster``, cluster start included (as
   ``lwcpl benchmark --dask local:2`` pays it). Target: Dask ≤ 1.1 × ``--jobs 2``.
2. **Fleet**: ingest + estimate of ``--logs`` generated logs (``lwcpl synth``'s human
   generator, contact shortened so that a log is ≈10 s: 1.6–2.4 s approach, 6–6.5 s of
   wiping, 1.4–2 s retreat, 100 Hz), serial in this process against the 2-worker cluster.
   Throughput in logs/s with the cluster already running (a fleet keeps one), and the
   cluster's start. Target: ≥ 1.7 × serial. The client writes dataset.h5 and constraints.h5,
   as ``ingest`` + ``estimate-constraints`` do, so the estimates' tool states (never written)
   stay on the workers (``keep_states=False``); a second Dask run carries them back, as
   ``pipeline --dask`` does for its fit.
3. **Overhead**: ``run_tasks`` of ``--noop`` no-op tasks on the cluster: ms per task at full
   pipeline (what the client and scheduler add to every log), and the round trip of a single
   task. Plus what the client alone does per log: receiving the results (their pickled size)
   and writing dataset.h5 and constraints.h5.

Every pair of runs is checked for identical results (raw benchmark rows; the artifacts'
bytes), and the table ends with logs per hour on paper for 10, 100 and 1000 workers:
min(W / (c + o), 1 / (w + o)) with c the per-log cost on one worker, o the per-task overhead shared
by the logs of a batch (o / MAX_BATCH a log) and w the client's per-log cost (receive + write, serial
by design: one artifact).
"""

from __future__ import annotations

import argparse
import os
import pickle
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

PROV = {"lwcpl_version": "bench", "command": "bench_dask", "inputs": "[]", "seed": -1}


def best(repeat: int, fn: Any) -> tuple[float, Any]:
    """(best wall seconds, the last result) of ``repeat`` calls of ``fn()``."""
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def table1(trials: int, repeat: int) -> dict[str, Any]:
    from lwcpl_cli.bench.runner import run_benchmark
    from lwcpl_cli.distributed import dask_runner

    def on_dask() -> Any:
        with dask_runner("local:2") as runner:
            return run_benchmark(trials, parts=("table1",), runner=runner)

    t_jobs, jobs = best(repeat, lambda: run_benchmark(trials, jobs=2, parts=("table1",)))
    t_dask, dask = best(repeat, on_dask)
    return {"trials": trials, "jobs_s": t_jobs, "dask_s": t_dask, "ratio": t_dask / t_jobs,
            "identical": dask.raw["table1"] == jobs.raw["table1"]}


def make_logs(folder: Path, n: int) -> list[Path]:
    """``n`` logs of ≈10 s (kept in ``folder`` for the next run)."""
    from lwcpl_cli.robots import load_robot
    from lwcpl_cli.synth.generate import synth_human
    from lwcpl_cli.synth.human import HumanConfig

    logs = sorted(folder.glob("wipe_*.mcap"))
    if len(logs) != n:
        shutil.rmtree(folder, ignore_errors=True)
        t0 = time.perf_counter()
        synth_human(folder, load_robot("iiwa"), HumanConfig(orientations=n, contact_s=(6.0, 6.5)), seed=14)
        print(f"generated {n} logs in {time.perf_counter() - t0:.0f} s → {folder}", file=sys.stderr)
        logs = sorted(folder.glob("wipe_*.mcap"))
    return logs


def ingest_estimate(logs: list[Path], runner: Any, keep_states: bool = False) -> tuple[Any, Any, int]:
    """(dataset, constraints, logs refused) as `lwcpl ingest --keep-going` and `estimate-constraints` make them."""
    from lwcpl_cli.ingest.log_ingest import IngestOptions
    from lwcpl_cli.robots import load_robot
    from lwcpl_cli.workflow.steps import ingest_and_estimate

    robot = load_robot("iiwa")
    # --keep-going, as a nightly fleet run would: a generated log may be too short a wipe (reported).
    # As `lwcpl pipeline --dask` runs them: serial, ingest_logs then estimate_dataset; on Dask one
    # task per log that reads it and estimates its demonstrations there (a few logs a task)
    ds, report, cs = ingest_and_estimate(logs, robot, IngestOptions(keep_going=True), runner=runner, keep_states=keep_states)
    return ds, cs, len(report.failures)


def write_both(ds: Any, cs: Any, folder: Path) -> float:
    """Seconds to write dataset.h5 and constraints.h5 (the client's serial part)."""
    from lwcpl_cli.artifacts.constraints import write_constraints
    from lwcpl_cli.artifacts.dataset import write_dataset

    folder.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    write_dataset(folder / "dataset.h5", ds, force=True, provenance=PROV)
    write_constraints(folder / "constraints.h5", cs, force=True, provenance=PROV)
    return time.perf_counter() - t0


def same_files(a: Path, b: Path) -> bool:
    return all((a / n).read_bytes() == (b / n).read_bytes() for n in ("dataset.h5", "constraints.h5"))


def _noop(x: int) -> int:
    return x


def worker_cpu(runner: Any) -> float:
    """CPU seconds the cluster's worker processes have used so far (tasks and their own upkeep)."""
    return float(sum(runner.client.run(time.process_time).values()))


def fleet(logs: list[Path], noop: int, repeat: int, tmp: Path) -> dict[str, Any]:
    from lwcpl_cli.distributed import dask_runner, run_tasks

    n = len(logs)
    c0 = time.process_time()
    t_serial, (ds, cs, failed) = best(repeat, lambda: ingest_estimate(logs, None))
    cpu_serial = (time.process_time() - c0) / repeat
    write_s = write_both(ds, cs, tmp / "serial")
    t0 = time.perf_counter()
    with dask_runner("local:2") as runner:
        start_s = time.perf_counter() - t0
        # fresh workers import lwcpl, numpy, scipy and pinocchio on their first task: paid once per worker
        warm_s, _ = best(1, lambda: ingest_estimate(logs[:2], runner))
        cpu = worker_cpu(runner), time.process_time()
        t_dask, (ds2, cs2, _) = best(repeat, lambda: ingest_estimate(logs, runner))
        cpu_workers, cpu_client = (worker_cpu(runner) - cpu[0]) / repeat, (time.process_time() - cpu[1]) / repeat
        write_both(ds2, cs2, tmp / "dask")
        cpu = worker_cpu(runner), time.process_time()
        t_carry, _ = best(repeat, lambda: ingest_estimate(logs, runner, keep_states=True))
        carry_workers, carry_client = (worker_cpu(runner) - cpu[0]) / repeat, (time.process_time() - cpu[1]) / repeat
        run_tasks(_noop, range(20), runner)  # warm
        t_noop, _ = best(repeat, lambda: run_tasks(_noop, range(noop), runner))
        t_one, _ = best(max(5, repeat), lambda: run_tasks(_noop, [0], runner))
    # what comes back from the workers: a log's demonstration and its estimate, in one message (q, u, t once)
    estimates = {c.name: c for c in cs.demos}
    blobs = [pickle.dumps((d, estimates.get(d.name))) for d in ds.demos]
    t0 = time.perf_counter()
    for b in blobs:
        pickle.loads(b)
    unpickle_s = time.perf_counter() - t0
    return {"logs": n, "failed": failed, "serial_s": t_serial, "dask_s": t_dask, "start_s": start_s,
            "speedup": t_serial / t_dask, "identical": same_files(tmp / "serial", tmp / "dask"),
            "per_log_s": t_serial / n, "overhead_ms": 1e3 * t_noop / noop, "round_trip_ms": 1e3 * t_one,
            "write_ms": 1e3 * write_s / n, "result_kb": sum(map(len, blobs)) / n / 1e3, "unpickle_ms": 1e3 * unpickle_s / n,
            "warm_s": warm_s, "cpu_serial_ms": 1e3 * cpu_serial / n, "cpu_workers_ms": 1e3 * cpu_workers / n,
            "cpu_client_ms": 1e3 * cpu_client / n, "carry_speedup": t_serial / t_carry,
            "carry_workers_ms": 1e3 * carry_workers / n, "carry_client_ms": 1e3 * carry_client / n}


def paper(f: dict[str, Any]) -> list[tuple[int, float, str]]:
    """(workers, logs per hour, what limits it) for 10, 100 and 1000 workers."""
    # one task per MAX_BATCH logs (ingest_and_estimate, batched: a fleet of many logs runs nearly all
    # its tasks full), so a log pays o / MAX_BATCH; the client unpickles its results and writes the artifacts
    from lwcpl_cli.distributed import MAX_BATCH

    c, o, w = f["per_log_s"], f["overhead_ms"] / 1e3 / MAX_BATCH, (f["write_ms"] + f["unpickle_ms"]) / 1e3
    rows = []
    for workers in (10, 100, 1000):
        compute = workers * 3600 / (c + o)
        client = 3600 / (w + o)  # the client receives every result and writes one artifact, one log at a time
        rows.append((workers, min(compute, client), "workers" if compute < client else "client (one artifact)"))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--logs", type=int, default=200)
    ap.add_argument("--noop", type=int, default=500, help="no-op tasks for the per-task overhead")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--parts", default="table1,fleet", help="table1, fleet or both")
    ap.add_argument("--logs-dir", type=Path, default=Path(tempfile.gettempdir()) / "lwcpl-bench-dask-logs")
    args = ap.parse_args()
    load0 = os.getloadavg()[0]
    t = table1(args.trials, args.repeat) if "table1" in args.parts else None
    print(f"table1: {t}", file=sys.stderr)
    f = None
    if "fleet" in args.parts:
        with tempfile.TemporaryDirectory() as tmp:
            f = fleet(make_logs(args.logs_dir / str(args.logs), args.logs), args.noop, args.repeat, Path(tmp))
    load1 = os.getloadavg()[0]
    print(f"\nbench_dask: {os.cpu_count()} cores, load average {load0:.1f} at the start, {load1:.1f} at the end\n")
    print("| measurement | serial / --jobs 2 | --dask local:2 | ratio | target | identical |")
    print("|---|---|---|---|---|---|")
    if t:
        print(f"| Table I, {t['trials']} trials (wall, cluster start included) | {t['jobs_s']:.1f} s (--jobs 2) | "
              f"{t['dask_s']:.1f} s | {t['ratio']:.2f} × | ≤ 1.1 × | {t['identical']} |")
    if f is None:
        return
    print(f"| ingest + estimate, {f['logs']} logs of 10 s (cluster running) | {f['logs'] / f['serial_s']:.2f} logs/s (serial) | "
          f"{f['logs'] / f['dask_s']:.2f} logs/s | {f['speedup']:.2f} × | ≥ 1.7 × | {f['identical']} |")
    print(f"| the same, tool states carried back (as pipeline --dask, for its fit) | | "
          f"{f['logs'] / f['dask_s'] / f['speedup'] * f['carry_speedup']:.2f} logs/s | {f['carry_speedup']:.2f} × | | |")
    print(f"\n- {f['failed']} of {f['logs']} generated logs refused by ingest (too few laps), reported and skipped in both runs")
    print(f"- LocalCluster start (2 worker processes): {f['start_s']:.1f} s")
    print(f"- per-log cost, serial (ingest + estimate): {1e3 * f['per_log_s']:.0f} ms")
    print(f"- per-task overhead at full pipeline ({args.noop} no-op tasks): {f['overhead_ms']:.2f} ms; "
          f"one task's round trip: {f['round_trip_ms']:.1f} ms")
    print(f"- client, per log: results {f['result_kb']:.0f} kB pickled, unpickled in {f['unpickle_ms']:.1f} ms; "
          f"writing dataset.h5 + constraints.h5 {f['write_ms']:.1f} ms")
    # the 2 cores are shared by the two workers and the client (with its scheduler)
    idle = f["cpu_serial_ms"] / max((f["cpu_workers_ms"] + f["cpu_client_ms"]) / 2, f["cpu_client_ms"])
    print(f"- CPU per log: serial {f['cpu_serial_ms']:.0f} ms; on Dask {f['cpu_workers_ms']:.0f} ms in the workers + "
          f"{f['cpu_client_ms']:.0f} ms in the client (so on 2 idle cores ≈ {idle:.2f} × serial throughput); "
          f"tool states carried: {f['carry_workers_ms']:.0f} + {f['carry_client_ms']:.0f} ms")
    print(f"- fresh workers' first tasks (imports), 2 logs: {f['warm_s']:.1f} s, not in the throughput above")
    print("\n| workers | logs per hour (on paper) | limited by |\n|---|---|---|")
    for workers, rate, limit in paper(f):
        print(f"| {workers} | {rate:,.0f} | {limit} |")


if __name__ == "__main__":
    main()
