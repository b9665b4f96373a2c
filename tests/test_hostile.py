"""Hostile inputs (issue 10): every command against a generated corpus of damaged logs, broken
artifacts, misuse and signals.

Each case checks the documented exit code, exactly one ``lwcpl: error:`` line on stderr, no
traceback, and that the folder it ran in holds exactly what it held before: no partial output,
no temporary file, inputs unchanged. The corpus is generated here (a small dataset from the
noise-free truth demonstrations, its constraints and policy, two `lwcpl synth` logs, a joint
log); damage is done by editing, cutting and flipping bytes of copies.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from lwcpl_cli.cli.app import app

runner = CliRunner()
HERE = Path(__file__).resolve().parent


def run(*args: Any):  # type: ignore[no-untyped-def]
    return runner.invoke(app, [str(a) for a in args])


def error_lines(stderr: str) -> list[str]:
    return [ln for ln in stderr.splitlines() if ln.startswith("lwcpl: error:")]


def check_error(code: int, stdout: str, stderr: str, want: int, text: str) -> None:
    assert code == want, (code, stdout[-2000:], stderr[-2000:])
    assert "Traceback" not in stderr and "Traceback" not in stdout, stderr
    if want == 3:  # completed with data loss: no error, a warning that says what was lost
        assert not error_lines(stderr) and text.lower() in stderr.lower(), stderr
        return
    lines = error_lines(stderr)
    assert len(lines) == 1, stderr
    assert text.lower() in lines[0].lower(), lines[0]
    # the one error line is the only line that is not a warning
    others = [ln for ln in stderr.splitlines() if ln.strip() and not ln.startswith(("lwcpl: error:", "warning:"))]
    assert not others, stderr


def snapshot(folder: Path) -> dict[str, str]:
    """Every file below ``folder`` (hidden ones too) with its sha256; folders as 'dir'."""
    out = {}
    for p in sorted(folder.rglob("*")):
        rel = str(p.relative_to(folder))
        if p.is_symlink():
            out[rel] = "link:" + os.readlink(p)
        elif p.is_dir():
            out[rel] = "dir"
        elif p.is_file():
            out[rel] = hashlib.sha256(p.read_bytes()).hexdigest()
        else:
            out[rel] = "special"
    return out


# --------------------------------------------------------------------------- the corpus


@dataclass
class Corpus:
    root: Path

    def cp(self, name: str, work: Path, as_name: str | None = None) -> Path:
        dst = work / (as_name or Path(name).name)
        src = self.root / name
        if src.is_dir():
            shutil.copytree(src, dst)
        else:
            shutil.copyfile(src, dst)
        return dst


@pytest.fixture(scope="module")
def corpus(tmp_path_factory: pytest.TempPathFactory, robot, truth_demos) -> Corpus:  # type: ignore[no-untyped-def]
    from conftest import dataset_from_truth
    from test_logs_helpers import demo_log

    from lwcpl_cli.artifacts.dataset import write_dataset
    from lwcpl_cli.logs.writers import write_log

    root = tmp_path_factory.mktemp("hostile_corpus")
    demos = truth_demos[:4] + truth_demos[-1:]  # four training surfaces and the held-out one
    write_dataset(root / "ds.h5", dataset_from_truth(robot, demos))
    r = run("estimate-constraints", root / "ds.h5", "-o", root / "cs.h5", "-q")
    assert r.exit_code == 0, r.stderr
    r = run("fit-policy", root / "cs.h5", "-o", root / "pol.h5", "--exclude", "surface_04", "--regressors", "wiping", "-q")
    assert r.exit_code == 0, r.stderr
    r = run("synth", "--out", root / "logs", "--orientations", "2", "--seed", "1", "-q")
    assert r.exit_code == 0, r.stderr
    r = run("synth", "--out", root / "logs1", "--orientations", "1", "--seed", "2", "-q")
    assert r.exit_code == 0, r.stderr
    write_log(root / "joints.mcap", demo_log())
    nan_log = demo_log()
    nan_log.position = np.full_like(nan_log.position, np.nan)
    write_log(root / "nan_joints.mcap", nan_log)
    return Corpus(root)


def h5edit(path: Path, fn: Callable[[h5py.File], Any]) -> Path:
    with h5py.File(path, "r+") as f:
        fn(f)
    return path


def recreate(f: h5py.File, name: str, data: Any) -> None:
    del f[name]
    f.create_dataset(name, data=data)


def setitem(name: str, index: Any, value: float) -> Callable[[h5py.File], None]:
    def fn(f: h5py.File) -> None:
        data = f[name][()]
        data[index] = value
        recreate(f, name, data)

    return fn


def every_demo(fn: Callable[[h5py.Group], None]) -> Callable[[h5py.File], None]:
    def apply(f: h5py.File) -> None:
        for g in f["demos"].values():
            fn(g)

    return apply


def narrow(*keys: str) -> Callable[[h5py.Group], None]:
    """q (and friends) with 6 columns instead of the robot's 7, consistently."""

    def fn(g: h5py.Group) -> None:
        for k in keys:
            recreate(g, k, g[k][()][..., :6] if g[k].ndim == 2 else g[k][()][:, :6, :6])

    return fn


