"""`--dask`: the same artifacts as a serial run, failures isolated, a killed worker survived.

One LocalCluster of 2 worker processes serves the module (the commands connect to its
address); one test starts its own with ``--dask local:2``. Processes, not threads: a
worker must be killable without killing pytest, and each worker has its own BLAS, as a
remote worker has.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import sys
import time
from functools import partial
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from lwcpl_cli.cli.app import app

distributed = pytest.importorskip("distributed")

from lwcpl_cli.bench.runner import run_benchmark  # noqa: E402
from lwcpl_cli.bench.trials import TrialSettings  # noqa: E402
from lwcpl_cli.distributed import (  # noqa: E402
    ALLOWED_FAILURES,
    MAX_BATCH,
    RETRIES,
    TASKS_PER_WORKER,
    Counts,
    DaskRunner,
    TaskError,
    batch_sizes,
    local_cluster,
    run_tasks,
)
from lwcpl_cli.errors import UsageError  # noqa: E402

SAMPLE = Path(__file__).resolve().parents[1] / "sample_logs"
LOGS = sorted(SAMPLE.glob("*.mcap"))
cli = CliRunner()


@pytest.fixture(scope="module")
def cluster():
    with local_cluster(2) as c:
        yield c


@pytest.fixture(scope="module")
def address(cluster) -> str:
    return cluster.scheduler_address


@pytest.fixture(scope="module")
def serial(tmp_path_factory) -> Path:
    """Serial ingest and estimate of sample_logs (the reference)."""
    d = tmp_path_factory.mktemp("serial")
    run(["ingest", *map(str, LOGS), "-o", str(d / "dataset.h5"), "-q"])
    run(["estimate-constraints", str(d / "dataset.h5"), "-o", str(d / "constraints.h5"), "-q"])
    return d


def run(args: list[str], code: int = 0):
    res = cli.invoke(app, args)
    assert res.exit_code == code, res.output
    return res


def same_bytes(a: Path, b: Path) -> bool:
    return a.read_bytes() == b.read_bytes()  # provenance holds sys.argv: pytest's, the same for both runs


def test_ingest_local_2_and_estimate_on_a_scheduler_write_the_serial_files(serial, address, tmp_path):
    run(["ingest", *map(str, LOGS), "-o", str(tmp_path / "dataset.h5"), "-q", "--dask", "local:2"])
    assert same_bytes(tmp_path / "dataset.h5", serial / "dataset.h5")
    run(["estimate-constraints", str(serial / "dataset.h5"), "-o", str(tmp_path / "constraints.h5"), "-q", "--dask", address])
    assert same_bytes(tmp_path / "constraints.h5", serial / "constraints.h5")


def test_pipeline_on_dask_writes_the_serial_artifacts(address, tmp_path):
    # the same --out both times: the artifacts' provenance names the files of the run's folder
    args = ["pipeline", *map(str, LOGS[:6]), "--no-simulate", "--no-gif", "-q", "--out", str(tmp_path / "run")]
    names = ("dataset.h5", "constraints.h5", "policy.h5", "report.json")
    run(args)
    serial = {n: (tmp_path / "run" / n).read_bytes() for n in names}
    run([*args, "--force", "--dask", address])
    for n in names:
        assert (tmp_path / "run" / n).read_bytes() == serial[n], n


SMALL = TrialSettings(ncs=(8,), max_models=30)


def test_two_trial_benchmark_on_dask_equals_jobs(cluster):
    reference = run_benchmark(2, jobs=1, settings=SMALL, parts=("table1",))
    with distributed.Client(cluster, set_as_default=False) as client:
        on_dask = run_benchmark(2, settings=SMALL, parts=("table1",), runner=DaskRunner(client))
    assert on_dask.raw["table1"] == reference.raw["table1"] and on_dask.table1 == reference.table1
    assert on_dask.jobs == 2  # the workers' threads


def test_a_failing_log_is_reported_and_the_others_ingested(address, tmp_path):
    bad = tmp_path / "broken.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n" + b"not a log" * 100)
    logs = [str(LOGS[0]), str(bad), str(LOGS[1])]
    serial = run(["ingest", *logs, "-o", str(tmp_path / "s.h5"), "--keep-going", "--json"], code=3)
    dask = run(["ingest", *logs, "-o", str(tmp_path / "d.h5"), "--keep-going", "--json", "--dask", address], code=3)
    out = json.loads(dask.stdout)
    assert [d["name"] for d in out["demos"]] == ["wipe_01", "wipe_02"]
    assert [f["source"] for f in out["failed"]] == [str(bad)]
    assert out | {"output": None} == json.loads(serial.stdout) | {"output": None}
    assert same_bytes(tmp_path / "d.h5", tmp_path / "s.h5")


def test_a_failing_estimate_is_reported_and_the_others_estimated(serial, address, tmp_path):
    from lwcpl_cli.artifacts.dataset import read_dataset, write_dataset

    ds = read_dataset(serial / "dataset.h5")
    ds.demos[4].u[:] = 0.0  # all-zero actions: no estimate (exit 6)
    write_dataset(tmp_path / "dataset.h5", ds, provenance={"command": "test", "inputs": "[]", "seed": -1, "lwcpl_version": "test"})
    args = ["estimate-constraints", str(tmp_path / "dataset.h5"), "--keep-going", "--json", "-o"]
    on_serial = run([*args, str(tmp_path / "s.h5")], code=3)
    on_dask = run([*args, str(tmp_path / "d.h5"), "--dask", address], code=3)
    assert on_dask.stderr == on_serial.stderr and ds.demos[4].name in on_dask.stderr
    assert len(json.loads(on_dask.stdout)["demos"]) == len(ds.demos) - 1
    assert same_bytes(tmp_path / "d.h5", tmp_path / "s.h5")


def test_without_keep_going_the_first_failing_log_stops_the_run_as_serial(address, tmp_path):
    bad = tmp_path / "broken.mcap"
    bad.write_bytes(b"not a log at all")
    logs = [str(LOGS[0]), str(bad), str(LOGS[1])]
    serial = run(["ingest", *logs, "-o", str(tmp_path / "s.h5")], code=2)
    dask = run(["ingest", *logs, "-o", str(tmp_path / "d.h5"), "--dask", address], code=2)
    assert dask.stderr == serial.stderr and dask.stderr.count("\n") == 1 and str(bad) in dask.stderr
    assert not (tmp_path / "d.h5").exists()


def test_a_path_the_workers_cannot_see_is_one_clear_line(address, tmp_path):
    res = run(["ingest", str(tmp_path / "elsewhere.mcap"), "-o", str(tmp_path / "d.h5"), "--dask", address], code=2)
    assert res.stderr.count("\n") == 1 and res.stderr.startswith("lwcpl: error: no such log")
    assert "on Dask worker tcp://" in res.stderr and "same path" in res.stderr


def test_usage_errors(address, tmp_path, monkeypatch):
    monkeypatch.setattr("lwcpl_cli.distributed.CONNECT_TIMEOUT_S", 1)
    out = str(tmp_path / "d.h5")
    for spec, msg in (("local:0", "expected local, local:N"), ("tcp://127.0.0.1:1", "cannot reach a Dask scheduler")):
        res = run(["ingest", str(LOGS[0]), "-o", out, "--dask", spec], code=2)
        assert res.stderr.count("\n") == 1 and msg in res.stderr
    res = run(["benchmark", "--trials", "1", "--jobs", "2", "--dask", address], code=2)
    assert "--jobs and --dask exclude each other" in res.stderr


def test_without_dask_installed_the_flag_says_how_to_get_it(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    res = run(["ingest", str(LOGS[0]), "-o", str(tmp_path / "d.h5"), "--dask", "local:2"], code=2)
    assert res.stderr == "lwcpl: error: --dask needs dask.distributed, which is not installed: pip install 'lwcpl[dask]'\n"
    assert not (tmp_path / "d.h5").exists()


def _square_but_3(x: int) -> int:
    if x == 3:
        raise UsageError("3 is bad input")
    return x * x


def test_progress_counts_done_failed_and_running(cluster):
    seen: list[tuple[str, Counts]] = []
    with distributed.Client(cluster, set_as_default=False) as client:
        runner = DaskRunner(client, progress=lambda label, c: seen.append((label, Counts(**vars(c)))))
        got = run_tasks(_square_but_3, range(8), runner, label="squares")
    assert got[:3] == [0, 1, 4] and isinstance(got[3], TaskError) and got[3].error.message == "3 is bad input"
    assert {label for label, _ in seen} == {"squares"}
    assert seen[-1][1] == Counts(total=8, done=7, failed=1, running=0)
    finished = [c.done + c.failed for _, c in seen]
    assert finished == sorted(finished) and all(0 <= c.running <= 2 for _, c in seen)


def _late_1_fast_3(x: int) -> int:
    if x == 1:
        time.sleep(1.0)
        raise UsageError("item 1")
    if x == 3:
        raise UsageError("item 3")
    return x


@pytest.mark.parametrize("where", ["serial", "dask"])
def test_the_first_failing_item_is_raised_whichever_fails_first(where, cluster):
    """Item 3 fails at once, item 1 a second later: a serial run raises item 1's error, so every runner does."""
    with contextlib.ExitStack() as stack:
        runner = None if where == "serial" else DaskRunner(stack.enter_context(distributed.Client(cluster, set_as_default=False)))
        with pytest.raises(UsageError, match="item 1"):
            run_tasks(_late_1_fast_3, range(6), runner, stop_on_error=True)


