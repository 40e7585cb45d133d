"""The objective study (the studies docs/results/objective, objective_seeds, objective_world1) at
a toy size, run as a user runs it: a toy copy of the committed `objective` spec (its stages and
arguments; the reference recipe and one of its factors, a few steps on a smaller world; `sfmwb
study run` has no schedule override) through `sfmwb study run`, then scripts/objective_study.py,
which draws the figure from the records and adds the gradient ratio at initialisation from the
runs' folders in WORK."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
from support.toy_studies import toy_copy

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "objective_study.py"
GROUPS = ("sfmlearner-pytorch", "spt-smooth-disp")
PNG = b"\x89PNG\r\n\x1a\n"


def _run(*argv: str, timeout: float = 1800) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.run(argv, capture_output=True, text=True, timeout=timeout, env=env, cwd=ROOT)


def _check(proc: subprocess.CompletedProcess, rc: int = 0) -> None:
    assert proc.returncode == rc, proc.stdout[-4000:] + proc.stderr[-4000:]


def _rows(stdout: str) -> dict[str, list[str]]:
    """The table's rows by run name, each as its cells."""
    rows = {}
    for line in stdout.splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if line.startswith("| objective") and len(cells) == 11:
            rows[cells[1]] = cells
    return rows


@pytest.fixture(scope="module")
def toy(module_tmp):
    base = module_tmp.mktemp("objective")
    results, work = base / "results", base / "work"
    toy_copy(ROOT / "docs" / "results" / "objective", results / "objective", GROUPS)
    proc = _run(
        sys.executable, "-m", "workbench", "study", "run", str(results / "objective"), "--work",
        str(work / "objective"),
    )  # fmt: skip
    _check(proc)
    return results, work


def test_the_figure_and_the_table_with_the_gradient_ratio_at_initialisation(toy, tmp_path):
    results, work = toy
    plot = tmp_path / "figure" / "objective_study.png"
    argv = [sys.executable, str(SCRIPT), "--results", str(results), "--work", str(work), "--plot", str(plot)]
    proc = _run(*argv)
    _check(proc)
    assert plot.read_bytes()[:8] == PNG
    rows = _rows(proc.stdout)
    assert set(rows) == {f"{g}-s0" for g in GROUPS}, proc.stdout
    assert rows["spt-smooth-disp-s0"][3] == "--objective smooth_target=disparity"
    ratios = {}
    for name, cells in rows.items():
        rec = json.loads((results / "objective" / "runs" / f"{name}.json").read_text())
        step, abs_rel = max(rec["curve"])
        assert cells[4] == str(step) == "2" and cells[5] == f"{abs_rel:.3f}"  # the curve's last point
        assert cells[6] == f"{rec['depth']['abs_rel']:.3f}"  # the study's evaluation
        ratios[name] = float(cells[10])
        assert math.isfinite(ratios[name]) and ratios[name] > 0
    # smoothness on disparity instead of depth changes the smoothness gradient at the same weights
    assert ratios["spt-smooth-disp-s0"] != pytest.approx(ratios["sfmlearner-pytorch-s0"], rel=1e-3)
    cache = json.loads((work / "gradients.json").read_text())
    assert set(cache) == {f"objective/{g}-s0" for g in GROUPS}
    # a second call takes the ratios from WORK/gradients.json
    stamp = (work / "gradients.json").stat().st_mtime_ns
    again = _run(*argv)
    _check(again)
    assert _rows(again.stdout) == rows and (work / "gradients.json").stat().st_mtime_ns == stamp


def test_without_work_the_table_has_no_gradient_ratio(toy, tmp_path):
    results, _ = toy
    plot = tmp_path / "objective_study.png"
    proc = _run(sys.executable, str(SCRIPT), "--results", str(results), "--plot", str(plot))
    _check(proc)
    rows = _rows(proc.stdout)
    assert len(rows) == len(GROUPS) and all(cells[10] == "-" for cells in rows.values())
    assert plot.read_bytes()[:8] == PNG


def test_no_records_exits_2_naming_the_folder_and_draws_nothing(tmp_path):
    plot = tmp_path / "objective_study.png"
    proc = _run(sys.executable, str(SCRIPT), "--results", str(tmp_path), "--plot", str(plot))
    _check(proc, 2)
    err = proc.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: {tmp_path}: no run records"), proc.stderr
    assert not plot.exists() and proc.stdout == ""