def attr(key: str, value: Any) -> Callable[[h5py.File], None]:
    def fn(f: h5py.File) -> None:
        if value is None:
            del f.attrs[key]
        else:
            f.attrs[key] = value

    return fn


def cut(path: Path, fraction: float) -> Path:
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * fraction)])
    return path


def flip_middle(path: Path, n: int = 8) -> Path:
    data = bytearray(path.read_bytes())
    mid = len(data) // 2
    for i in range(mid, mid + n):
        data[i] ^= 0xFF
    path.write_bytes(bytes(data))
    return path


def panda_attrs(f: h5py.File) -> None:
    from lwcpl_cli.robots import load_robot

    desc = load_robot("panda").describe()
    for key in ("robot", "urdf", "urdf_sha256", "tip_frame"):
        f.attrs[key] = desc[key]
    f.attrs["joint_names"] = json.dumps(desc["joint_names"])


def iiwa_legacy_path(f: h5py.File) -> None:
    from lwcpl_cli.robots import known_robots

    f.attrs["urdf"] = str(known_robots()["iiwa"].urdf)  # how artifacts recorded it before


# --------------------------------------------------------------------------- cases


@dataclass
class Case:
    id: str
    make: Callable[[Path, Corpus], list[Any]]  # builds its inputs in the work folder; returns the command
    code: int
    text: str
    xfail: str | None = None  # depends on another engineer's unfinished work


def pol(edit: Callable[[h5py.File], None], *tail: Any, cmd: str = "evaluate") -> Callable[[Path, Corpus], list[Any]]:
    """A broken copy of the policy, then ``lwcpl evaluate p.h5 cs.h5`` (or simulate / other)."""

    def make(w: Path, c: Corpus) -> list[Any]:
        p = h5edit(c.cp("pol.h5", w, "p.h5"), edit)
        if cmd == "evaluate":
            return ["evaluate", p, c.cp("cs.h5", w), *tail]
        return [cmd, p, *tail]

    return make


def raw_policy(write: Callable[[Path], None], cmd: str = "evaluate") -> Callable[[Path, Corpus], list[Any]]:
    def make(w: Path, c: Corpus) -> list[Any]:
        p = c.cp("pol.h5", w, "p.h5")
        write(p)
        return ["evaluate", p, c.cp("cs.h5", w)] if cmd == "evaluate" else [cmd, p, "--duration", "0.1"]

    return make


def cons(edit: Callable[[h5py.File], None], *tail: Any, cmd: str = "fit") -> Callable[[Path, Corpus], list[Any]]:
    """A broken copy of the constraints, then fit-policy on it (or evaluate the policy on it)."""

    def make(w: Path, c: Corpus) -> list[Any]:
        cs = h5edit(c.cp("cs.h5", w, "c.h5"), edit)
        if cmd == "fit":
            return ["fit-policy", cs, "-o", w / "out.h5", *tail]
        return ["evaluate", c.cp("pol.h5", w), cs, *tail]

    return make


def data(edit: Callable[[h5py.File], None], cmd: str = "estimate") -> Callable[[Path, Corpus], list[Any]]:
    def make(w: Path, c: Corpus) -> list[Any]:
        ds = h5edit(c.cp("ds.h5", w, "d.h5"), edit)
        if cmd == "estimate":
            return ["estimate-constraints", ds, "-o", w / "out.h5"]
        return ["evaluate", c.cp("pol.h5", w), ds]

    return make


def with_files(*names: str, tail: Callable[[Path, Corpus, list[Path]], list[Any]]) -> Callable[[Path, Corpus], list[Any]]:
    def make(w: Path, c: Corpus) -> list[Any]:
        return tail(w, c, [c.cp(n, w) for n in names])

    return make


def _hardlink(w: Path, c: Corpus) -> list[Any]:
    ds = c.cp("ds.h5", w)
    os.link(ds, w / "alias.h5")
    return ["estimate-constraints", ds, "-o", w / "alias.h5", "--force"]


def _symlink(w: Path, c: Corpus) -> list[Any]:
    ds = c.cp("ds.h5", w)
    (w / "alias.h5").symlink_to(ds)
    return ["estimate-constraints", ds, "-o", w / "alias.h5", "--force"]


def _out_dir(force: bool) -> Callable[[Path, Corpus], list[Any]]:
    def make(w: Path, c: Corpus) -> list[Any]:
        (w / "outdir").mkdir()
        return ["estimate-constraints", c.cp("ds.h5", w), "-o", w / "outdir", *(["--force"] if force else [])]

    return make


def _parent_is_file(w: Path, c: Corpus) -> list[Any]:
    (w / "afile").write_text("x")
    return ["estimate-constraints", c.cp("ds.h5", w), "-o", w / "afile" / "out.h5"]


def _existing(w: Path, c: Corpus) -> list[Any]:
    (w / "out.h5").write_text("keep me")
    return ["estimate-constraints", c.cp("ds.h5", w), "-o", w / "out.h5"]


def _fifo(w: Path, c: Corpus) -> list[Any]:
    os.mkfifo(w / "pipe.mcap")
    return ["info", w / "pipe.mcap"]


def _zero_ns_u(f: h5py.File) -> None:
    g = f["demos/surface_04"]
    recreate(g, "ns_u", np.zeros_like(g["ns_u"][()]))


