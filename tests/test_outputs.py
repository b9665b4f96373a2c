"""lwcpl_cli.outputs: the one atomic writer and the one file hash."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest

from lwcpl_cli.errors import OutputExists
from lwcpl_cli.outputs import atomic_path, save_figure, sha256_file, write_text


def test_sha256_of_a_file_and_of_a_bag_folder(tmp_path: Path) -> None:
    data = bytes(range(256)) * 5000  # > 1 MiB: more than one read block
    f = tmp_path / "a.bin"
    f.write_bytes(data)
    assert sha256_file(f) == hashlib.sha256(data).hexdigest()
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "b.db3").write_bytes(b"second")
    (bag / "a.yaml").write_bytes(b"first")
    assert sha256_file(bag) == hashlib.sha256(b"firstsecond").hexdigest()


def test_write_text_refuses_to_overwrite_and_leaves_no_temp(tmp_path: Path) -> None:
    out = tmp_path / "report.md"
    write_text(out, "one")
    with pytest.raises(OutputExists, match="pass --force"):
        write_text(out, "two")
    assert out.read_text() == "one"
    write_text(out, "three", force=True)
    assert out.read_text() == "three"
    assert [p.name for p in tmp_path.iterdir()] == ["report.md"]


def test_a_failed_write_leaves_nothing(tmp_path: Path) -> None:
    out = tmp_path / "x.txt"
    with pytest.raises(RuntimeError, match="boom"), atomic_path(out) as tmp:
        tmp.write_text("half")
        raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []


def test_a_folder_output_is_replaced_only_with_force(tmp_path: Path) -> None:
    out = tmp_path / "bag"

    def write(text: str, force: bool) -> None:
        with atomic_path(out, force) as tmp:
            tmp.mkdir()
            (tmp / f"{tmp.name}.db3").write_text(text)  # named after its folder while still hidden

    write("one", False)
    assert (out / "bag.db3").read_text() == "one"
    with pytest.raises(OutputExists):
        write("two", False)
    write("three", True)
    assert [p.name for p in out.iterdir()] == ["bag.db3"] and (out / "bag.db3").read_text() == "three"
    assert [p.name for p in tmp_path.iterdir()] == ["bag"]


def test_save_figure_keeps_the_format_of_the_suffix(tmp_path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(1, 1))
    try:
        png = save_figure(fig, tmp_path / "a.png")
        svg = save_figure(fig, tmp_path / "a.svg")
        with pytest.raises(OutputExists):
            save_figure(fig, tmp_path / "a.png")
    finally:
        plt.close(fig)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert b"<svg" in svg.read_bytes()[:400]