def _flaky(marker: str, x: int) -> int:
    """Item 2 raises an OSError (not an lwcpl error) on its first RETRIES runs, then succeeds."""
    runs = Path(f"{marker}.{x}")
    n = len(runs.read_text()) if runs.exists() else 0
    if x == 2 and n < RETRIES:
        runs.write_text("x" * (n + 1))
        raise OSError("stale NFS handle")
    return x


def test_a_task_that_raises_something_else_is_retried(cluster, tmp_path):
    with distributed.Client(cluster, set_as_default=False) as client:
        assert run_tasks(partial(_flaky, str(tmp_path / "runs")), range(4), DaskRunner(client)) == [0, 1, 2, 3]
    assert (tmp_path / "runs.2").read_text() == "x" * RETRIES


def _die_once(marker: str, x: int) -> int:
    """Kill this worker process the first time item 1 runs (SIGKILL: no cleanup, as an OOM kill)."""
    if x == 1 and not os.path.exists(marker):
        Path(marker).touch()
        os.kill(os.getpid(), signal.SIGKILL)
    return 10 * x


@pytest.mark.parametrize("batch", [False, True])
def test_a_killed_worker_is_retried_and_the_run_completes(cluster, tmp_path, batch):
    assert (RETRIES, ALLOWED_FAILURES) == (2, 3)
    n = 40 if batch else 6  # batched: item 1 is in a task of MAX_BATCH items, which is rerun whole
    with distributed.Client(cluster, set_as_default=False) as client:
        got = run_tasks(partial(_die_once, str(tmp_path / "killed")), range(n), DaskRunner(client), batch=batch)
        assert (tmp_path / "killed").exists()  # a worker did die
        assert got == [10 * x for x in range(n)]
        client.wait_for_workers(2, timeout=60)  # the nanny restarts it