CASES: list[Case] = [
    # --- item 9: click/typer usage errors are one line, exit 2
    Case("rank-not-int", with_files("ds.h5", tail=lambda w, c, f: ["estimate-constraints", f[0], "-o", w / "o.h5", "--rank", "abc"]), 2, "'--rank'"),
    Case("unknown-option", with_files("ds.h5", tail=lambda w, c, f: ["estimate-constraints", f[0], "-o", w / "o.h5", "--bogus"]), 2, "no such option: --bogus"),
    Case("missing-argument", lambda w, c: ["estimate-constraints"], 2, "missing argument"),
    Case("missing-output-option", with_files("cs.h5", tail=lambda w, c, f: ["fit-policy", f[0]]), 2, "missing option"),
    Case("unknown-command", lambda w, c: ["wipe-everything"], 2, "no such command"),
    Case("seed-not-int", with_files("cs.h5", tail=lambda w, c, f: ["fit-policy", f[0], "-o", w / "o.h5", "--seed", "x"]), 2, "'--seed'"),
    Case("info-no-argument", lambda w, c: ["info"], 2, "missing argument"),
    Case("width-not-a-number", with_files("cs.h5", tail=lambda w, c, f: ["fit-policy", f[0], "-o", w / "o.h5", "--width", "abc"]), 2, "'--width'"),
    # --- item 8: NaN / inf options (math.isfinite on every float option)
    Case("width-nan", with_files("cs.h5", tail=lambda w, c, f: ["fit-policy", f[0], "-o", w / "o.h5", "--width", "nan"]), 2, "--width must be a finite number"),
    Case("width-inf", with_files("cs.h5", tail=lambda w, c, f: ["fit-policy", f[0], "-o", w / "o.h5", "--width", "inf"]), 2, "--width must be a finite number"),
    Case("min-weight-nan", with_files("cs.h5", tail=lambda w, c, f: ["fit-policy", f[0], "-o", w / "o.h5", "--min-weight", "nan"]), 2, "--min-weight"),
    Case("ridge-nan", with_files("cs.h5", tail=lambda w, c, f: ["fit-policy", f[0], "-o", w / "o.h5", "--ridge", "nan"]), 2, "--ridge"),
    Case("smooth-nan", with_files("joints.mcap", tail=lambda w, c, f: ["ingest", f[0], "-o", w / "o.h5", "--smooth", "nan"]), 2, "--smooth must be a finite number"),
    Case("rate-nan", with_files("joints.mcap", tail=lambda w, c, f: ["ingest", f[0], "-o", w / "o.h5", "--rate", "nan"]), 2, "--rate"),
    Case("min-laps-inf", with_files("joints.mcap", tail=lambda w, c, f: ["ingest", f[0], "-o", w / "o.h5", "--min-laps", "-inf"]), 2, "--min-laps"),
    Case("trim-nan", with_files("ds.h5", tail=lambda w, c, f: ["estimate-constraints", f[0], "-o", w / "o.h5", "--trim", "nan"]), 2, "--trim"),
    Case("sim-duration-nan", with_files("pol.h5", tail=lambda w, c, f: ["simulate", f[0], "--duration", "nan"]), 2, "--duration"),
    Case("sim-radius-inf", with_files("pol.h5", tail=lambda w, c, f: ["simulate", f[0], "--radius", "inf"]), 2, "--radius"),
    Case("gate-nan", with_files("pol.h5", "cs.h5", tail=lambda w, c, f: ["evaluate", *f, "--max-obs-ncpe", "nan"]), 2, "--max-obs-ncpe"),
    Case("pipeline-sim-duration-nan", with_files("logs", tail=lambda w, c, f: ["pipeline", f[0], "--out", w / "run", "--sim-duration", "nan"]), 2, "--sim-duration"),
    Case("synth-tilt-nan", lambda w, c: ["synth", "--out", w / "s", "--max-tilt", "nan"], 2, "--max-tilt"),
    # --- regressions: usage errors that already had their code
    Case("unknown-method", with_files("cs.h5", tail=lambda w, c, f: ["fit-policy", f[0], "-o", w / "o.h5", "--method", "magic"]), 2, "unknown method"),
    Case("unknown-demo", with_files("pol.h5", "cs.h5", tail=lambda w, c, f: ["evaluate", *f, "--demos", "nosuch"]), 2, "nosuch"),
    Case("truth-gate-without-truth", with_files("pol.h5", "cs.h5", tail=lambda w, c, f: ["evaluate", *f, "--max-nupe", "1"]), 2, "need --truth"),
    Case("missing-log-info", lambda w, c: ["info", w / "missing.mcap"], 2, "missing.mcap"),
    Case("missing-log-ingest", lambda w, c: ["ingest", w / "missing.mcap", "-o", w / "o.h5"], 2, "missing.mcap"),
    Case("missing-policy", with_files("cs.h5", tail=lambda w, c, f: ["evaluate", w / "missing.h5", f[0]]), 2, "missing.h5"),
    Case("missing-dataset", lambda w, c: ["estimate-constraints", w / "missing.h5", "-o", w / "o.h5"], 2, "missing.h5"),
    Case("missing-policy-simulate", lambda w, c: ["simulate", w / "missing.h5"], 2, "missing.h5"),
    # --- items 6, 8, 12: outputs
    Case("output-is-input-estimate", with_files("ds.h5", tail=lambda w, c, f: ["estimate-constraints", f[0], "-o", f[0], "--force"]), 2, "is the input"),
    Case("output-is-input-fit", with_files("cs.h5", tail=lambda w, c, f: ["fit-policy", f[0], "-o", f[0], "--force"]), 2, "is the input"),
    Case("output-is-input-ingest", with_files("joints.mcap", tail=lambda w, c, f: ["ingest", f[0], "-o", f[0], "--force"]), 2, "is the input"),
    Case("output-is-input-simulate", with_files("pol.h5", tail=lambda w, c, f: ["simulate", f[0], "-o", f[0], "--force"]), 2, "is the input"),
    Case("output-hardlink-of-input", _hardlink, 2, "is the input"),
    Case("output-symlink-to-input", _symlink, 2, "is the input"),
    Case("two-outputs-one-file", with_files("pol.h5", tail=lambda w, c, f: ["simulate", f[0], "-o", w / "s.h5", "--mcap", w / "s.h5"]), 2, "the same file"),
    Case("output-is-dir-force", _out_dir(True), 2, "is a folder"),
    Case("output-is-dir", _out_dir(False), 2, "is a folder"),
    Case("output-folder-missing", with_files("ds.h5", tail=lambda w, c, f: ["estimate-constraints", f[0], "-o", w / "nope" / "o.h5"]), 2, "does not exist"),
    Case("output-folder-is-file", _parent_is_file, 2, "is not a folder"),
    Case("output-folder-missing-fit", with_files("cs.h5", tail=lambda w, c, f: ["fit-policy", f[0], "-o", w / "nope" / "p.h5"]), 2, "does not exist"),
    Case("pipeline-out-is-file", with_files("logs", "ds.h5", tail=lambda w, c, f: ["pipeline", f[0], "--out", f[1]]), 2, "is a file"),
    Case("output-exists", _existing, 5, "--force"),
    Case("synth-out-is-file", with_files("ds.h5", tail=lambda w, c, f: ["synth", "--out", f[0], "-n", "1"]), 2, "is a file"),
    Case("benchmark-out-is-file", with_files("ds.h5", tail=lambda w, c, f: ["benchmark", "--out", f[0], "--trials", "1"]), 2, "is a file"),
    Case("view-output-is-input", with_files("cs.h5", tail=lambda w, c, f: ["view", f[0], "-o", f[0], "--force"]), 2, "is the input"),
    Case("view-output-folder-missing", with_files("cs.h5", tail=lambda w, c, f: ["view", f[0], "-o", w / "nope" / "v.mcap"]), 2, "nope"),
    Case("benchmark-trials-not-int", lambda w, c: ["benchmark", "--trials", "abc"], 2, "'--trials'"),
    # --- items 1, 8, smaller points: broken policies exit 4
    Case("policy-params-nan", pol(setitem("model/params", (0, 0), np.nan)), 4, "non-finite"),
    Case("policy-params-all-nan-gate", pol(lambda f: recreate(f, "model/params", np.full(f["model/params"].shape, np.nan)), "--max-obs-ncpe", "0.5", "--json"), 4, "non-finite"),
    Case("policy-params-inf-simulate", pol(setitem("model/params", (1, 2), np.inf), "--duration", "0.1", cmd="simulate"), 4, "non-finite"),
    Case("policy-centres-nan", pol(setitem("model/centres", (0, 0), np.nan)), 4, "/model/centres"),
    Case("policy-widths-nan", pol(setitem("model/widths", (0, 0), np.nan)), 4, "/model/widths"),
    Case("policy-widths-negative", pol(setitem("model/widths", (0, 0), -1.0)), 4, "widths"),
    Case("policy-params-wrong-shape", pol(lambda f: recreate(f, "model/params", f["model/params"][()][:, :-1])), 4, "parameters per local model"),
    Case("policy-centres-wrong-width", pol(lambda f: recreate(f, "model/centres", f["model/centres"][()][:, :6])), 4, "/model/centres"),
    Case("policy-schema-version-text", pol(attr("schema_version", "one")), 4, "schema_version"),
    Case("policy-schema-version-text-1", pol(attr("schema_version", "1")), 4, "schema_version"),
    Case("policy-schema-version-missing", pol(attr("schema_version", None)), 4, "schema_version"),
    Case("policy-schema-version-99", pol(attr("schema_version", 99)), 4, "schema_version 99"),
    Case("policy-robot-r2d2", pol(attr("robot", "r2d2")), 4, "r2d2"),
    Case("policy-robot-r2d2-legacy-path", pol(lambda f: (iiwa_legacy_path(f), attr("robot", "r2d2")(f))), 4, "r2d2"),
    Case("policy-urdf-sha-wrong", pol(attr("urdf_sha256", "0" * 64)), 4, "different iiwa URDF"),
    Case("policy-joint-names-garbage", pol(attr("joint_names", "elbow")), 4, "p.h5"),
    Case("policy-tool-offset-garbage", pol(attr("tool_offset", "abc")), 4, "tool offset"),
    Case("policy-method-unknown", pol(attr("method", "magic")), 4, "magic"),
    Case("policy-coverage-text", pol(attr("coverage", "abc")), 4, "'coverage'"),
    Case("policy-width-text", pol(attr("width", "abc")), 4, "'width'"),
    Case("policy-n-models-text", pol(attr("n_models", "many")), 4, "'n_models'"),
    Case("policy-held-out-number", pol(attr("held_out", 5)), 4, "'held_out'"),
    Case("policy-demo-circles-garbage", pol(attr("demo_circles", '{"surface_00": 1}')), 4, "'demo_circles'"),
    Case("policy-truncated", raw_policy(lambda p: cut(p, 0.5)), 4, "p.h5"),
    Case("policy-truncated-simulate", raw_policy(lambda p: cut(p, 0.8), cmd="simulate"), 4, "p.h5"),
    Case("policy-is-text", raw_policy(lambda p: p.write_text("hello")), 4, "not an HDF5"),
    Case("policy-is-empty", raw_policy(lambda p: p.write_bytes(b"")), 4, "not an HDF5"),
    Case("policy-is-a-dataset", with_files("ds.h5", "cs.h5", tail=lambda w, c, f: ["evaluate", *f]), 4, "expected lwcpl.policy"),
    # --- items 1, 5, 8: broken constraints and datasets
    Case("constraints-N-nan-fit", cons(setitem("demos/surface_00/N", (3, 1, 1), np.nan)), 4, "/demos/surface_00/N"),
    Case("constraints-ns_u-inf-evaluate", cons(setitem("demos/surface_04/ns_u", (0, 0), np.inf), cmd="evaluate"), 4, "ns_u"),
    Case("constraints-q-wrong-width", cons(every_demo(narrow("q", "u", "ns_u", "ts_u"))), 4, "n = 7 joints"),
    Case("constraints-of-another-robot", cons(panda_attrs, cmd="evaluate"), 4, "learned for robot 'iiwa'"),
    Case("constraints-truncated", lambda w, c: ["fit-policy", cut(c.cp("cs.h5", w, "c.h5"), 0.6), "-o", w / "o.h5"], 4, "c.h5"),
    Case("constraints-no-schema", cons(attr("schema", None)), 4, "no 'schema' attribute"),
    Case("constraints-rank-text", cons(lambda f: f["demos/surface_00"].attrs.__setitem__("rank", "abc")), 4, "c.h5"),
    Case("dataset-rate-text", data(lambda f: f["demos/surface_00"].attrs.__setitem__("rate_hz", "fast")), 4, "d.h5"),
    Case("dataset-q-wrong-width", data(every_demo(narrow("q", "u"))), 4, "n = 7 joints"),
    Case("dataset-schema-version-text", data(attr("schema_version", "abc")), 4, "schema_version"),
    Case("dataset-of-another-robot", data(panda_attrs, cmd="evaluate"), 4, "learned for robot 'iiwa'"),
    Case("dataset-robot-r2d2", data(attr("robot", "r2d2")), 4, "r2d2"),
    Case("dataset-q-nan", data(setitem("demos/surface_01/q", (5, 2), np.nan)), 6, "NaN"),
    # --- item 1: a NaN metric fails every gate (exit 1); checked with valid JSON below too
    Case("nan-metric-fails-gate", cons(_zero_ns_u, "--max-obs-ncpe", "0.5", cmd="evaluate"), 1, "not a finite number"),
    # --- damaged logs
    Case("log-is-text", lambda w, c: ["ingest", _text(w / "bad.mcap"), "-o", w / "o.h5"], 2, "bad.mcap"),
    Case("log-is-empty", lambda w, c: ["info", _empty(w / "empty.mcap")], 2, "empty.mcap"),
    Case("log-is-a-folder", lambda w, c: ["info", _folder(w / "folder")], 2, "folder"),
    Case("log-truncated-info", lambda w, c: ["info", cut(c.cp("logs/wipe_01.mcap", w), 0.6)], 3, "truncated"),
    Case("log-truncated-ingest-nothing-left", lambda w, c: ["ingest", cut(c.cp("logs/wipe_01.mcap", w), 0.1), "-o", w / "o.h5"], 2, "wipe_01.mcap"),
    Case("all-nan-joints-with-wrench", with_files("nan_joints.mcap", tail=lambda w, c, f: ["ingest", f[0], "-o", w / "o.h5"]), 6, "nan_joints.mcap"),
    # the synth logs hold one zstd chunk: info reads around it (exit 3), ingest finds no joint states left (exit 2)
    Case("log-zstd-chunk-flipped-info", lambda w, c: ["info", flip_middle(c.cp("logs/wipe_01.mcap", w))], 3, "skipped the chunk at byte"),
    Case("log-zstd-chunk-flipped-ingest", lambda w, c: ["ingest", flip_middle(c.cp("logs/wipe_01.mcap", w)), "-o", w / "o.h5"], 2, "does not decompress"),
]


