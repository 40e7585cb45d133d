"""The ablation (the study docs/results/ablation) at a toy size, run as a user runs it
(subprocesses): a toy copy of the committed spec (the same stages, evaluation and arguments; two
of its presets, one seed, a few steps on a smaller world; `sfmwb study run` has no schedule
override) through `sfmwb study run` and `sfmwb study report`, then scripts/ablation.py, which
adds the demo's columns (ATE, ATDE, moving-object AUC) from the evaluation reports in WORK."""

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
SCRIPT = ROOT / "scripts" / "ablation.py"
GROUPS = ("ours", "sfmlearner-pytorch")


def _run(*argv: str, timeout: float = 1800) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.run(argv, capture_output=True, text=True, timeout=timeout, env=env, cwd=ROOT)


def _check(proc: subprocess.CompletedProcess, rc: int = 0) -> None:
    assert proc.returncode == rc, proc.stdout[-4000:] + proc.stderr[-4000:]


@pytest.fixture(scope="module")
def toy(module_tmp):
    base = module_tmp.mktemp("ablation")
    study, work = base / "ablation", base / "work"
    spec = toy_copy(ROOT / "docs" / "results" / "ablation", study, GROUPS)
    proc = _run(sys.executable, "-m", "workbench", "study", "run", str(study), "--work", str(work))
    _check(proc)
    return study, work, spec, proc


def test_the_toy_copy_keeps_the_specs_stages_and_evaluation(toy):
    _, _, spec, _ = toy
    committed = json.loads((ROOT / "docs" / "results" / "ablation" / "study.json").read_text())
    assert [st[0] for st in spec["data"]["stages"]] == ["synth", "essential", "flow"]
    assert spec["evaluate"] == committed["evaluate"] and spec["train_args"] == committed["train_args"]
    assert spec["variants"] == list(GROUPS) and spec["seeds"] == [0]


def test_the_study_records_each_run_and_reports_them(toy):
    study, work, _, proc = toy
    names = [f"{g}-s0" for g in GROUPS]
    for name in names:
        rec = json.loads((study / "runs" / f"{name}.json").read_text())
        assert math.isfinite(rec["depth"]["abs_rel"]) and rec["schedule"]["steps"] == 2
        argv = rec["train_argv"]
        assert argv[argv.index("--variant") + 1] == rec["group"] and not any(str(work) in a for a in argv)
        assert (work / "runs" / name / "reports" / "depth.json").is_file()
        assert f"done {name}" in proc.stdout
    report = _run(sys.executable, "-m", "workbench", "study", "report", str(study))
    _check(report)
    assert all(f"| `{g}` | 0 |" in report.stdout for g in GROUPS)
    assert (study / "curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_script_tables_the_demos_columns_from_the_reports_in_work(toy, tmp_path):
    study, work, _, _ = toy
    out = tmp_path / "ablation.json"
    proc = _run(sys.executable, str(SCRIPT), str(study), "--work", str(work), "--json", str(out))
    _check(proc)
    for g in GROUPS:
        assert f"| {g}: mean of 1 seeds |" in proc.stdout and f"| {g}: seed 0 |" in proc.stdout
    assert "ATDE net (same pairs)" in proc.stdout and "moving AUC (epi weight)" in proc.stdout
    results = json.loads(out.read_text())
    assert list(results["variants"]) == list(GROUPS)
    for g, r in results["variants"].items():
        entry = r["seeds"]["0"]
        rec = json.loads((study / "runs" / f"{g}-s0.json").read_text())
        assert entry["depth"]["abs_rel"] == pytest.approx(rec["depth"]["abs_rel"])  # the same evaluation
        assert r["mean"]["depth"]["abs_rel"] == pytest.approx(entry["depth"]["abs_rel"])
        assert math.isfinite(entry["pose"]["atde_mean"])  # what the record does not keep
    spt = results["variants"]["sfmlearner-pytorch"]["seeds"]["0"]
    assert 0.0 <= spt["moving_auc_explainability"] <= 1.0
    assert results["constant_depth_abs_rel"] == pytest.approx(rec["baselines"]["constant_abs_rel"])


def test_the_script_without_the_reports_exits_2_naming_the_missing_file(toy, tmp_path):
    study, _, _, _ = toy
    out = tmp_path / "ablation.json"
    proc = _run(sys.executable, str(SCRIPT), str(study), "--work", str(tmp_path / "w"), "--json", str(out))
    _check(proc, 2)
    err = proc.stderr.strip().splitlines()
    missing = tmp_path / "w" / "runs" / f"{GROUPS[0]}-s0" / "reports" / "depth.json"
    assert len(err) == 1 and err[0].startswith(f"error: {missing}: missing"), proc.stderr
    assert proc.stdout == "" and not out.exists() and not (tmp_path / "w").exists()
