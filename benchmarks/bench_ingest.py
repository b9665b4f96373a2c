"""Ingest throughput beside raw MCAP decode throughput, and peak memory on a large log.

    python benchmarks/bench_ingest.py                 # ~50 MB log, about a minute
    python benchmarks/bench_ingest.py --size-mb 1024  # the 1 GB figure

The log: /joint_states (iiwa, 7 joints, position + velocity) and /ft_sensor/wrench at
``--rate`` Hz each (default 1 kHz, like FRI), the tool circling on a plane in contact, zstd
chunks (``--compression``). It is written block by block (bounded memory) with the same
fixed-layout serialiser as ``write_log``.

Figures:
- raw decode: ``mcap`` reader + ``mcap-ros2-support`` decoder over every message (no
  numpy, nothing kept) — the ceiling for any ingest that decodes with mcap;
- ingest: ``lwcpl_cli.ingest.ingest_logs`` end to end (topic discovery, decode, clean,
  resample to 100 Hz, smooth, kinematics, crop, circle fit), in messages per second;
- peak memory: max RSS of a fresh process that runs the ingest and writes the dataset (with
  provenance hashes), as ``lwcpl ingest`` does (``resource``), next to its RSS after imports.
The machine is shared: figures are noisy; run twice and keep the better.

Measured here (2 shared cores, 2026-12-12), ``--size-mb 1024``: 1024.8 MB, 15.68 M messages;
raw decode 46,753 msgs/s; ingest 37,308 msgs/s (80 % of raw decode); peak RSS 440 MB
(167 MB of it imports: numpy, scipy, pinocchio, mcap, rosbags), 784,000 samples at 100 Hz.
Default 50 MB: ≈ 80 % of raw decode, ≈ 200 MB peak, under a minute.

CRC checks (on by default, ``lwcpl_cli.logs.mcap_source.VALIDATE_CRCS``): both raw decodes
(``validate_crcs`` on / off) and both ingests run interleaved, ``--repeat`` times, best kept,
by wall clock and by CPU seconds (steadier when the machine is shared). Measured 2026-12-16
with the machine busy (load 4–7 on 2 cores; wall-clock ratios swung 73–230 % between runs):
``--size-mb 25 --repeat 2``: CPU seconds raw decode 8.3 (CRCs validated) / 8.4 (not), ingest
7.5 with CRC checks / 7.2 without, i.e. ingest at 111 % of the CRC-validated raw decode; the
CRC work alone 0.09 s over 90 MB of decompressed chunks (0.6 %). Default 50 MB, ``--repeat 3``:
ingest 32,935 msgs/s with the checks, 93 % of the raw decode with CRCs validated (35,361).

Remeasured 2026-12-16 (five sessions on the 2 cores, load 5–10: wall-clock figures are noise),
``--size-mb 50 --repeat 3``, by CPU seconds, best of 3: raw decode 17.8 s (CRCs validated),
ingest 16.8 s, i.e. 106 %; repeat by repeat ("by CPU, run by run") 113, 106, 107 %. A second
run: 17.7 s against 15.3 s, 116 %.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))  # the synthetic IK demonstration


def _circle_q(rate_hz: float) -> np.ndarray:
    """One lap of in-contact joint angles at ``rate_hz`` (periodic, from the test IK demo)."""
    from test_logs_helpers import demo_log

    log = demo_log(rate=100.0, wrench=False)
    lap = log.position[100:500]  # 4 s = one lap, in contact
    t_src = np.arange(lap.shape[0] + 1) / 100.0
    closed = np.vstack([lap, lap[:1]])
    t = np.arange(int(4.0 * rate_hz)) / rate_hz
    return np.column_stack([np.interp(t, t_src, closed[:, j]) for j in range(7)])


def write_big_log(path: Path, size_mb: float, rate_hz: float, compression: str) -> int:
    """Write the benchmark log; returns the number of messages."""
    from mcap.writer import CompressionType, Writer

    from lwcpl_cli.logs import ros

    names = tuple(f"lbr_iiwa_joint_{i}" for i in range(1, 8))
    jt, wt = ros.joint_state_template(names, 2, True), ros.wrench_template("lwcpl_tool", 2)
    lap = _circle_q(rate_hz)
    vel = np.gradient(lap, 1.0 / rate_hz, axis=0)
    period = int(round(1e9 / rate_hz))
    t0, n_msgs, block = 1_700_000_000_000_000_000, 0, lap.shape[0]
    rng = np.random.default_rng(0)
    with open(path, "wb") as fh:
        w = Writer(fh, compression=CompressionType[compression.upper()])
        w.start(profile="ros2", library="lwcpl-bench")
        chans = []
        for topic, typ in (("/joint_states", ros.JOINT_STATE), ("/ft_sensor/wrench", ros.WRENCH_STAMPED)):
            sid = w.register_schema(typ, "ros2msg", ros.msgdef(typ, 2)[0].encode())
            chans.append(w.register_channel(topic, "cdr", sid))
        k = 0
        while fh.tell() < size_mb * 1e6:
            t = t0 + (k * block + np.arange(block, dtype=np.int64)) * period
            wrench = np.zeros((block, 6))
            wrench[:, 2] = 10.0 + rng.normal(scale=0.3, size=block)
            jrows = jt.fill(t, [lap + rng.normal(scale=1e-5, size=lap.shape), vel])
            wrows = wt.fill(t, [wrench])
            for i in range(block):
                ti = int(t[i])
                w.add_message(chans[0], ti, jrows[i].tobytes(), ti, sequence=n_msgs)
                w.add_message(chans[1], ti, wrows[i].tobytes(), ti, sequence=n_msgs)
                n_msgs += 2
            k += 1
        w.finish()
    return n_msgs


def raw_decode(path: Path, validate_crcs: bool = True) -> tuple[int, float]:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    t, c = time.perf_counter(), time.process_time()
    n = 0
    with open(path, "rb") as fh:
        for _ in make_reader(fh, validate_crcs=validate_crcs, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            n += 1
    cpu = time.process_time() - c
    RAW_CPU[validate_crcs] = min(RAW_CPU.get(validate_crcs, float("inf")), cpu)
    RAW_CPU_RUNS.setdefault(validate_crcs, []).append(cpu)
    return n, time.perf_counter() - t


RAW_CPU: dict[bool, float] = {}  # best CPU seconds of the raw decode, by validate_crcs
RAW_CPU_RUNS: dict[bool, list[float]] = {}  # every run's CPU seconds, in order (paired with the ingest runs)


def crc_seconds(path: Path) -> tuple[float, int]:
    """Seconds zlib.crc32 takes over the decompressed records of every chunk, and their bytes."""
    import zlib

    from mcap.data_stream import ReadDataStream
    from mcap.reader import make_reader
    from mcap.records import Chunk
    from mcap.stream_reader import get_chunk_data_stream

    with open(path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        datas = []
        total, nbytes = 0.0, 0
        for ci in summary.chunk_indexes if summary else []:
            fh.seek(ci.chunk_start_offset + 9)
            stream, _ = get_chunk_data_stream(Chunk.read(ReadDataStream(fh)))
            datas.append(stream.read(ci.uncompressed_size))
            nbytes += len(datas[-1])
            if len(datas) >= 64:
                t = time.perf_counter()
                for d in datas:
                    zlib.crc32(d)
                total += time.perf_counter() - t
                datas = []
        t = time.perf_counter()
        for d in datas:
            zlib.crc32(d)
        return total + time.perf_counter() - t, nbytes


def _child(path: str, crc: bool = True) -> None:
    """Run one ingest, as ``lwcpl ingest`` does (dataset written), in this fresh process."""
    from lwcpl_cli.artifacts.dataset import write_dataset
    from lwcpl_cli.artifacts.hdf5 import provenance
    from lwcpl_cli.ingest.log_ingest import IngestOptions, ingest_logs
    from lwcpl_cli.logs import mcap_source
    from lwcpl_cli.robots import load_robot

    mcap_source.VALIDATE_CRCS = crc

    robot = load_robot("iiwa")
    base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    t, c = time.perf_counter(), time.process_time()
    ds, report = ingest_logs([path], robot, IngestOptions())
    dt, cpu = time.perf_counter() - t, time.process_time() - c
    out = Path(path).with_suffix(".dataset.h5")
    write_dataset(out, ds, force=True, provenance=provenance(inputs=[path], command="bench_ingest"))
    out.unlink()
    r = report.demos[0]
    print(json.dumps({
        "seconds": dt, "cpu_seconds": cpu, "messages": r.joint_messages + r.wrench_messages, "samples": ds.demos[0].n_samples,
        "rss_after_imports_mb": base, "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "radius_mm": 1e3 * r.circle.radius if r.circle else None,
    }))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--size-mb", type=float, default=50.0, help="size of the generated log (MB); 1024 for the 1 GB figure")
    ap.add_argument("--rate", type=float, default=1000.0, help="message rate per topic, Hz")
    ap.add_argument("--compression", default="zstd", choices=["zstd", "lz4", "none"])
    ap.add_argument("--log", type=Path, help="use this log instead of generating one")
    ap.add_argument("--keep", action="store_true", help="keep the generated log")
    ap.add_argument("--repeat", type=int, default=1, help="run every measurement this many times and keep the best")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    ap.add_argument("--child-no-crc", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        _child(args.child, crc=not args.child_no_crc)
        return
    tmp = Path(tempfile.mkdtemp(prefix="lwcpl-bench-"))
    path = args.log or tmp / "big.mcap"
    try:
        if args.log is None:
            t = time.perf_counter()
            n = write_big_log(path, args.size_mb, args.rate, args.compression)
            print(f"wrote {path}: {path.stat().st_size / 1e6:.1f} MB, {n} messages in {time.perf_counter() - t:.1f} s")
        # CRC checks on and off are interleaved run by run, so that a busy machine slows both alike
        raw_runs: dict[bool, list[tuple[int, float]]] = {True: [], False: []}
        child_runs: dict[bool, list[dict]] = {True: [], False: []}
        for _ in range(args.repeat):
            for crc in (True, False):
                raw_runs[crc].append(raw_decode(path, crc))
            for crc in (True, False):
                cmd = [sys.executable, __file__, "--child", str(path)] + ([] if crc else ["--child-no-crc"])
                out = subprocess.run(cmd, capture_output=True, text=True, check=True)
                child_runs[crc].append(json.loads(out.stdout.strip().splitlines()[-1]))
        raw = {}
        for crc in (True, False):
            n_raw, t_raw = min(raw_runs[crc], key=lambda r: r[1])
            raw[crc] = n_raw / t_raw
            print(f"raw mcap decode, CRCs {'checked' if crc else 'ignored'} : {n_raw} msgs in {t_raw:6.1f} s = {raw[crc]:9.0f} msgs/s")
        figs = {}
        for crc in (True, False):
            fig = figs[crc] = min(child_runs[crc], key=lambda f: f["seconds"])
            rate = fig["messages"] / fig["seconds"]
            print(f"lwcpl ingest, CRCs {'checked' if crc else 'ignored'}    : {fig['messages']} msgs in {fig['seconds']:6.1f} s = {rate:9.0f} msgs/s "
                  f"({100 * rate / raw[True]:.0f} % of the raw decode with CRCs checked, {100 * rate / raw[False]:.0f} % of it without)")
        cpu = {c: min(f["cpu_seconds"] for f in child_runs[c]) for c in (True, False)}
        print(f"by CPU seconds       : raw decode {RAW_CPU[True]:.1f} s with CRCs, {RAW_CPU[False]:.1f} s without; "
              f"ingest {cpu[True]:.1f} s with, {cpu[False]:.1f} s without: ingest at "
              f"{100 * RAW_CPU[True] / cpu[True]:.0f} % of the CRC-validated raw decode's speed (less noisy on a shared machine)")
        # each repeat ran the raw decode and the ingest one after the other: their ratio, run by run
        paired = [100 * r / f["cpu_seconds"] for r, f in zip(RAW_CPU_RUNS[True], child_runs[True], strict=True)]
        raw_s = ", ".join(f"{r:.1f}" for r in RAW_CPU_RUNS[True])
        ingest_s = ", ".join(f"{f['cpu_seconds']:.1f}" for f in child_runs[True])
        print(f"by CPU, run by run   : ingest at {', '.join(f'{p:.0f}' for p in paired)} % of the raw decode "
              f"(CRCs checked; raw {raw_s} s, ingest {ingest_s} s)")
        secs, nbytes = crc_seconds(path)
        print(f"CRC work alone       : {secs:.2f} s of zlib.crc32 over the {nbytes / 1e6:.0f} MB of decompressed chunk records, "
              f"{100 * secs / figs[True]['seconds']:.1f} % of the ingest with CRCs checked")
        on, off = (figs[c]["messages"] / figs[c]["seconds"] for c in (True, False))
        print(f"CRC checks cost      : ingest at {100 * on / off:.0f} % of its speed without them")
        fig = figs[True]
        print(f"peak memory (ingest) : {fig['peak_rss_mb']:.0f} MB max RSS ({fig['rss_after_imports_mb']:.0f} MB after imports), "
              f"{fig['samples']} samples kept, circle radius {fig['radius_mm']:.1f} mm")
    finally:
        if not args.keep and args.log is None:
            path.unlink(missing_ok=True)
            os.rmdir(tmp)


if __name__ == "__main__":
    main()