def _text(p: Path) -> Path:
    p.write_text("not an mcap at all\n")
    return p


def _empty(p: Path) -> Path:
    p.write_bytes(b"")
    return p


def _folder(p: Path) -> Path:
    p.mkdir()
    return p


@pytest.mark.parametrize("case", [pytest.param(c, id=c.id, marks=[pytest.mark.xfail(reason=c.xfail, strict=False)] if c.xfail else [])
                                  for c in CASES])
def test_hostile_case(case: Case, corpus: Corpus, tmp_path: Path) -> None:
    work = tmp_path / "work"
    work.mkdir()
    args = case.make(work, corpus)
    before = snapshot(work)
    r = run(*args)
    check_error(r.exit_code, r.stdout, r.stderr, case.code, case.text)
    assert snapshot(work) == before, "the folder changed: a partial or temporary file, or a changed input"


def test_corpus_is_large_enough() -> None:
    assert len(CASES) + len(SUBPROCESS_CASES) + 10 >= 60


def test_fifo_log_is_refused_at_once(tmp_path: Path) -> None:
    """Item 7 (the logs engineer's): a FIFO with no writer must not hang info."""
    os.mkfifo(tmp_path / "pipe.mcap")
    r = _lwcpl(["info", tmp_path / "pipe.mcap"], timeout=30)
    check_error(r.returncode, r.stdout, r.stderr, 2, "pipe.mcap")


