"""What the client pays per Dask task, by how it waits: lwcpl's run_tasks (one client.map, results
through done callbacks, for progress and item-order errors), distributed.as_completed, and a bare
client.map + gather.

    python benchmarks/bench_dask_loop.py [--tasks 500]

No-op tasks on a 2-worker LocalCluster; wall ms and client CPU ms per task.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _noop(x: int) -> int:
    return x


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", type=int, default=500)
    n = ap.parse_args().tasks
    from distributed import as_completed

    from lwcpl_cli.distributed import dask_runner, run_tasks

    with dask_runner("local:2") as runner:
        client = runner.client
        run_tasks(_noop, range(20), runner)  # warm the workers

        def with_as_completed() -> None:
            with client.as_current():
                for f in as_completed(client.map(_noop, range(n), pure=False)):
                    f.result()

        ways = {"run_tasks (map, done callbacks)": lambda: run_tasks(_noop, range(n), runner),
                "distributed.as_completed": with_as_completed,
                "client.map + gather": lambda: client.gather(client.map(_noop, range(n), pure=False))}
        print(f"| {n} no-op tasks, local:2 | wall ms a task | client CPU ms a task |\n|---|---|---|")
        for name, fn in ways.items():
            t, c = time.perf_counter(), time.process_time()
            fn()
            print(f"| {name} | {1e3 * (time.perf_counter() - t) / n:.2f} | {1e3 * (time.process_time() - c) / n:.2f} |")


if __name__ == "__main__":
    main()
