"""``benchmarks/bench_detector_trees.py``: two trees side by side, and the count of frames they
answer differently (a tree whose water model never answers must differ from this one)."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "benchmarks" / "bench_detector_trees.py"
SMALL = ["--n-per-family", "1", "--n-free", "1", "--rounds", "1", "--seed", "510000"]


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, str(BENCH), *args], capture_output=True, text=True, timeout=600
    )


def _row(out: str, kind: str) -> list[str]:
    line = next(x for x in out.splitlines() if x.startswith(f"| {kind} |"))
    return [c.strip() for c in line.strip("|").split("|")]


def test_a_tree_against_itself_answers_alike_and_a_changed_tree_does_not(tmp_path: Path) -> None:
    changed = tmp_path / "changed"
    shutil.copytree(ROOT / "flightapp", changed / "flightapp")
    src = changed / "flightapp" / "vision" / "water_detector.py"
    text = src.read_text()
    assert "    min_score: float = 0.0\n" in text
    src.write_text(text.replace("    min_score: float = 0.0\n", "    min_score: float = 1e9\n"))

    same = _run("--base", str(ROOT), "--detectors", "water", *SMALL)
    assert same.returncode == 0, same.stderr
    cells = _row(same.stdout, "water")
    assert cells[4].startswith("0 of ")
    assert float(cells[1]) > 0 and float(cells[2]) > 0

    other = _run("--base", str(changed), "--detectors", "water", *SMALL)
    assert other.returncode == 0, other.stderr
    differ = int(_row(other.stdout, "water")[4].split(" of ")[0])
    assert differ > 0  # the boats this tree finds, the changed one does not


def test_a_directory_that_is_not_a_source_tree_is_refused(tmp_path: Path) -> None:
    r = _run("--base", str(tmp_path), *SMALL)
    assert r.returncode == 2
    assert "not a flightapp source tree" in r.stderr


def test_an_unknown_detector_is_named() -> None:
    r = _run("--base", str(ROOT), "--detectors", "water,fancy", *SMALL)
    assert r.returncode == 2
    assert "unknown fancy" in r.stderr