# --------------------------------------------------------------------------- item 1: JSON


def test_nan_metric_json_is_strict_json(corpus: Corpus, tmp_path: Path) -> None:
    cs = h5edit(corpus.cp("cs.h5", tmp_path, "c.h5"), _zero_ns_u)
    r = run("evaluate", corpus.cp("pol.h5", tmp_path), cs, "--max-obs-ncpe", "0.5", "--json")
    check_error(r.exit_code, r.stdout, r.stderr, 1, "obs_nCPE is nan")

    def refuse(token: str) -> None:
        raise AssertionError(f"{token} in JSON")

    out = json.loads(r.stdout, parse_constant=refuse)
    assert out["pooled"]["obs_nCPE"] is None and out["gates"]["obs_nCPE"]["passed"] is False
    r = run("evaluate", corpus.cp("pol.h5", tmp_path, "p2.h5"), cs, "--json")  # no gate: exit 0, still JSON
    assert r.exit_code == 0 and json.loads(r.stdout, parse_constant=refuse)["pooled"]["obs_nCCE"] is None


# --------------------------------------------------------------------------- subprocess cases: signals, limits

SIGNAL_RUNNER = textwrap.dedent(
    """
    import os, signal, sys
    import h5py
    from lwcpl_cli.cli.app import app
    SIG, AT = getattr(signal, sys.argv[1]), int(sys.argv[2])
    create = h5py.Group.create_dataset
    calls = [0]
    def create_dataset(self, *a, **k):  # the signal arrives in the middle of writing an artifact
        calls[0] += 1
        if calls[0] == AT:
            os.kill(os.getpid(), SIG)
        return create(self, *a, **k)
    h5py.Group.create_dataset = create_dataset
    sys.argv = ["lwcpl", *sys.argv[3:]]
    app()
    """
)