def _item_3_kills(x: int) -> int:
    if x == 3:
        os.kill(os.getpid(), signal.SIGKILL)
    return 10 * x


@pytest.mark.filterwarnings("ignore:Port 8787 is already in use")  # the module's cluster has it
def test_an_item_that_always_kills_its_worker_fails_alone_not_its_batch(monkeypatch):
    from lwcpl_cli.distributed import WorkerLost

    import dask

    monkeypatch.setattr("lwcpl_cli.distributed.ALLOWED_FAILURES", 0)  # the cluster's allowed-failures: one death is lost
    # one task at a time on a worker: the poisoned batch dies alone (a task queued behind it on
    # its worker would be counted as lost with it: the scheduler cannot tell which one killed it)
    with dask.config.set({"distributed.scheduler.worker-saturation": 1.0}), local_cluster(2) as c, \
            distributed.Client(c, set_as_default=False) as client:
        assert batch_sizes(40, 2)[0] == MAX_BATCH  # items 0-3 share a task
        got = run_tasks(_item_3_kills, range(40), DaskRunner(client), batch=True)
    assert isinstance(got[3], TaskError) and isinstance(got[3].error, WorkerLost)
    assert "task 3: its worker died 1 times" in got[3].error.message
    assert got[:3] + got[4:] == [10 * x for x in range(40) if x != 3], got