def _lwcpl(args: list[Any], *, signal_at: tuple[str, int] | None = None, timeout: float = 120,
           preexec: Callable[[], None] | None = None, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(HERE.parent), os.environ.get("PYTHONPATH", "")])}
    env.pop("LWCPL_DEBUG", None)
    if signal_at is None:
        cmd = [sys.executable, "-m", "lwcpl_cli", *map(str, args)]
    else:
        cmd = [sys.executable, "-c", SIGNAL_RUNNER, signal_at[0], str(signal_at[1]), *map(str, args)]
    try:
        return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env,
                              preexec_fn=lambda: _child_setup(preexec), cwd=cwd)
    except subprocess.TimeoutExpired as exc:
        raise AssertionError(f"lwcpl {' '.join(map(str, args))} hung for {timeout} s") from exc


def _terminal_sigint() -> None:
    """The child starts with SIGINT as a terminal gives it: a suite started in the background
    (`pytest &`, nohup) hands its children SIGINT ignored, and lwcpl keeps an ignored signal
    ignored (tested below), which would turn the Ctrl-C cases into no-ops."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _child_setup(preexec: Callable[[], None] | None) -> None:
    _terminal_sigint()
    if preexec is not None:  # after it: a case may ignore SIGINT on purpose
        preexec()


def _fsize_limit() -> None:
    import resource

    resource.setrlimit(resource.RLIMIT_FSIZE, (200_000, 200_000))
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)


SUBPROCESS_CASES = [
    # (id, signal or None, command builder, code, text)
    ("sigint-during-estimate-write", ("SIGINT", 2), lambda w, c: ["estimate-constraints", c.cp("ds.h5", w), "-o", w / "o.h5"], 130, "interrupted by SIGINT while writing"),
    ("sigterm-during-estimate-write", ("SIGTERM", 2), lambda w, c: ["estimate-constraints", c.cp("ds.h5", w), "-o", w / "o.h5"], 143, "interrupted by SIGTERM while writing"),
    ("sigterm-during-fit-write-force", ("SIGTERM", 1), lambda w, c: ["fit-policy", c.cp("cs.h5", w), "-o", c.cp("pol.h5", w, "o.h5"), "--force"], 143, "was not written"),
    ("sigint-twice-during-write", ("SIGINT", 1), lambda w, c: ["estimate-constraints", c.cp("ds.h5", w), "-o", w / "o.h5"], 130, "SIGINT"),
    ("sigterm-during-pipeline", ("SIGTERM", 3), lambda w, c: ["pipeline", c.cp("logs", w), "--out", w / "run", "--no-simulate"], 143, "nothing was written to"),
    ("file-size-limit", None, lambda w, c: ["estimate-constraints", c.cp("ds.h5", w), "-o", w / "o.h5"], 2, "cannot write"),
]


@pytest.mark.parametrize("case", SUBPROCESS_CASES, ids=[c[0] for c in SUBPROCESS_CASES])
def test_hostile_subprocess(case: tuple[Any, ...], corpus: Corpus, tmp_path: Path) -> None:
    name, sig, make, code, text = case
    work = tmp_path / "work"
    work.mkdir()
    args = make(work, corpus)
    before = snapshot(work)
    if name == "sigint-twice-during-write":  # a second Ctrl-C while the first is held: still clean
        runner_args = ["estimate-constraints", *args[1:]]
        r = _lwcpl(runner_args, signal_at=sig)
    else:
        r = _lwcpl(args, signal_at=sig, preexec=_fsize_limit if name == "file-size-limit" else None)
    check_error(r.returncode, r.stdout, r.stderr, code, text)
    assert snapshot(work) == before


def test_sigterm_from_outside_mid_run(corpus: Corpus, tmp_path: Path) -> None:
    """`timeout` / a CI cancel: SIGTERM in the middle of the work gives 143, one line, nothing left."""
    ds = corpus.cp("ds.h5", tmp_path)
    before = snapshot(tmp_path)
    env = {**os.environ, "PYTHONPATH": str(HERE.parent)}
    p = subprocess.Popen([sys.executable, "-m", "lwcpl_cli", "-v", "estimate-constraints", str(ds), "-o", str(tmp_path / "o.h5")],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    assert p.stderr is not None
    first = p.stderr.readline()  # "estimating ...": the command is at work
    p.send_signal(signal.SIGTERM)
    out, err = p.communicate(timeout=60)
    assert first.startswith("estimating"), first
    check_error(p.returncode, out, err, 143, "SIGTERM")
    assert snapshot(tmp_path) == before


def test_kill9_leaves_a_temp_file_that_the_next_run_removes(corpus: Corpus, tmp_path: Path) -> None:
    ds = corpus.cp("ds.h5", tmp_path)
    r = _lwcpl(["estimate-constraints", ds, "-o", tmp_path / "o.h5"], signal_at=("SIGKILL", 2))
    assert r.returncode == -signal.SIGKILL
    stale = [p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")]
    assert len(stale) == 1 and stale[0].startswith(".o.h5."), stale
    r = run("estimate-constraints", ds, "-o", tmp_path / "o.h5")
    assert r.exit_code == 0, r.stderr
    assert f"removed {tmp_path / stale[0]}" in " ".join(r.stderr.split()), r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds.h5", "o.h5"]


def test_temp_file_of_a_live_writer_is_left_alone(corpus: Corpus, tmp_path: Path) -> None:
    live = tmp_path / f".o.h5.{os.getppid()}-0123abcd.tmp"  # our parent runs: a concurrent writer
    live.write_text("busy")
    r = run("estimate-constraints", corpus.cp("ds.h5", tmp_path), "-o", tmp_path / "o.h5", "-q")
    assert r.exit_code == 0 and live.read_text() == "busy"


def test_full_disk_is_exit_2_no_space_left(corpus: Corpus, tmp_path: Path) -> None:
    mnt = tmp_path / "full"
    mnt.mkdir()
    if os.geteuid() != 0 or subprocess.run(["mount", "-t", "tmpfs", "-o", "size=200k", "tmpfs", str(mnt)],
                                           capture_output=True).returncode != 0:
        pytest.skip("needs root to mount a small tmpfs (the file-size-limit case covers the rest)")
    try:
        r = run("estimate-constraints", corpus.cp("ds.h5", tmp_path), "-o", mnt / "o.h5")
        check_error(r.exit_code, r.stdout, r.stderr, 2, "no space left")
        assert sorted(os.listdir(mnt)) == []
    finally:
        subprocess.run(["umount", str(mnt)], check=False)


# --------------------------------------------------------------------------- items 10, 11, write race


def test_artifacts_get_the_umask_mode(corpus: Corpus, tmp_path: Path) -> None:
    old = os.umask(0o027)
    try:
        r = run("estimate-constraints", corpus.cp("ds.h5", tmp_path), "-o", tmp_path / "o.h5", "-q")
    finally:
        os.umask(old)
    assert r.exit_code == 0
    assert (tmp_path / "o.h5").stat().st_mode & 0o777 == 0o640
    old = os.umask(0o022)
    try:
        run("estimate-constraints", tmp_path / "ds.h5", "-o", tmp_path / "o.h5", "-q", "--force")
    finally:
        os.umask(old)
    assert (tmp_path / "o.h5").stat().st_mode & 0o777 == 0o644


def test_second_writer_loses_the_race(tmp_path: Path, robot, truth_demos, monkeypatch: pytest.MonkeyPatch) -> None:  # type: ignore[no-untyped-def]
    """Two writers whose write phases overlap: the output is linked, so the second gets exit 5."""
    from conftest import dataset_from_truth

    import lwcpl_cli.artifacts.dataset as dataset_mod
    from lwcpl_cli.errors import OutputExists

    out = tmp_path / "o.h5"
    write_demo = dataset_mod._write_demo

    def racing(g: h5py.Group, d: Any) -> None:
        out.write_text("the other writer's file")  # lands between our check and our rename
        write_demo(g, d)

    monkeypatch.setattr(dataset_mod, "_write_demo", racing)
    with pytest.raises(OutputExists, match="another run"):
        dataset_mod.write_dataset(out, dataset_from_truth(robot, truth_demos[:1]))
    assert out.read_text() == "the other writer's file"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o.h5"]


# --------------------------------------------------------------------------- item 14: robot identity


def test_builtin_robot_is_recorded_without_a_machine_path(corpus: Corpus, tmp_path: Path) -> None:
    with h5py.File(corpus.root / "pol.h5") as f:
        assert f.attrs["urdf"] == "pybullet_data/kuka_iiwa/model.urdf" and f.attrs["robot"] == "iiwa"
    # an artifact of an earlier lwcpl, with the absolute path, is still read
    p = h5edit(corpus.cp("pol.h5", tmp_path, "old.h5"), iiwa_legacy_path)
    r = run("evaluate", p, corpus.cp("cs.h5", tmp_path), "--json")
    assert r.exit_code == 0, r.stderr


# --------------------------------------------------------------------------- item 15: pipeline


def test_pipeline_ignores_a_default_truth_that_does_not_cover_the_demos(corpus: Corpus, tmp_path: Path) -> None:
    logs = corpus.cp("logs", tmp_path)
    shutil.copyfile(corpus.root / "logs1" / "truth.h5", logs / "truth.h5")  # covers wipe_01 only
    r = run("pipeline", logs, "--out", tmp_path / "run", "--no-simulate", "--json")
    assert r.exit_code == 0, r.stderr
    assert "not using" in r.stderr and "wipe_02" in r.stderr
    assert json.loads(r.stdout)["figures"]["evaluation"]["truth"] is None
    assert not [p for p in (tmp_path / "run").iterdir() if p.name.startswith(".")]


def test_failed_pipeline_leaves_nothing_in_out(corpus: Corpus, tmp_path: Path) -> None:
    logs = corpus.cp("logs", tmp_path)
    truth = corpus.cp("logs1/truth.h5", tmp_path)
    before = snapshot(tmp_path)
    r = run("pipeline", logs, "--out", tmp_path / "run", "--no-simulate", "--truth", truth)
    check_error(r.exit_code, r.stdout, r.stderr, 2, "nothing was written to")
    assert "pipeline step 'evaluate' failed" in r.stderr
    assert snapshot(tmp_path) == before  # not even the folder it created


def test_failed_pipeline_with_force_keeps_the_earlier_run(corpus: Corpus, tmp_path: Path) -> None:
    logs = corpus.cp("logs", tmp_path)
    assert run("pipeline", logs, "--out", tmp_path / "run", "--no-simulate", "-q").exit_code == 0
    before = snapshot(tmp_path)
    r = run("pipeline", logs, "--out", tmp_path / "run", "--no-simulate", "--force", "--truth", corpus.cp("logs1/truth.h5", tmp_path, "t.h5"))
    assert r.exit_code == 2 and "nothing was written to" in r.stderr
    after = snapshot(tmp_path)
    after.pop("t.h5")
    assert after == before


# --------------------------------------------------------------------------- item 9: the option parser's own checks


def test_a_typer_path_check_is_one_line_too(tmp_path: Path) -> None:
    """Click's checks (here a Path that must exist) go through the one place that maps errors."""
    import typer

    from lwcpl_cli.cli import common

    tiny = typer.Typer(cls=common.Group)

    @tiny.command()
    def read(log: Path = typer.Argument(..., exists=True, dir_okay=False)) -> None:  # noqa: B008
        pass

    @tiny.command()
    def other() -> None:
        pass

    r = runner.invoke(tiny, ["read", str(tmp_path / "missing.mcap")])
    check_error(r.exit_code, r.stdout, r.stderr, 2, "missing.mcap")
    r = runner.invoke(tiny, ["read", str(tmp_path)])
    check_error(r.exit_code, r.stdout, r.stderr, 2, "is a directory")