def test_batches_shrink_to_one_item_so_that_no_worker_idles_at_the_end():
    assert batch_sizes(0, 2) == [] and batch_sizes(5, 2) == [1] * 5
    for n, workers in ((200, 2), (37, 3), (1000, 16), (9, 1)):
        sizes = batch_sizes(n, workers)
        assert sum(sizes) == n and all(1 <= s <= MAX_BATCH for s in sizes) and sizes == sorted(sizes, reverse=True)
        # what is left before each batch is at least workers * TASKS_PER_WORKER batches of its size
        left = n - np.cumsum([0, *sizes[:-1]])
        assert all(s == 1 or lf >= s * workers * TASKS_PER_WORKER for s, lf in zip(sizes, left, strict=True))
        assert sizes[-workers * TASKS_PER_WORKER:] == [1] * min(n, workers * TASKS_PER_WORKER)
    # 200 logs on local:2: 4 a task while 32 or more are left (172 in 43 tasks), then 28 // 8 = 3
    # twice, 22 // 8 = 2 four times, and the last 14 one by one
    assert batch_sizes(200, 2) == [4] * 43 + [3] * 2 + [2] * 4 + [1] * 14


def _key_of(x: int) -> tuple[int, str]:
    from distributed import get_worker

    if x == 5:
        raise UsageError("5 is bad input")
    return x * x, get_worker().get_current_task()


def test_a_batched_run_gives_each_item_its_own_outcome_in_fewer_tasks(cluster):
    seen: list[Counts] = []
    with distributed.Client(cluster, set_as_default=False) as client:
        runner = DaskRunner(client, progress=lambda label, c: seen.append(Counts(**vars(c))))
        got = run_tasks(_key_of, range(60), runner, batch=True)
        assert run_tasks(_key_of, range(60), DaskRunner(client), batch=True, stop_on_error=False)[5].error.message == "5 is bad input"
        with pytest.raises(UsageError, match="5 is bad input"):
            run_tasks(_key_of, range(60), DaskRunner(client), batch=True, stop_on_error=True)
    assert isinstance(got[5], TaskError) and got[5].error.message == "5 is bad input"
    assert [v for v, _ in got[:5] + got[6:]] == [x * x for x in range(60) if x != 5]
    keys = [k for _, k in got[:5] + got[6:]]
    assert len(set(keys)) == len(batch_sizes(60, 2)) < 60  # one task per batch
    assert keys[:3] == [keys[0]] * 3 and keys[-1] != keys[-2]  # 4 items a task at first, 1 at the end
    assert seen[-1] == Counts(total=60, done=59, failed=1, running=0)
    assert [c.done + c.failed for c in seen] == sorted(c.done + c.failed for c in seen)




def test_local_workers_keep_glibcs_own_malloc_trimming():
    # Dask's pre-spawn MALLOC_TRIM_THRESHOLD_=65536 made numpy's large temporaries mmap'd and
    # unmapped each time: the benchmark's trials ran 7-10 % slower on the workers than in --jobs.
    # A fresh process: a nanny copies its pre-spawn variables into the client's own os.environ
    import subprocess
    import sys

    probe = ("import os\n"
             "from distributed import Client\n"
             "from lwcpl_cli.distributed import local_cluster\n"
             "if __name__ == '__main__':\n"
             "    with local_cluster(1) as c, Client(c, set_as_default=False) as client:\n"
             "        print(list(client.run(lambda: os.environ.get('MALLOC_TRIM_THRESHOLD_')).values()))\n")
    env = {k: v for k, v in os.environ.items() if k != "MALLOC_TRIM_THRESHOLD_"}
    run = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env, timeout=120)
    assert run.returncode == 0, run.stderr
    assert run.stdout.split() == ["[None]"]


def _artifact_bytes(ds, cs, folder: Path) -> tuple[bytes, bytes]:
    from lwcpl_cli.artifacts.constraints import write_constraints
    from lwcpl_cli.artifacts.dataset import write_dataset

    prov = {"command": "test", "inputs": "[]", "seed": -1, "lwcpl_version": "test"}
    folder.mkdir()
    write_dataset(folder / "dataset.h5", ds, provenance=prov)
    write_constraints(folder / "constraints.h5", cs, provenance=prov)
    return (folder / "dataset.h5").read_bytes(), (folder / "constraints.h5").read_bytes()


def test_one_task_per_log_ingests_and_estimates_as_the_two_steps(cluster, tmp_path, monkeypatch):
    from lwcpl_cli.ingest.log_ingest import IngestOptions
    from lwcpl_cli.robots import load_robot
    from lwcpl_cli.workflow.steps import ingest_and_estimate

    robot = load_robot("iiwa")
    bad = tmp_path / "broken.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n" + b"not a log" * 100)
    logs = [LOGS[0], bad, *LOGS[1:4]]
    opts = IngestOptions(keep_going=True)
    ds, report, cs = ingest_and_estimate(logs, robot, opts)  # serial: ingest_logs, then estimate_dataset
    # batches of 2 logs, the broken one with LOGS[0]: 5 // (2 workers * 1) = 2, then 3 // 2 = 1
    monkeypatch.setattr("lwcpl_cli.distributed.TASKS_PER_WORKER", 1)
    with distributed.Client(cluster, set_as_default=False) as client:
        ds2, report2, cs2 = ingest_and_estimate(logs, robot, opts, runner=DaskRunner(client))
        with pytest.raises(Exception, match="broken.mcap") as on_dask:
            ingest_and_estimate(logs, robot, IngestOptions(), runner=DaskRunner(client))
    with pytest.raises(Exception, match="broken.mcap") as on_serial:
        ingest_and_estimate(logs, robot, IngestOptions())
    assert str(on_dask.value) == str(on_serial.value) and type(on_dask.value) is type(on_serial.value)
    assert [f.source for f in report2.failures] == [f.source for f in report.failures] == [str(bad)]
    assert [d.as_dict() for d in report2.demos] == [d.as_dict() for d in report.demos]
    serial = _artifact_bytes(ds, cs, tmp_path / "serial")
    assert _artifact_bytes(ds2, cs2, tmp_path / "dask") == serial
    assert all(d.states is not None for d in cs2.demos)  # carried back for a fit
    with distributed.Client(cluster, set_as_default=False) as client:
        ds3, _, cs3 = ingest_and_estimate(logs, robot, opts, runner=DaskRunner(client), keep_states=False)
    assert all(d.states is None for d in cs3.demos)  # left on the workers: the artifacts do not hold them
    assert _artifact_bytes(ds3, cs3, tmp_path / "dask-no-states") == serial


def test_collected_estimates_raise_the_first_failure_or_record_each():
    from lwcpl_cli.demos import Dataset
    from lwcpl_cli.errors import EstimationError
    from lwcpl_cli.workflow.steps import collect_estimates

    class D:
        def __init__(self, name):
            self.name = name

    ds = Dataset(demos=[D("a"), D("b"), D("c")], robot={}, attrs={})  # type: ignore[list-item]
    outcomes = ["est a", TaskError(EstimationError("b failed")), TaskError(EstimationError("c failed"))]
    with pytest.raises(EstimationError, match="b failed"):
        collect_estimates(ds, outcomes, None, phi_b="flat", method="svd", model="auto")
    failures: list = []
    cs = collect_estimates(ds, outcomes, failures, phi_b="flat", method="svd", model="auto")
    assert cs.demos == ["est a"] and [(f.source, f.error) for f in failures] == [("b", "b failed"), ("c", "c failed")]