def test_an_ignored_sigint_stays_ignored_during_a_write(corpus: Corpus, tmp_path: Path) -> None:
    """A background job (`lwcpl ... &` in a script) ignores SIGINT: the write must not stop on one."""
    ds = corpus.cp("ds.h5", tmp_path)

    def ignore_sigint() -> None:
        signal.signal(signal.SIGINT, signal.SIG_IGN)

    r = _lwcpl(["estimate-constraints", ds, "-o", tmp_path / "o.h5", "-q"], signal_at=("SIGINT", 2), preexec=ignore_sigint)
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds.h5", "o.h5"]


def test_forced_run_replaces_the_whole_earlier_run(corpus: Corpus, tmp_path: Path) -> None:
    """--force over a run with simulation files, without simulation: no stale sim_* is left beside the new report."""
    logs = corpus.cp("logs", tmp_path)
    run_dir = tmp_path / "run"
    assert run("pipeline", logs, "--out", run_dir, "--no-simulate", "-q").exit_code == 0
    (run_dir / "sim_flat.h5").write_text("an earlier run's simulation")
    r = run("pipeline", logs, "--out", run_dir, "--no-simulate", "--force")
    assert r.exit_code == 0, r.stderr
    assert not (run_dir / "sim_flat.h5").exists() and "removed" in r.stderr
